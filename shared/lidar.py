"""The LiDAR's description (paper Table 3): one type that the sensor (sensor_sim) and the planner that reads its
scans (planner_local: R_L) share, so that its range is defined once (`lidar.range_m`).

`model` picks the sensor (docs/algorithm.md §3.1): `planar`, the paper's 2-D LiDAR (Table 3, the default), or a
spinning 3-D LiDAR (`vlp16`, `os1-32`, `os1-64`, `mid360`: `SPINNING`) whose points go out as a cloud and, cut to
the vehicle's flight band, as the scan the planners read. The planar fields (`n_beams`, `angle_min_deg`,
`angle_increment_deg`) are then the bins of that band scan, and `range_m` (R_L) its range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.errors import ParameterError
from shared.settings import Component


@dataclass(frozen=True)
class Spinning:
    """A multi-channel spinning LiDAR: one ring of `columns` azimuths per channel elevation, each scan."""

    elevations_deg: tuple[float, ...]  # channel elevations, ascending
    columns: int  # azimuths per revolution
    range_m: float  # the sensor's own maximum range
    note: str
    shift_columns: bool = False  # each scan's azimuths shift by a fraction of a column (a non-repetitive pattern)

    def elevations_rad(self) -> np.ndarray:
        return np.radians(np.asarray(self.elevations_deg, dtype=float))


def _even(lo: float, hi: float, n: int) -> tuple[float, ...]:
    return tuple(float(v) for v in np.linspace(lo, hi, n))


# the data sheets' figures (channel spread, columns at 10 Hz, range at 80 % reflectivity rounded down)
SPINNING: dict[str, Spinning] = {
    "vlp16": Spinning(_even(-15.0, 15.0, 16), 1800, 100.0, "Velodyne VLP-16: 16 channels, -15..+15 deg, 0.2 deg"),
    "os1-32": Spinning(_even(-22.5, 22.5, 32), 1024, 120.0, "Ouster OS1-32: 32 channels, 45 deg, 1024 columns"),
    "os1-64": Spinning(_even(-22.5, 22.5, 64), 1024, 120.0, "Ouster OS1-64: 64 channels, 45 deg, 1024 columns"),
    # [decision] the Mid-360's rosette-like pattern as 32 rings over its -7..+52 deg that shift by a fraction of a
    # column every scan: 20 000 points a scan (its 200 000 points/s at 10 Hz), a field filled in over scans
    "mid360": Spinning(_even(-7.0, 52.0, 32), 625, 40.0, "Livox Mid-360: -7..+52 deg, 360 deg, 200 000 pts/s",
                       shift_columns=True),
}
MODELS = ("planar", *SPINNING)


@dataclass(frozen=True)
class LidarParams:
    """The simulated LiDAR; defaults are the paper's Table 3."""

    model: str = "planar"  # planar (Table 3) | vlp16 | os1-32 | os1-64 | mid360
    range_m: float = 5.0  # R_L, maximum range of the scan; no return beyond it
    n_beams: int = 360  # beams per scan
    angle_min_deg: float = -180.0  # first beam, relative to the vehicle's heading
    angle_increment_deg: float = 1.0  # horizontal resolution
    range_resolution_m: float = 0.1  # ranges are quantised to this step
    rate_hz: float = 10.0  # scans per second
    noise_std_m: float = 0.0  # Gaussian range noise (off by default, as in the paper)
    dropout: float = 0.0  # probability that a beam returns nothing (off by default)
    seed: int = 0  # of the range noise and dropout
    min_obstacle_m: float = 0.1  # a 3-D LiDAR: the thinnest obstacle (vertically) the envelope counts on seeing
    # in the flight band; its channels' spacing sets how far that is (`sight_m`)

    def validate(self) -> "LidarParams":
        if self.model not in MODELS:
            raise ParameterError("model", f"must be one of {', '.join(MODELS)}, got {self.model!r}")
        for name in ("range_m", "angle_increment_deg", "range_resolution_m", "rate_hz", "min_obstacle_m"):
            if not getattr(self, name) > 0:
                raise ParameterError(name, f"must be > 0, got {getattr(self, name)}")
        sensor = self.spinning
        if sensor is not None and self.range_m > sensor.range_m:
            raise ParameterError("range_m", f"the {self.model} sees at most {sensor.range_m:g} m, got {self.range_m:g}")
        if self.n_beams < 1:
            raise ParameterError("n_beams", f"must be >= 1, got {self.n_beams}")
        if not self.noise_std_m >= 0:
            raise ParameterError("noise_std_m", f"must be >= 0, got {self.noise_std_m}")
        if not 0 <= self.dropout < 1:
            raise ParameterError("dropout", f"must be in [0, 1), got {self.dropout}")
        return self

    @property
    def spinning(self) -> Spinning | None:
        """The 3-D sensor of `model`, None for the planar LiDAR."""
        return SPINNING.get(self.model)

    def sight_m(self, band_m: float) -> float:
        """How far an obstacle in the flight band (sensor height +- band_m) is surely seen: the safety envelope's
        observed range. The planar LiDAR: R_L (it sees its plane, nothing else: the band's blind part is warned
        of). A 3-D LiDAR: within R_L, the least over slabs [z, z + t] (t = min_obstacle_m) that reach into the
        band of the farthest range at which a channel (height r tan(el)) passes through the slab: as the vehicle
        closes in from there, it has seen the slab. The gap between the channels nearest the horizontal decides:
        a VLP-16 (2 deg) sees a 0.1 m slab at its height from 2.86 m."""
        sensor = self.spinning
        if sensor is None:
            return self.range_m
        slope = np.tan(sensor.elevations_rad())
        t = self.min_obstacle_m
        z = np.linspace(-band_m - t, band_m, 2001)[:, None]  # the slabs' lower faces
        lo, hi = z, z + t
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(slope > 0, hi / slope, np.where(slope < 0, lo / slope, np.inf))  # the farthest r
            up = np.where((slope > 0) & (hi <= 0) | (slope < 0) & (lo >= 0) | (slope == 0) & ((lo > 0) | (hi < 0)),
                          0.0, up)  # a channel that never reaches the slab
        return float(min(self.range_m, up.max(axis=1).min()))

    def beam_angles_rad(self) -> np.ndarray:
        """Beam angles relative to the heading (rad)."""
        return np.radians(self.angle_min_deg + self.angle_increment_deg * np.arange(self.n_beams))


LIDAR = Component("lidar", "sensor_sim", (LidarParams,), "the simulated LiDAR (paper Table 3) and its noise",
                  # R_L of the local planner (Table 3), and what sets how far it surely sees (LidarParams.sight_m),
                  # hence the speed it flies at: planner_global's margin at that speed too
                  field_readers=tuple((f, ("planner_local", "planner_global"))
                                      for f in ("range_m", "model", "min_obstacle_m")))
