"""3-D LiDAR simulation core (docs/algorithm.md §3.1): pure, clock-free.

A spinning LiDAR (shared.lidar.SPINNING) casts one ray per channel elevation and
azimuth column from the vehicle's true position, level, turned by its heading.
Every ray meets the world's 3-D solids exactly: a yawed box by slabs in its own
frame, a vertical cylinder by its circle and its caps, a sphere by its quadratic.
FCL's AABB tree culls what lies beyond the sensor's range (LidarSim.candidates);
each remaining obstacle then tests only the rays of the angular window its
bounding cylinder subtends, so a scan costs what the obstacles cover, not
rays x obstacles. The ground (z = 0) returns too, as a real LiDAR's rays below
the horizon do: a ray that meets no obstacle before the ground ends there,
within the sensor's range.

`band_scan` turns a cloud into the scan the planners read: per azimuth bin the
nearest horizontal range of the points within the flight band (sensor height
± FLIGHT_BAND_M), as ROS's pointcloud_to_laserscan does. A beam above the
vehicle's altitude or a wall below it that reaches into its body is then an
obstacle of the scan, where the planar LiDAR never sees it. The ground's returns
(below GROUND_M) are not: at the lowest floor the ground lies at the band's edge.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.sensor_sim.lidar import LidarSim, measured
from shared.lidar import LidarParams
from shared.world.model import FLIGHT_BAND_M, GROUND_M, VEHICLE_RADIUS_M, World

BOX, CYLINDER, SPHERE = 0, 1, 2


@njit(cache=True, inline="always")
def _slab(o: float, d: float, lo: float, hi: float):
    """The interval of t on which o + t d lies in [lo, hi] (empty: t0 > t1)."""
    if d == 0.0:
        if lo <= o <= hi:
            return -np.inf, np.inf
        return np.inf, -np.inf
    t0, t1 = (lo - o) / d, (hi - o) / d
    return (t0, t1) if t0 <= t1 else (t1, t0)


@njit(cache=True, inline="always")
def _hit(kind: int, row, ox: float, oy: float, oz: float, dx: float, dy: float, dz: float) -> float:
    """Distance along the unit ray to the solid of one obstacle row; 0 from inside; inf on a miss."""
    cx, cy, cz = row[1], row[2], row[3]
    px, py, pz = ox - cx, oy - cy, oz - cz
    if kind == BOX:
        cs, sn = math.cos(row[7]), math.sin(row[7])
        u, v = cs * px + sn * py, -sn * px + cs * py
        du, dv = cs * dx + sn * dy, -sn * dx + cs * dy
        a0, a1 = _slab(u, du, -row[4], row[4])
        b0, b1 = _slab(v, dv, -row[5], row[5])
        c0, c1 = _slab(pz, dz, -row[6], row[6])
        t0, t1 = max(a0, b0, c0), min(a1, b1, c1)
    elif kind == CYLINDER:
        r = row[4]
        a = dx * dx + dy * dy
        c = px * px + py * py - r * r
        if a == 0.0:
            if c > 0.0:
                return np.inf
            a0, a1 = -np.inf, np.inf
        else:
            b = px * dx + py * dy
            disc = b * b - a * c
            if disc < 0.0:
                return np.inf
            s = math.sqrt(disc)
            a0, a1 = (-b - s) / a, (-b + s) / a
        c0, c1 = _slab(pz, dz, -row[6], row[6])
        t0, t1 = max(a0, c0), min(a1, c1)
    else:
        r = row[4]
        b = px * dx + py * dy + pz * dz
        c = px * px + py * py + pz * pz - r * r
        disc = b * b - c
        if disc < 0.0:
            return np.inf
        s = math.sqrt(disc)
        t0, t1 = -b - s, -b + s
    if t0 > t1 or t1 < 0.0:
        return np.inf
    return max(t0, 0.0)


@njit(cache=True)
def cast_rings(rows, origin, az0: float, daz: float, n_az: int, el, cos_el, sin_el, range_m: float, out) -> None:
    """Ranges of every ray (channel i, column j: elevation el[i], azimuth az0 + j daz) into out[i, j] (kept
    where smaller), against obstacle rows (kind, cx, cy, cz, a, b, c, yaw; box: half sizes a b c; cylinder:
    radius a, half height c; sphere: radius a). Each row tests the rays of its angular window only, nearest
    rows first, and skips a ray that already hit nearer than the row can be."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    cos_az, sin_az = np.empty(n_az), np.empty(n_az)
    for j in range(n_az):
        cos_az[j], sin_az[j] = math.cos(az0 + j * daz), math.sin(az0 + j * daz)
    n_rows = rows.shape[0]
    near_of = np.empty(n_rows)
    for k in range(n_rows):
        row = rows[k]
        rb = math.hypot(row[4], row[5]) if int(row[0]) == BOX else row[4]
        near_of[k] = max(math.hypot(row[1] - ox, row[2] - oy) - rb, 0.0)
    for k in np.argsort(near_of):
        row = rows[k]
        kind = int(row[0])
        if kind == BOX:
            rb, zb, zt = math.hypot(row[4], row[5]), row[3] - row[6] - oz, row[3] + row[6] - oz
        elif kind == CYLINDER:
            rb, zb, zt = row[4], row[3] - row[6] - oz, row[3] + row[6] - oz
        else:
            rb, zb, zt = row[4], row[3] - row[4] - oz, row[3] + row[4] - oz
        d = math.hypot(row[1] - ox, row[2] - oy)
        if d - rb > range_m or min(abs(zb), abs(zt)) > range_m and zb * zt > 0.0:
            continue
        near, far = max(d - rb, 0.0), d + rb
        el_lo = math.atan2(zb, near if zb < 0.0 else far)
        el_hi = math.atan2(zt, near if zt > 0.0 else far)
        i0 = np.searchsorted(el, el_lo - 1e-9)
        i1 = np.searchsorted(el, el_hi + 1e-9)
        if i0 >= i1:
            continue
        if d <= rb * 1.000001:
            j0, j1 = 0, n_az
        else:
            half = math.asin(rb / d)
            centre = math.atan2(row[2] - oy, row[1] - ox)
            j0 = int(math.floor((centre - half - az0) / daz))
            j1 = int(math.ceil((centre + half - az0) / daz)) + 1
            if j1 - j0 > n_az:
                j0, j1 = 0, n_az
        for i in range(i0, i1):
            ce, se = cos_el[i], sin_el[i]
            for jj in range(j0, j1):
                j = jj % n_az
                if out[i, j] <= near:  # a nearer hit: this row cannot be seen along the ray
                    continue
                t = _hit(kind, row, ox, oy, oz, ce * cos_az[j], ce * sin_az[j], se)
                if t < out[i, j]:
                    out[i, j] = t


