"""Data that crosses component boundaries: setpoints, vehicle states, LiDAR scans, tracks (ENU, SI units).

The cores produce and consume these; `shared.messages` turns them into bus
payloads and back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Setpoint:
    """A position setpoint (ENU, m), optional velocity (m/s) and acceleration (m/s^2) feed-forward, yaw (rad).

    As PX4's offboard SET_POSITION_TARGET_LOCAL_NED: position with velocity and
    acceleration feed-forward; yaw measured from east (ENU), None = keep.
    """

    position: np.ndarray
    velocity: np.ndarray | None = None
    acceleration: np.ndarray | None = None
    yaw_rad: float | None = None


@dataclass(frozen=True)
class VehicleState:
    """What the autopilot reports: position, velocity, attitude (ENU; roll about x, pitch about y)."""

    position: np.ndarray
    velocity: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    landed: bool


@dataclass(frozen=True)
class Track:
    """An obstacle as perception estimates it from the scans: position, velocity, extent, covariance."""

    id: str
    position: np.ndarray  # (2,) m, ENU
    velocity: np.ndarray  # (2,) m/s, ENU
    radius_m: float  # radius of its cross-section
    covariance: np.ndarray | None = None  # (4, 4) of (x, y, vx, vy)
    moving: bool = True
    z_range_m: tuple[float, float] | None = None  # a 3-D LiDAR's mover: its points' lowest, highest z (widened)
    vz_mps: float | None = None  # and its vertical velocity (None: not known yet)

    def std(self) -> tuple[float, float] | None:
        """(position, velocity) 1-sigma (m, m/s) along the larger axis of each, None without a covariance."""
        if self.covariance is None:
            return None
        c = np.asarray(self.covariance, dtype=float)
        return largest_std(c[0, 0], c[0, 1], c[1, 1]), largest_std(c[2, 2], c[2, 3], c[3, 3])


def largest_std(a: float, b: float, c: float) -> float:
    """The standard deviation along the larger axis of the 2 x 2 covariance [[a, b], [b, c]] (closed form)."""
    return math.sqrt(max(0.5 * (a + c) + math.sqrt(0.25 * (a - c) ** 2 + b * b), 0.0))


@dataclass(frozen=True)
class Scan:
    """One LiDAR scan: ranges (m, inf = no return) at beam angles relative to the heading."""

    stamp_s: float
    ranges: np.ndarray
    angles_rad: np.ndarray
    position: np.ndarray  # (3,) sensor position at the scan (the vehicle's estimate)
    yaw_rad: float = 0.0
    range_max_m: float = 5.0


def scan_points(ranges: np.ndarray, angles_rad: np.ndarray, position, yaw_rad: float = 0.0) -> np.ndarray:
    """World (x, y) of every finite return (Eq. 17: x_o = x_v + x_i)."""
    ok = np.isfinite(ranges)
    a = angles_rad[ok] + yaw_rad
    r = ranges[ok]
    return np.column_stack([position[0] + r * np.cos(a), position[1] + r * np.sin(a)])
