"""Perception scored against the simulator's truth (`agpf bench perception`): evaluation only.

Listens to perception/tracks (stamped with their scan's stamp), the scans, the obstacles' truth
(agpf/sim/truth) and the vehicle's (agpf/sim/truth/<vid>), all of one tick paired by stamp. At each tracks
message the confirmed moving tracks are matched to the moving obstacles that cut the scan plane
(CLEAR MOT: last message's matches stand while within `match_m`, the rest by
`scipy.optimize.linear_sum_assignment` on the distance, gated at `match_m`):

- position and velocity errors of the matched pairs (RMSE over a run: `position_rmse_m`, `velocity_rmse_mps`);
- an ID switch each time an obstacle's matched track id differs from the one it had before;
- confirmation: from the first scan with a return on the obstacle while it moves (a return within its true
  cross-section + 0.1 m, from the vehicle's true pose) to its first match as a moving track;
- false tracks: moving track ids that are matched in fewer than half of the messages they appear in.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from shared import messages as m


class PerceptionScore:
    def __init__(self, world, vid: str = "uav0", match_m: float = 1.0):
        self.world, self.vid, self.match_m = world, vid, match_m
        self._moving = {o.id: o for o in world.obstacles if o.is_moving}
        self._truth: dict[float, dict] = {}
        self._vehicle: dict[float, dict] = {}
        self._scans: dict[float, dict] = {}
        self.pos_err: list[float] = []
        self.vel_err: list[float] = []
        self.switches = 0
        self._last_id: dict[str, str] = {}
        self.first_return: dict[str, float] = {}
        self.first_match: dict[str, float] = {}
        self._appear: dict[str, list[int]] = {}  # track id -> [messages, matched]
        self.t0: float | None = None
        self.t1: float | None = None

    def subscribe(self, bus) -> None:
        bus.subscribe("agpf/sim/truth", lambda k, msg: self._keep(self._truth, msg))
        bus.subscribe(m.key("agpf/sim/truth/{vid}", self.vid), lambda k, msg: self._keep(self._vehicle, msg))
        bus.subscribe(m.key("agpf/{vid}/sensor/scan", self.vid), lambda k, msg: self._keep(self._scans, msg))
        bus.subscribe(m.key("agpf/{vid}/perception/tracks", self.vid), lambda k, msg: self.on_tracks(msg))

    @staticmethod
    def _keep(store: dict, msg: dict) -> None:
        store[msg["stamp"]] = msg
        if len(store) > 200:
            del store[min(store)]

    def _section(self, oid: str, centre) -> float:
        """The radius of the obstacle's cross-section in the scan plane (0: it does not cut it)."""
        o = self._moving[oid]
        if o.shape == "sphere":
            dz = float(centre[2]) - self.world.altitude_m
            return math.sqrt(max(o.radius ** 2 - dz * dz, 0.0))
        bottom, top = float(centre[2]) - o.half_height, float(centre[2]) + o.half_height
        return o.section_radius_bound() if bottom <= self.world.altitude_m <= top else 0.0

    def on_tracks(self, msg: dict) -> None:
        t = msg["stamp"]
        truth, vehicle, scan = self._truth.get(t), self._vehicle.get(t), self._scans.get(t)
        if truth is None or vehicle is None or scan is None:
            return
        self.t0 = t if self.t0 is None else self.t0
        self.t1 = t
        obstacles = [(o["id"], np.array(o["position"], dtype=float), np.array(o["velocity"], dtype=float))
                     for o in truth["obstacles"] if o["id"] in self._moving]
        obstacles = [(oid, c, v, r) for oid, c, v in obstacles if (r := self._section(oid, c)) > 0]
        self._first_returns(t, obstacles, vehicle, scan)
        tracks = [tr for tr in msg["tracks"] if tr.get("moving", True)]
        for tr in tracks:
            self._appear.setdefault(tr["id"], [0, 0])[0] += 1
        if not tracks or not obstacles:
            return
        d = np.array([[math.hypot(*(np.array(tr["position"]) - c[:2])) for _, c, _, _ in obstacles] for tr in tracks])
        # CLEAR MOT's rule: a match of the last message stands while it stays within match_m; the rest are
        # assigned (Hungarian) among themselves
        pairs = []
        for j, (oid, *_rest) in enumerate(obstacles):
            i = next((i for i, tr in enumerate(tracks) if tr["id"] == self._last_id.get(oid)), None)
            if i is not None and d[i, j] <= self.match_m:
                pairs.append((i, j))
        free_i = [i for i in range(len(tracks)) if i not in {p[0] for p in pairs}]
        free_j = [j for j in range(len(obstacles)) if j not in {p[1] for p in pairs}]
        if free_i and free_j:
            sub = d[np.ix_(free_i, free_j)]
            rows, cols = linear_sum_assignment(np.where(sub <= self.match_m, sub, 1e6))
            pairs += [(free_i[r], free_j[c]) for r, c in zip(rows, cols)]
        for i, j in pairs:
            if d[i, j] > self.match_m:
                continue
            tr, (oid, _, v, _) = tracks[i], obstacles[j]
            self._appear[tr["id"]][1] += 1
            self.pos_err.append(float(d[i, j]))
            self.vel_err.append(float(math.hypot(*(np.array(tr["velocity"]) - v[:2]))))
            if oid in self._last_id and self._last_id[oid] != tr["id"]:
                self.switches += 1
            self._last_id[oid] = tr["id"]
            self.first_match.setdefault(oid, t)

    def _first_returns(self, t, obstacles, vehicle, scan) -> None:
        todo = [(oid, c, r) for oid, c, v, r in obstacles if oid not in self.first_return and math.hypot(*v[:2]) > 0.1]
        if not todo:
            return
        ranges = m.ranges_array(scan["ranges"])
        ok = np.isfinite(ranges)
        a = scan["angle_min_rad"] + scan["angle_increment_rad"] * np.arange(len(ranges)) + vehicle["yaw_rad"]
        p = np.array(vehicle["position"][:2], dtype=float)
        pts = p + ranges[ok, None] * np.column_stack([np.cos(a[ok]), np.sin(a[ok])])
        for oid, c, r in todo:
            if len(pts) and np.min(np.hypot(*(pts - c[:2]).T)) <= r + 0.1:
                self.first_return[oid] = t

    def summary(self) -> dict:
        confirm = [self.first_match[o] - self.first_return[o] for o in self.first_match if o in self.first_return]
        false_ids = [i for i, (n, hit) in self._appear.items() if hit < 0.5 * n]
        minutes = (self.t1 - self.t0) / 60.0 if self.t0 is not None and self.t1 > self.t0 else 0.0
        return {"matched": len(self.pos_err), "pos_sq": float(np.sum(np.square(self.pos_err))),
                "vel_sq": float(np.sum(np.square(self.vel_err))), "id_switches": self.switches,
                "confirm_s": confirm, "seen": len(self.first_return), "confirmed": len(confirm),
                "false_tracks": len(false_ids), "minutes": minutes}