@njit(cache=True)
def band_bins(points, n_bins: int, angle_min: float, increment: float, band_m: float, z_min: float, out) -> None:
    """Per bin of heading angle (bin k centred on angle_min + k increment) the nearest horizontal range of the
    points (sensor frame: x ahead, y left, z up) with |z| <= band_m and z >= z_min, into out (kept where smaller).
    Bins that go round the circle wrap; a narrower field of view drops the points outside it."""
    wrap = n_bins * increment >= 2.0 * math.pi - 1e-9
    for p in range(points.shape[0]):
        x, y, z = points[p, 0], points[p, 1], points[p, 2]
        if abs(z) > band_m or z < z_min:
            continue
        r = math.hypot(x, y)
        rel = (math.atan2(y, x) - angle_min) % (2.0 * math.pi)
        b = int(math.floor(rel / increment + 0.5))
        if wrap:
            b %= n_bins
        elif b >= n_bins:
            continue
        if r < out[b]:
            out[b] = r


def obstacle_rows(obstacles, centres: np.ndarray, indices) -> np.ndarray:
    """The kernel's rows of the obstacles `indices` at the poses `centres`."""
    rows = np.zeros((len(indices), 8))
    for n, i in enumerate(indices):
        o, c = obstacles[i], centres[i]
        if o.shape == "box":
            rows[n] = (BOX, *c, *(np.asarray(o.size, dtype=float) / 2), math.radians(o.yaw_deg))
        elif o.shape == "cylinder":
            rows[n] = (CYLINDER, *c, o.radius, 0.0, o.height / 2, 0.0)
        else:
            rows[n] = (SPHERE, *c, o.radius, 0.0, 0.0, 0.0)
    return rows


