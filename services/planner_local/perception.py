"""Perception from the scan: unknown returns -> clusters -> tracks of obstacles, moving or static (pure,
clock-free; the paper's first future work, "filter-based obstacle position estimation").

Each scan, in the world frame of the vehicle's estimated pose:
1. Returns within known_margin_m of the known map are the known map's; the others are segmented in beam
   order: a new cluster where two consecutive returns lie farther apart than `gap_m + range x beam angle`
   (an adaptive breakpoint detector). A cluster wider than `max_extent_m` is a structure (a wall, a box's
   side): static, never tracked.
2. A cluster's measurement is the centre of the circle it is the visible arc of (`Cluster.centre`): the
   lateral middle of the arc seen from the sensor, and at each return the depth where the centre lies
   behind it, `depth + sqrt(r^2 - lateral^2)`, the median; r is half the arc's lateral span plus half a
   beam. A cluster with an edge hidden (the beam beside it ends nearer, or about as far: something adjoins
   it) is measured with its track's radius, a radius in from the edge it shows, and with
   `occluded_std_factor` on its noise; so is one that reaches the range's fringe (`edge_m`), centred.
3. Tracks are constant-velocity Kalman filters on (x, y, vx, vy) with white-acceleration process noise.
   Measurements are assigned to the tracks' predictions by `scipy.optimize.linear_sum_assignment` on the
   squared Mahalanobis distance, gated at `gate_chi2` and `gate_m` (plus `coast_gate_mps` per second a
   track has coasted, for a cluster that entered free space). A measurement in the gate of two
   confirmed tracks (two obstacles seen as one as they cross) updates neither: both coast on their
   prediction.
4. A track is born tentative from a measurement no track takes, confirmed after `confirm_m` hits in its
   last `confirm_n` scans, and dies after `tentative_misses` misses while tentative; a confirmed one coasts
   `coast_s` when what it was is hidden (the beam towards it ends nearer), `seen_free_misses` scans when
   the beam passes where it should be.
5. Free space: each scan marks the cells its beams pass through (up to `free_margin_m` before the return,
   or the range's end, no farther than either neighbouring beam, and not within `free_margin_m` of any
   return) with its time (`FreeSpace`). A return in a cell seen free within `free_window_s`
   is where nothing was: something moved there. A cluster with `dynamic_points` such returns (and that
   fraction `dynamic_fraction` of its own) is dynamic evidence for its track.
6. Moving: a confirmed track faster than `moving_mps` with dynamic evidence in `dynamic_m` of its last
   `confirm_n` measurements, or (after `confirm_n` measurements, faster than 2 sigma of its velocity) with a
   motion the viewpoint cannot explain: while the vehicle hovers, coming head-on at it from ahead, or farther from where it
   was first seen than its widest half-width plus `slide_m`; not moving again below `static_mps`. The centre of a
   wall's visible part shifts as the vehicle flies by: a speed, but no free space entered: static.
   The planner takes moving tracks as dynamic obstacles (Scenario 3); its memory (memory.py) keeps the
   returns that are neither in free space nor on a moving track, and forgets a cell a beam has since
   passed through, so a moving obstacle (even one not yet judged moving) leaves no trail.

[decision] The Kalman filter is four lines of numpy on every track at once (batched predict, one update per
assignment); filterpy's last release is from 2018 and its per-object filter would cost more in Python
overhead than the whole stage. The assignment is scipy's (LAPJV), which is well kept and exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.optimize import linear_sum_assignment

from services.planner_local.local_grid import KnownLayers
from shared.errors import ParameterError
from shared.settings import Component
from shared.types import Scan, Track, largest_std, scan_points

H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])


@dataclass(frozen=True)
class PerceptionParams:
    """The perception stage (`--set perception.NAME=VALUE`)."""

    gap_m: float = 0.3  # consecutive returns farther apart (plus range x beam angle) start a new cluster
    max_extent_m: float = 1.4  # a wider cluster is a structure: static, not tracked
    edge_m: float = 0.15  # returns within this of the range's end measure loosely (the range's fringe)
    meas_std_m: float = 0.06  # a centre measurement's noise (returns, quantisation, the pose estimate)
    occluded_std_factor: float = 2.5  # on meas_std_m when an edge of the cluster is hidden or cut
    accel_std_mps2: float = 0.5  # the constant-velocity model's white acceleration
    birth_speed_std_mps: float = 2.0  # a new track's velocity prior (0 +- this: any speed a target may have)
    birth_radius_m: float = 0.3  # the radius assumed of a cluster with an edge hidden, until its track knows
    gate_chi2: float = 13.8  # squared Mahalanobis gate (99.9 % for 2 degrees of freedom) ...
    gate_m: float = 0.6  # ... within this of the prediction (a coasting track's gate must not reach a neighbour)
    coast_gate_mps: float = 0.5  # ... widened by this per second coasted, for what entered free space
    confirm_m: int = 3  # confirmed after M hits ...
    confirm_n: int = 4  # ... in the last N scans
    tentative_misses: int = 2  # a tentative track dies after this many misses in a row
    coast_s: float = 1.5  # a confirmed track hidden from view is kept this long on its prediction
    seen_free_misses: int = 3  # ... but dies after this many scans that look through where it should be
    free_margin_m: float = 0.25  # a beam marks free the cells up to this before its return
    free_window_s: float = 2.0  # a return in a cell seen free within this is where nothing was
    dynamic_points: int = 2  # a cluster with this many such returns ...
    dynamic_fraction: float = 0.25  # ... and this fraction of its own is dynamic evidence
    dynamic_m: int = 2  # moving: evidence in this many of the last confirm_n measurements ...
    moving_mps: float = 0.3  # ... and faster than this (and 2 sigma of its velocity)
    slide_mps: float = 0.3  # or the vehicle slower than this, or the track head-on to it (see _classify) ...
    slide_m: float = 0.4  # ... or gone farther from where it was first seen than its radius plus this
    static_mps: float = 0.15  # a moving track slower than this is static again
    radius_alpha: float = 0.2  # the radius estimate's smoothing (exponential, per measurement)
    max_tracks: int = 64  # at most this many tracks at once (no new one is born beyond it)
    voxel_m: float = 0.2  # the voxel map of a 3-D LiDAR's clouds (world/voxels): its voxels' side
    voxel_range_m: float = 12.0  # ... and how far along each ray it is updated (a longer ray clears up to there):
    #                              a VLP-16's lowest and highest channels (+-15 deg) reach 3.1 m below and above

    def validate(self) -> "PerceptionParams":
        for name in ("gap_m", "max_extent_m", "meas_std_m", "occluded_std_factor", "accel_std_mps2",
                     "birth_speed_std_mps", "gate_chi2", "gate_m", "coast_gate_mps", "coast_s", "moving_mps", "radius_alpha",
                     "free_window_s", "dynamic_fraction", "slide_mps", "slide_m", "voxel_m", "voxel_range_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"perception.{name}", f"must be > 0, got {value}")
        for name in ("edge_m", "static_mps", "free_margin_m"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ParameterError(f"perception.{name}", f"must be >= 0, got {getattr(self, name)}")
        if not 1 <= self.confirm_m <= self.confirm_n <= 16:
            raise ParameterError("perception.confirm_m", "need 1 <= confirm_m <= confirm_n <= 16")
        if self.static_mps > self.moving_mps:
            raise ParameterError("perception.static_mps", "must not exceed moving_mps")
        for name in ("tentative_misses", "seen_free_misses", "max_tracks", "dynamic_points", "dynamic_m"):
            if getattr(self, name) < 1:
                raise ParameterError(f"perception.{name}", f"must be >= 1, got {getattr(self, name)}")
        return self


PERCEPTION = Component("perception", "planner_local", (PerceptionParams,), "tracking moving obstacles in the scans")


@dataclass
class Cluster:
    idx: np.ndarray  # indices into the scan's finite returns
    z: np.ndarray | None  # the centre measurement (2,), None for a structure
    radius_m: float
    std_m: float
    structure: bool = False  # wider than max_extent_m: static
    dynamic: bool = False  # its returns lie where free space was seen
    hidden: tuple = (False, False)  # its edge on the side of lower, of higher lateral offset is hidden
    geometry: tuple | None = None  # (sensor, u, n, lat, depth, half beam) of the measured returns

    def centre(self, radius_m: float) -> np.ndarray:
        """The centre of a circle of `radius_m` of which these returns are the visible arc.

        Laterally: midway between the arc's tangent edges (each half a beam beyond the outer return), or a
        radius in from the one edge seen when the other is hidden; in depth: where the centre lies behind
        each return, `depth + sqrt(r^2 - lateral^2)`, the median."""
        sensor, u, n, lat, depth, half_beam = self.geometry
        lo, hi = float(lat.min()) - half_beam, float(lat.max()) + half_beam
        r = max(radius_m, 0.5 * (hi - lo))
        if self.hidden[0] and not self.hidden[1]:
            c_lat = hi - r
        elif self.hidden[1] and not self.hidden[0]:
            c_lat = lo + r
        else:
            c_lat = 0.5 * (lo + hi)
        return sensor + _arc_depth(lat, depth, c_lat, r) * u + c_lat * n


@dataclass
class TrackState:
    id: str
    x: np.ndarray  # (4,) x, y, vx, vy
    P: np.ndarray  # (4, 4)
    radius_m: float
    born_s: float
    last_hit_s: float
    history: int = 1  # hit bits of the last scans, newest lowest
    confirmed: bool = False
    moving: bool = False
    misses: int = 0  # in a row
    free_misses: int = 0  # in a row, looked through
    evidence: int = 0  # dynamic-evidence bits of the last measurements, newest lowest
    updates: int = 1  # measurements taken
    origin: np.ndarray | None = None  # where it was first measured
    widest_m: float = 0.0  # the largest half-width measured (an outline's centre shifts by up to this)

    def track(self) -> Track:
        return Track(self.id, self.x[:2].copy(), self.x[2:].copy(), self.radius_m, self.P.copy(), self.moving)


@dataclass
class PerceptionResult:
    stamp_s: float
    tracks: tuple[Track, ...]  # the confirmed tracks as they are after this scan
    static_mask: np.ndarray  # (K,) per finite return: unknown and not in free space (the planner leaves out the
    #                          moving tracks' returns too, memory.off_moving_tracks, before its memory keeps them)
    unknown_mask: np.ndarray  # (K,) per finite return: not the known map's
    free: "FreeSpace"
    clusters: list[Cluster] = field(default_factory=list)

    def moving(self) -> tuple[Track, ...]:
        return tuple(t for t in self.tracks if t.moving)


class Perception:
    def __init__(self, known: KnownLayers, params: PerceptionParams | None = None, known_margin_m: float = 0.25):
        self.known = known
        self.known_margin_m = known_margin_m  # a return within this of a known obstacle is the known map's
        self.params = (params or PerceptionParams()).validate()
        self.reset()

    def reset(self) -> None:
        """Forget every track and every free-space mark (a clock that starts again)."""
        self.tracks: list[TrackState] = []
        self.free = FreeSpace(self.known.grid, self.params.free_margin_m)
        self._t: float | None = None
        self._next_id = 1
        self._sensor_v = self._sensor_xy = np.zeros(2)
        self._period = 0.1  # between scans

    # ------------------------------------------------------------------ one scan
    def update(self, scan: Scan, sensor_velocity=None) -> PerceptionResult:
        """One scan (its pose is the vehicle's estimate); `sensor_velocity`: the vehicle's (x, y) at the scan."""
        P = self.params
        self._sensor_v = np.zeros(2) if sensor_velocity is None else np.asarray(sensor_velocity, dtype=float)[:2]
        self._sensor_xy = np.asarray(scan.position, dtype=float)[:2]
        t = float(scan.stamp_s)
        if self._t is not None and t <= self._t:
            if t < self._t:  # time went back (a restarted clock): start afresh
                self.reset()
            else:
                raise ValueError("a scan of the same stamp twice")
        dt = 0.0 if self._t is None else t - self._t
        self._period = dt if dt > 0 else self._period
        self._t = t
        beams = np.flatnonzero(np.isfinite(scan.ranges))
        r = scan.ranges[beams]
        sensor = np.asarray(scan.position, dtype=float)[:2]
        pts = scan_points(scan.ranges, scan.angles_rad, scan.position, scan.yaw_rad)
        unknown = self.known.distance_at(pts, outside=np.inf) > self.known_margin_m
        in_free = self.free.seen_since(pts, t - P.free_window_s) & unknown
        clusters = self._segment(scan, beams, r, pts, unknown, sensor)
        for c in clusters:
            n = int(np.count_nonzero(in_free[c.idx]))
            c.dynamic = n >= P.dynamic_points and n >= P.dynamic_fraction * len(c.idx)
        self._predict(dt)
        measured = [c for c in clusters if c.z is not None]
        taken = self._associate(measured, t)
        self._misses(scan, sensor, {id(tr) for tr in taken.values()}, t)
        self.free.mark(scan, t)
        confirmed = tuple(tr.track() for tr in self.tracks if tr.confirmed)
        return PerceptionResult(t, confirmed, unknown & ~in_free, unknown, self.free, clusters)

    # ------------------------------------------------------------------ segmentation and measurement
    def _segment(self, scan: Scan, beams, r, pts, unknown, sensor) -> list[Cluster]:
        P = self.params
        cand = np.flatnonzero(unknown)
        if len(cand) == 0:
            return []
        step = float(np.median(np.diff(scan.angles_rad))) if len(scan.angles_rad) > 1 else math.radians(1.0)
        gaps = np.hypot(*np.diff(pts[cand], axis=0).T)
        allowed = P.gap_m + np.minimum(r[cand][1:], r[cand][:-1]) * step * 1.5
        n_beams = len(scan.ranges)
        beam_jump = np.diff(beams[cand])
        breaks = np.flatnonzero((gaps > allowed) | (beam_jump > 3)) + 1
        groups = np.split(cand, breaks)
        full_circle = abs(step * n_beams - 2 * math.pi) < 1e-6
        if full_circle and len(groups) > 1:  # the last and the first beams are neighbours
            first, last = groups[0], groups[-1]
            wrap = (beams[first[0]] + n_beams - beams[last[-1]]) <= 3 and \
                np.hypot(*(pts[first[0]] - pts[last[-1]])) <= P.gap_m + min(r[first[0]], r[last[-1]]) * step * 1.5
            if wrap:
                groups = [np.concatenate([last, first])] + groups[1:-1]
        return [self._measure(g, scan, beams, r, pts, sensor, step) for g in groups]

    def _measure(self, g, scan: Scan, beams, r, pts, sensor, step) -> Cluster:
        P = self.params
        rel = pts[g] - sensor
        mid = rel.mean(axis=0)
        dist = math.hypot(*mid)
        u = mid / dist if dist > 1e-9 else np.array([1.0, 0.0])
        n = np.array([-u[1], u[0]])
        lat, depth = rel @ n, rel @ u
        span = float(lat.max() - lat.min())
        if span > P.max_extent_m or float(np.ptp(depth)) > P.max_extent_m:
            return Cluster(g, None, 0.5 * span, math.inf, structure=True)
        inner = r[g] < scan_range_max(scan) - P.edge_m
        if not inner.any():  # only the range's fringe: measured, loosely (what enters the range is seen first)
            inner = np.ones(len(g), dtype=bool)
            fringe = True
        else:
            fringe = not inner.all()
        half_beam = 0.5 * float(np.mean(depth)) * step
        radius = 0.5 * span + half_beam
        hidden = (True, True) if fringe else \
            (self._edge_hidden(scan, beams[g[0]], r[g[0]], -1), self._edge_hidden(scan, beams[g[-1]], r[g[-1]], 1))
        std = P.meas_std_m * (P.occluded_std_factor if any(hidden) or fringe else 1.0)
        c = Cluster(g, None, radius, std, hidden=hidden,
                    geometry=(sensor, u, n, lat[inner], depth[inner], half_beam))
        c.z = c.centre(radius if not any(hidden) else max(radius, P.birth_radius_m))
        return c

    @staticmethod
    def _edge_hidden(scan: Scan, beam: int, rng: float, side: int) -> bool:
        """Whether a cluster's edge may not be its outline: the beam beside it ends nearer (something in front
        hides it) or about as far (something else, a known obstacle or another cluster, adjoins it). Only a
        beam with no return or one ending well behind shows the edge."""
        nb = len(scan.ranges)
        for k in (1, 2):  # a dropout next to the edge: look one beam further
            other = scan.ranges[(beam + side * k) % nb]
            if np.isfinite(other):
                return bool(other < rng + 0.5)
        return False

    # ------------------------------------------------------------------ the filters
    def _predict(self, dt: float) -> None:
        if dt <= 0 or not self.tracks:
            return
        q = self.params.accel_std_mps2 ** 2
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        Q1 = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
        Q = np.zeros((4, 4))
        Q[np.ix_([0, 2], [0, 2])] = Q1
        Q[np.ix_([1, 3], [1, 3])] = Q1
        X = np.stack([tr.x for tr in self.tracks]) @ F.T
        Ps = F @ np.stack([tr.P for tr in self.tracks]) @ F.T + Q
        for tr, x, Pk in zip(self.tracks, X, Ps):
            tr.x, tr.P = x, Pk

    def _associate(self, measured: list[Cluster], t: float) -> dict[int, TrackState]:
        """Assign measurements to tracks, update them, birth the rest; {measurement index: its track}."""
        P = self.params
        taken: dict[int, TrackState] = {}
        if not measured:
            return taken
        R = np.array([c.std_m ** 2 for c in measured])
        Z = np.stack([c.z for c in measured])
        d2 = np.full((len(self.tracks), len(measured)), np.inf)
        if self.tracks:
            X = np.stack([tr.x[:2] for tr in self.tracks])
            innov = Z[None, :, :] - X[:, None, :]  # (tracks, measurements, 2)
            for k, c in enumerate(measured):  # measured with each track's radius, where it may be that track's
                if any(c.hidden):
                    for i in np.flatnonzero(np.max(np.abs(innov[:, k]), axis=1) < P.gate_m + 1.0):
                        innov[i, k] = c.centre(self.tracks[i].radius_m) - X[i]
            Ps = np.stack([tr.P[:2, :2] for tr in self.tracks])
            a, b, cc = Ps[:, 0, 0, None] + R, Ps[:, 0, 1, None], Ps[:, 1, 1, None] + R  # S = [[a, b], [b, cc]]
            ix, iy = innov[..., 0], innov[..., 1]
            d2 = (cc * ix * ix - 2 * b * ix * iy + a * iy * iy) / (a * cc - b * b)
            # a track that has coasted (hidden, or seen as one with another) may be found farther from its
            # prediction, by what entered free space only: a static neighbour is not taken for it
            dist = np.hypot(ix, iy)
            coasted = np.array([t - tr.last_hit_s - self._period for tr in self.tracks])
            reach = P.gate_m + P.coast_gate_mps * coasted[:, None]
            dynamic = np.array([c.dynamic for c in measured], dtype=bool)[None, :]
            d2[(dist > P.gate_m) & ~(dynamic & (dist <= reach))] = np.inf
        gated = d2 <= P.gate_chi2
        confirmed = np.array([tr.confirmed for tr in self.tracks], dtype=bool)
        shared = (gated & confirmed[:, None]).sum(axis=0) >= 2  # seen as one: update none of them
        if self.tracks:  # [decision] also when two confirmed tracks' predicted centres lie in one cluster's disc:
            # two crossing spheres made one cluster twice as wide, gated by the one track whose covariance let it
            # in, and that track took the pair's centre (cross2: a velocity 0.6 m/s off, then an ID switch)
            inside = np.linalg.norm(Z[None, :, :] - X[:, None, :], axis=2) < np.array([c.radius_m for c in measured])
            shared |= (inside & confirmed[:, None]).sum(axis=0) >= 2
        if len(self.tracks):
            cost = np.where(gated & ~shared[None, :], d2, 1e6)
            rows, cols = linear_sum_assignment(cost)
            for i, k in zip(rows, cols):
                if cost[i, k] < 1e6:
                    self._update(self.tracks[i], measured[k], t)
                    taken[k] = self.tracks[i]
        for k, c in enumerate(measured):
            if k in taken or shared[k] or gated[:, k].any() or len(self.tracks) >= P.max_tracks:
                continue
            tr = TrackState(f"p{self._next_id}", np.array([c.z[0], c.z[1], 0.0, 0.0]),
                            np.diag([c.std_m ** 2, c.std_m ** 2, P.birth_speed_std_mps ** 2,
                                     P.birth_speed_std_mps ** 2]), c.radius_m, t, t, evidence=int(c.dynamic),
                            origin=c.z.copy(), widest_m=c.radius_m)
            self._next_id += 1
            self.tracks.append(tr)
            taken[k] = tr
        return taken

    @staticmethod
    def _seen_as(c: Cluster, tr: TrackState) -> np.ndarray:
        """The cluster's centre measurement for this track: with the track's radius where an edge is hidden."""
        return c.centre(tr.radius_m) if any(c.hidden) else c.z

    def _update(self, tr: TrackState, c: Cluster, t: float) -> None:
        P = self.params
        S = tr.P[:2, :2] + c.std_m ** 2 * np.eye(2)
        K = tr.P[:, :2] @ np.linalg.inv(S)
        tr.x = tr.x + K @ (self._seen_as(c, tr) - tr.x[:2])
        tr.P = (np.eye(4) - K @ H) @ tr.P
        tr.P = 0.5 * (tr.P + tr.P.T)
        if not any(c.hidden):  # an edge hidden says nothing of the size
            tr.radius_m += P.radius_alpha * (c.radius_m - tr.radius_m)
        tr.widest_m = max(tr.widest_m, c.radius_m)
        tr.evidence = ((tr.evidence << 1) | int(c.dynamic)) & ((1 << P.confirm_n) - 1)
        tr.history = ((tr.history << 1) | 1) & ((1 << P.confirm_n) - 1)
        tr.last_hit_s, tr.misses, tr.free_misses = t, 0, 0
        tr.updates += 1
        if not tr.confirmed and bin(tr.history).count("1") >= P.confirm_m:
            tr.confirmed = True
        self._classify(tr)

    def _classify(self, tr: TrackState) -> None:
        P = self.params
        v = tr.x[2:]
        speed = math.hypot(*v)
        sigma_v = largest_std(tr.P[2, 2], tr.P[2, 3], tr.P[3, 3])  # the velocity's, along its larger axis
        if not tr.moving and tr.confirmed and speed > P.moving_mps:
            # free space entered, or (measured long enough, 2 sigma) a motion no shift of a static outline
            # gives: an outline shifts only while the viewpoint moves, never head-on against the vehicle's
            # motion, and no farther than its own size
            V = self._sensor_v
            still = math.hypot(*V) < P.slide_mps
            rel = tr.x[:2] - self._sensor_xy  # ahead of the vehicle, coming at it against its motion
            head_on = float(v @ V) < -0.8 * speed * math.hypot(*V) and float(rel @ V) > 0 \
                and float(-v @ rel) > 0.8 * speed * math.hypot(*rel)
            travelled = math.hypot(*(tr.x[:2] - tr.origin)) > tr.widest_m + P.slide_m
            tr.moving = bin(tr.evidence).count("1") >= P.dynamic_m or \
                (tr.updates >= P.confirm_n and speed > 2.0 * sigma_v and (still or head_on or travelled))
        elif tr.moving and speed < P.static_mps:
            tr.moving = False

    def _misses(self, scan: Scan, sensor, updated: set[int], t: float) -> None:
        """Age the tracks no measurement took this scan; drop the dead ones."""
        P = self.params
        keep = []
        for tr in self.tracks:
            if id(tr) in updated:
                keep.append(tr)
                continue
            tr.history = (tr.history << 1) & ((1 << P.confirm_n) - 1)
            tr.misses += 1
            if self._seen_through(scan, sensor, tr):
                tr.free_misses += 1
            if not tr.confirmed:
                alive = tr.misses < P.tentative_misses
            else:
                alive = tr.free_misses < P.seen_free_misses and t - tr.last_hit_s <= P.coast_s
            if alive:
                keep.append(tr)
        self.tracks = keep

    @staticmethod
    def _seen_through(scan: Scan, sensor, tr: TrackState) -> bool:
        """Whether the beam towards a track's predicted centre passes it (it is not where predicted)."""
        rel = tr.x[:2] - sensor
        dist = math.hypot(*rel)
        if dist < 1e-6 or dist + tr.radius_m > scan_range_max(scan):
            return False
        bearing = math.atan2(rel[1], rel[0]) - scan.yaw_rad
        step = float(scan.angles_rad[1] - scan.angles_rad[0]) if len(scan.angles_rad) > 1 else 1.0
        k = int(round(((bearing - scan.angles_rad[0]) % (2 * math.pi)) / step)) % len(scan.ranges)
        rng = scan.ranges[k]
        return bool(not np.isfinite(rng) or rng > dist)


