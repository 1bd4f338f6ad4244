"""Encounters with moving obstacles, from a flight: the geometry of each (where the mover came from, how fast, how
soon it would have hit when first seen) beside what happened (closest gap, contact), for `agpf bench scenarios`.

Geometry at first sight, the first moment the mover's centre is within the LiDAR's range (5 m) of the vehicle
(occlusion aside):
- `bearing_deg`: where the mover comes from, seen along the vehicle's heading: 0 ahead (head-on), 90 beside,
  180 behind (overtaking); from the mover's direction of travel, so that one still waiting counts by where it
  will come from;
- `speed_ratio`: the mover's speed over the vehicle's cruise;
- `ttc_s`: with both keeping their velocities from then, when the bodies would touch (None: they would miss).
"""

from __future__ import annotations

import math

import numpy as np

from shared.lidar import LidarParams
from shared.world.model import VEHICLE_RADIUS_M, World

SIGHT_M = LidarParams().range_m  # the default LiDAR's range
SECTORS = ((0.0, 60.0, "ahead"), (60.0, 120.0, "beside"), (120.0, 180.1, "behind"))


def _kind(obstacle_id: str) -> str:
    return obstacle_id.split("-", 1)[1] if "-" in obstacle_id else "mover"


def _direction(o, t: np.ndarray) -> np.ndarray:
    """The mover's unit direction of travel at each time (its next leg while it waits)."""
    pts = o.motion.waypoints_xy
    leg = pts[1] - pts[0] if len(pts) > 1 else np.array([1.0, 0.0])
    out = np.array([o.velocity_at(float(x))[:2] for x in t])
    speed = np.hypot(*out.T)
    out[speed < 1e-9] = leg
    return out / np.maximum(np.hypot(*out.T), 1e-9)[:, None]


def encounters(world: World, trajectory: np.ndarray, cruise_mps: float) -> list[dict]:
    """One row per moving obstacle of the world that came within sight of the vehicle (`trajectory`: t, x, y, z)."""
    if len(trajectory) < 2 or trajectory[-1, 0] - trajectory[0, 0] < 0.1:
        return []
    # the record is 10 Hz: at a closing speed of 3 m/s the closest moment falls up to 0.15 m between samples
    # and its last sample too: a flight that collided ends at the moment of the collision (between two samples)
    t = np.arange(trajectory[0, 0], trajectory[-1, 0], 0.02)
    if trajectory[-1, 0] - t[-1] > 1e-6:  # not twice: the gradient divided by the zero time between the two
        t = np.append(t, trajectory[-1, 0])
    xyz = np.column_stack([np.interp(t, trajectory[:, 0], trajectory[:, k]) for k in (1, 2, 3)])
    xy = xyz[:, :2]
    vel = np.gradient(xy, t, axis=0)
    rows = []
    for o in world.obstacles:
        if not o.is_moving:
            continue
        centres3 = np.array([o.center_at(float(x)) for x in t])
        centres = centres3[:, :2]
        dist = np.hypot(*(xy - centres).T)
        # [decision] a sphere's gap in 3-D (what the collision judge measures: a flight over it is no contact);
        # any other mover's across, about the cylinder that holds it
        gap = (np.linalg.norm(xyz - centres3, axis=1) - o.radius if o.shape == "sphere"
               else dist - o.section_radius_bound()) - VEHICLE_RADIUS_M
        near = np.nonzero(dist <= SIGHT_M)[0]
        if not len(near):
            continue
        k = int(near[0])
        heading = vel[k] if np.hypot(*vel[k]) > 0.05 else (xy[min(k + 5, len(xy) - 1)] - xy[k])
        travel = _direction(o, t[k:k + 1])[0]
        comes_from = -travel
        bearing = abs(math.degrees(math.atan2(heading[0] * comes_from[1] - heading[1] * comes_from[0],
                                              heading @ comes_from)))
        speed = float(o.motion.speed_mps)
        rows.append({"id": o.id, "kind": _kind(o.id), "bearing_deg": round(bearing, 1),
                     "speed_ratio": round(speed / max(cruise_mps, 1e-9), 2),
                     "ttc_s": _ttc(xy[k] - centres[k], vel[k] - o.velocity_at(float(t[k]))[:2],
                                   o.section_radius_bound() + VEHICLE_RADIUS_M),
                     "seen_t_s": round(float(t[k]), 2), "min_gap_m": round(float(gap.min()), 3),
                     "closest_t_s": round(float(t[int(np.argmin(gap))]), 2), "touched": bool(gap.min() < 0.0)})
    return rows


def _ttc(rho: np.ndarray, v_rel: np.ndarray, reach_m: float) -> float | None:
    """When |rho + v_rel t| first equals reach_m (t >= 0), None if never."""
    a, b, c = float(v_rel @ v_rel), 2.0 * float(rho @ v_rel), float(rho @ rho) - reach_m * reach_m
    if c <= 0.0:
        return 0.0
    if a < 1e-12 or b * b - 4 * a * c < 0.0:
        return None
    t = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    return round(t, 2) if t >= 0.0 else None


def sector(bearing_deg: float) -> str:
    return next(name for lo, hi, name in SECTORS if lo <= bearing_deg < hi)


def summary(rows: list[dict]) -> dict:
    """Per kind and per (sector, slower/faster than cruise): encounters, contacts, the worst and p5 gap."""
    def stats(rs):
        gaps = [r["min_gap_m"] for r in rs]
        return {"n": len(rs), "touched": sum(r["touched"] for r in rs),
                "min_gap_m": min(gaps) if gaps else None,
                "p5_gap_m": float(np.percentile(gaps, 5)) if gaps else None,
                "on_collision_course": sum(r["ttc_s"] is not None for r in rs)}
    by_kind = {k: stats([r for r in rows if r["kind"] == k]) for k in sorted({r["kind"] for r in rows})}
    by_geometry = {}
    for _, _, name in SECTORS:
        for fast in (False, True):
            rs = [r for r in rows if sector(r["bearing_deg"]) == name and (r["speed_ratio"] >= 1.0) == fast]
            if rs:
                by_geometry[f"{name}, {'>=' if fast else '<'} cruise"] = stats(rs)
    return {"by_kind": by_kind, "by_geometry": by_geometry}


def format_summary(s: dict) -> list[str]:
    lines = [f"  {'encounters':26s}{'n':>5s}{'course':>8s}{'touched':>9s}{'worst gap':>11s}{'p5 gap':>9s}"]
    for title, part in (("kind", s["by_kind"]), ("geometry", s["by_geometry"])):
        for name, v in part.items():
            gap = "—" if v["min_gap_m"] is None else f"{v['min_gap_m']:.2f}"
            p5 = "—" if v["p5_gap_m"] is None else f"{v['p5_gap_m']:.2f}"
            lines.append(f"  {title + ' ' + name:26s}{v['n']:5d}{v['on_collision_course']:8d}{v['touched']:9d}"
                         f"{gap:>11s}{p5:>9s}")
    return lines