class CloudSim:
    """Point clouds of one world at any time t from a spinning LiDAR (`params.model`, not planar)."""

    def __init__(self, world: World, params: LidarParams):
        self.params = params.validate()
        self.sensor = params.spinning
        if self.sensor is None:
            raise ValueError("CloudSim needs a 3-D LiDAR model, not planar")
        self.broad = LidarSim(world, params, probe_m=self.sensor.range_m)
        self.el = self.sensor.elevations_rad()
        self.cos_el, self.sin_el = np.cos(self.el), np.sin(self.el)
        self.n_az = self.sensor.columns
        self.daz = 2.0 * math.pi / self.n_az
        self.scans = 0  # scans cast so far (the pattern's shift)
        b = self.broad
        self._rows = obstacle_rows(b.obstacles, b.centres, range(len(b.obstacles)))  # every obstacle's, posed
        self._rows_t = 0.0

    def true_ranges(self, t_s: float, position, yaw_rad: float = 0.0, peers=()) -> tuple[np.ndarray, float]:
        """(ranges (channels, columns), the azimuth of column 0 from the heading): exact, inf = no return."""
        shift = ((self.scans * 0.618034) % 1.0) * self.daz if self.sensor.shift_columns else 0.0
        self.scans += 1
        origin = np.asarray(position, dtype=float)
        b = self.broad
        found = b.candidates(t_s, origin)  # poses the world at t_s
        if b.moving_ids and self._rows_t != t_s:
            self._rows[b.moving_ids] = obstacle_rows(b.obstacles, b.centres, b.moving_ids)
            self._rows_t = t_s
        rows = self._rows[found]
        if len(peers):
            peer_rows = np.zeros((len(peers), 8))
            peer_rows[:, 0] = SPHERE
            peer_rows[:, 1:4] = np.asarray(peers, dtype=float)
            peer_rows[:, 4] = VEHICLE_RADIUS_M
            rows = np.vstack([rows, peer_rows])
        out = np.repeat(self._ground_ranges(float(origin[2]))[:, None], self.n_az, axis=1)
        az0 = -math.pi + shift
        cast_rings(rows, origin, az0 + yaw_rad, self.daz, self.n_az, self.el, self.cos_el, self.sin_el,
                   self.sensor.range_m, out)
        out[out > self.sensor.range_m] = np.inf
        return out, az0

    def _ground_ranges(self, height_m: float) -> np.ndarray:
        """Per channel, the range along which its rays meet the ground (z = 0) from height_m; inf for a channel
        at or above the horizon, and within the body (VEHICLE_RADIUS_M: the vehicle standing on the ground hides
        the ground from its own sensor)."""
        with np.errstate(divide="ignore"):
            t = np.where(self.sin_el < 0.0, -height_m / np.minimum(self.sin_el, -1e-12), np.inf)
        t[t < VEHICLE_RADIUS_M] = np.inf
        return t

    def cloud(self, t_s: float, position, yaw_rad: float = 0.0, rng: np.random.Generator | None = None,
              peers=()) -> np.ndarray:
        """The points of one scan, (n, 3) float32 in the sensor frame (level, x along the heading, z up): every
        ray with a return, with range noise and dropout (needs rng), ranges quantised as the planar LiDAR's."""
        ranges, az0 = self.true_ranges(t_s, position, yaw_rad, peers)
        ranges = measured(ranges, self.params, rng)
        i, j = np.nonzero(ranges <= self.sensor.range_m)
        r = ranges[i, j]
        az = az0 + j * self.daz
        horizontal = r * self.cos_el[i]
        return np.column_stack([horizontal * np.cos(az), horizontal * np.sin(az), r * self.sin_el[i]]).astype(
            np.float32)


def band_scan(points: np.ndarray, params: LidarParams, band_m: float = FLIGHT_BAND_M,
              height_m: float | None = None) -> np.ndarray:
    """The planar scan of a cloud's flight band (`band_scan` above): params' bins, inf where no point within
    band_m of the sensor's height lies nearer than range_m. With the sensor's height (height_m), the ground's
    returns (below GROUND_M) are no obstacle of it, as a ground filter beside pointcloud_to_laserscan drops them."""
    out = np.full(params.n_beams, np.inf)
    z_min = -np.inf if height_m is None else GROUND_M - height_m
    band_bins(np.asarray(points, dtype=np.float64), params.n_beams, math.radians(params.angle_min_deg),
              math.radians(params.angle_increment_deg), band_m, z_min, out)
    out[out > params.range_m] = np.inf
    return out