class FreeSpace:
    """When each cell of the known map's lattice was last seen free: a beam passed through it, up to
    `margin_m` before its return (or the range's end), and not within `margin_m` of any return."""

    def __init__(self, grid, margin_m: float):
        self.origin, self.cell_m, self.margin_m = np.asarray(grid.origin, dtype=float), float(grid.cell_m), margin_m
        self.seen = np.full(grid.shape, -np.inf)
        self._near = np.zeros(grid.shape, dtype=np.bool_)  # scratch: cells within the margin of this scan's returns

    def _cells(self, pts: np.ndarray) -> np.ndarray:
        return np.floor((np.asarray(pts, dtype=float).reshape(-1, 2) - self.origin) / self.cell_m).astype(np.int64)

    def seen_since(self, pts: np.ndarray, since_s: float, reach: int = 2) -> np.ndarray:
        """Per point: every cell within `reach` cells of its own was seen free at or after `since_s`.

        [decision] The cell alone is not enough: beams that graze a wall mark the cells along its face, and
        with the pose estimate's noise (5 cm) and the range noise the next scan's returns on that face fell in
        them (walls tracked as moving). Within 0.2 m of a static surface there is always a cell no beam went
        through, the obstacle's inside; a moving obstacle's surface has moved into space seen free all round."""
        return _all_seen_since(self.seen, self._cells(pts), float(since_s), reach)

    def mark(self, scan: Scan, t_s: float) -> None:
        """Mark the cells this scan's beams passed through.

        A beam marks free no farther than its neighbours reach: a dropout (no return, 2 % of the beams with the
        realistic profile) inside an obstacle's silhouette says nothing about the obstacle's inside. Nor within
        the margin of any return: a beam that grazes a surface passes it closer than its own margin (0.25 m
        along the beam is 4 cm off a face met at 10 deg), and the pose's noise moves that inside."""
        r_max = scan_range_max(scan)
        r = np.where(np.isfinite(scan.ranges), scan.ranges, r_max)
        reach = np.minimum(r, np.minimum(np.r_[r[-1], r[:-1]], np.r_[r[1:], r[0]])) - self.margin_m
        a = scan.angles_rad + scan.yaw_rad
        x0, y0 = float(scan.position[0]), float(scan.position[1])
        hits = self._cells(scan_points(scan.ranges, scan.angles_rad, scan.position, scan.yaw_rad))
        _mark_free(self.seen, self._near, hits, int(round(self.margin_m / self.cell_m)), self.origin[0],
                   self.origin[1], self.cell_m, x0, y0, np.cos(a), np.sin(a), reach, float(t_s))

    def seen_after(self, cells: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        """Per (ix, iy) cell: seen free after the time given for it."""
        return self.seen[cells[:, 1], cells[:, 0]] > t_s


@njit(cache=True)
def _mark_free(seen, near, hits, reach, ox, oy, cell, x0, y0, cosa, sina, reach_m, t):
    """FreeSpace.mark's loop: the cells near the returns blocked, each beam stepped a cell at a time."""
    ny, nx = seen.shape
    _set_near(near, hits, reach, True)
    step = cell
    for b in range(cosa.shape[0]):
        d = step
        while d <= reach_m[b]:
            ix = int(math.floor((x0 + d * cosa[b] - ox) / cell))
            iy = int(math.floor((y0 + d * sina[b] - oy) / cell))
            if 0 <= ix < nx and 0 <= iy < ny and not near[iy, ix]:
                seen[iy, ix] = t
            d += step
    _set_near(near, hits, reach, False)


@njit(cache=True)
def _arc_depth(lat, depth, c_lat, r):
    """Cluster.centre's depth: the median over the returns of where the centre lies behind each."""
    behind = np.empty(lat.shape[0])
    for k in range(lat.shape[0]):
        behind[k] = depth[k] + math.sqrt(max(r * r - (lat[k] - c_lat) ** 2, 0.0))
    return np.median(behind)


@njit(cache=True)
def _set_near(near, cells, reach, value):
    """Set every cell within `reach` cells (a square) of each (ix, iy) in `cells` to `value`."""
    ny, nx = near.shape
    for k in range(cells.shape[0]):
        for dy in range(-reach, reach + 1):
            for dx in range(-reach, reach + 1):
                ix, iy = cells[k, 0] + dx, cells[k, 1] + dy
                if 0 <= ix < nx and 0 <= iy < ny:
                    near[iy, ix] = value


@njit(cache=True)
def _all_seen_since(seen, cells, since, reach):
    """Per cell: it and every cell within `reach` of it seen at or after `since` (False near the edge)."""
    ny, nx = seen.shape
    out = np.zeros(cells.shape[0], dtype=np.bool_)
    for k in range(cells.shape[0]):
        cx, cy = cells[k, 0], cells[k, 1]
        if cx < reach or cy < reach or cx >= nx - reach or cy >= ny - reach:
            continue
        ok = True
        for dy in range(-reach, reach + 1):
            for dx in range(-reach, reach + 1):
                if seen[cy + dy, cx + dx] < since:
                    ok = False
                    break
            if not ok:
                break
        out[k] = ok
    return out


def scan_range_max(scan: Scan) -> float:
    return float(scan.range_max_m)
