"""The dynamic repulsive field U_DO (Eq. 18), numpy only: the planner avoids by it, the viewers draw it."""

from __future__ import annotations

import numpy as np

from shared.types import Track

D_DO_M = 1.0  # m, inside this distance of a dynamic obstacle U_DO = 1 (Table 4)


def u_do(points: np.ndarray, track: Track, v_vehicle: np.ndarray, d_DO: float = D_DO_M) -> np.ndarray:
    """The dynamic repulsive field (Eq. 18) at points: cos of the angle between rho_DO and v_VDO.

    [decision] U_DO = 1 (its maximum) within d_DO of the obstacle (docs/algorithm.md §3.2).
    """
    return field_of(np.atleast_2d(points) - track.position, track.velocity - v_vehicle[:2], d_DO)


def field_of(rho: np.ndarray, v_rel: np.ndarray, d_DO: float = D_DO_M) -> np.ndarray:
    """Eq. 18 from the offsets rho_DO,i = x_i - x_DO (K, n) and the relative velocity v_VDO = v_DO - v_V (n,), in
    the plane (n = 2) or in 3-D (n = 3, a 3-D flight's dodge over or under a mover)."""
    v_rel = np.asarray(v_rel, dtype=float)
    vn = float(np.linalg.norm(v_rel))
    dist = np.linalg.norm(rho, axis=1)
    if vn < 1e-9:
        out = np.zeros(len(rho))
    else:
        out = (rho @ v_rel) / (np.maximum(dist, 1e-12) * vn)
    out[dist < d_DO] = 1.0
    return out
