"""Seeded world generators (benchmarks and tests)."""

from __future__ import annotations

import math

import numpy as np

from shared.lidar import SPINNING, LidarParams
from shared.world.model import Motion, World, parse_world


def random_world_doc(seed: int, size_m: float = 100.0, n_obstacles: int = 400, altitude_m: float = 3.0,
                     clear_radius_m: float = 3.0) -> dict:
    """A world document: `n_obstacles` random known boxes and cylinders over a square of `size_m`.

    Start and goal sit near opposite corners with `clear_radius_m` kept free around them.
    """
    rng = np.random.default_rng(seed)
    start = np.array([2.0, 2.0])
    goal = np.array([size_m - 2.0, size_m - 2.0])
    obstacles = []
    while len(obstacles) < n_obstacles:
        c = rng.uniform(0.0, size_m, 2)
        half = rng.uniform(0.3, 2.0)
        if min(np.linalg.norm(c - start), np.linalg.norm(c - goal)) < clear_radius_m + 1.5 * half:
            continue
        height = float(rng.uniform(4.0, 12.0))
        oid = f"o{len(obstacles)}"
        if rng.random() < 0.5:
            size = [round(2 * half, 2), round(2 * float(rng.uniform(0.3, 2.0)), 2), round(height, 2)]
            obstacles.append({"id": oid, "shape": "box", "center": [round(c[0], 2), round(c[1], 2), height / 2],
                              "size": size, "yaw_deg": round(float(rng.uniform(0, 180)), 1), "known": True})
        else:
            obstacles.append({"id": oid, "shape": "cylinder", "center": [round(c[0], 2), round(c[1], 2), height / 2],
                              "radius": round(half, 2), "height": round(height, 2), "known": True})
    return {"name": f"random{seed}", "description": f"{n_obstacles} random obstacles over {size_m:g} m",
            "bounds": {"min": [0, 0], "max": [size_m, size_m]}, "altitude": altitude_m,
            "start": [*start, altitude_m], "goal": [*goal, altitude_m], "obstacles": obstacles}


def random_world(seed: int, **kwargs) -> World:
    return parse_world(random_world_doc(seed, **kwargs))


def _surface_gap(a: dict, b: dict) -> float:
    """Gap (m) between two obstacles' bounding circles in the plane."""
    def radius(o):
        return float(np.hypot(*o["size"][:2]) / 2) if o["shape"] == "box" else float(o["radius"])
    return float(np.hypot(a["center"][0] - b["center"][0], a["center"][1] - b["center"][1])) - radius(a) - radius(b)


def _known_layout(rng, size_m: float, n_known: int, min_gap_m: float, start, goal, tries: int | None = None):
    """`n_known` known boxes and cylinders (half size 0.3-1.2 m, 6 m tall) with `min_gap_m` between any two,
    clear of start and goal; at most `tries` draws (None: until there are n_known)."""
    known: list[dict] = []
    drawn = 0
    while len(known) < n_known and (tries is None or drawn < tries):
        drawn += 1
        c = rng.uniform(2.0, size_m - 2.0, 2)
        half = float(rng.uniform(0.3, 1.2))
        if min(np.hypot(*(c - start)), np.hypot(*(c - goal))) < 2.5 + half * 1.5:
            continue
        centre = [round(float(c[0]), 2), round(float(c[1]), 2), 3.0]
        if rng.random() < 0.5:
            o = {"id": f"k{len(known)}", "shape": "box", "center": centre,
                 "size": [round(2 * half, 2), round(float(rng.uniform(0.6, 2.4)), 2), 6.0],
                 "yaw_deg": round(float(rng.uniform(0, 180)), 1), "known": True}
        else:
            o = {"id": f"k{len(known)}", "shape": "cylinder", "center": centre, "radius": round(half, 2),
                 "height": 6.0, "known": True}
        if all(_surface_gap(o, k) >= min_gap_m for k in known):
            known.append(o)
    return known


def _plannable_layout(rng, name: str, size_m: float, n_known: int, min_gap_m: float, start, goal,
                      altitude_m: float, tries: int | None = None):
    """A known layout AGPF plans through (up to 50 draws): the document, the known obstacles, the global route
    resampled at 0.1 m and the arc length along it."""
    from shared.planning.planners import plan
    from shared.world.geometry import resample_polyline

    for _attempt in range(50):
        known = _known_layout(rng, size_m, n_known, min_gap_m, start, goal, tries)
        doc = {"name": name, "bounds": {"min": [0, 0], "max": [size_m, size_m]}, "altitude": altitude_m,
               "start": [*start, altitude_m], "goal": [*goal, altitude_m], "obstacles": known}
        result = plan("agpf", parse_world(doc))
        if result.success:
            break
    else:  # pragma: no cover - 50 failed layouts in a row
        raise RuntimeError(f"no plannable layout for {name}")
    route = resample_polyline(result.path, 0.1)
    return doc, known, route, np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])


def _fits(o: dict, c, obstacles, start, goal, size_m: float, min_gap_m: float) -> bool:
    """An unknown obstacle at c: 3 m from start and goal, 1 m inside the map, min_gap_m from the others."""
    if min(np.hypot(*(c - start)), np.hypot(*(c - goal))) < 3.0:
        return False
    if not (1.0 <= c[0] <= size_m - 1.0 and 1.0 <= c[1] <= size_m - 1.0):
        return False
    return all(_surface_gap(o, k) >= min_gap_m for k in obstacles)


def _unit_tangent(route: np.ndarray, i: int) -> np.ndarray:
    """The unit tangent of a resampled route at point i (central difference)."""
    tangent = route[min(i + 1, len(route) - 1)] - route[max(i - 1, 0)]
    return tangent / max(np.hypot(*tangent), 1e-9)


def _all_known(doc: dict, obstacles) -> World:
    """The world of `doc` with `obstacles`, every one of them known: the true map a planner is judged against."""
    return parse_world({**doc, "obstacles": [{**o, "known": True} for o in obstacles]})


def _gap(pts: np.ndarray, obstacles) -> np.ndarray:
    """Each point's distance to the nearest obstacle's surface in the plane (negative inside; inf with none)."""
    out = np.full(len(pts), np.inf)
    for o in obstacles:
        rel = pts - np.asarray(o["center"][:2])
        if o["shape"] != "box":
            gap = np.hypot(*rel.T) - float(o["radius"])
        else:
            a = np.radians(o.get("yaw_deg", 0.0))
            x = np.abs(np.cos(a) * rel[:, 0] + np.sin(a) * rel[:, 1]) - o["size"][0] / 2
            y = np.abs(-np.sin(a) * rel[:, 0] + np.cos(a) * rel[:, 1]) - o["size"][1] / 2
            gap = np.where((x < 0) & (y < 0), np.maximum(x, y), np.hypot(np.maximum(x, 0.0), np.maximum(y, 0.0)))
        out = np.minimum(out, gap)
    return out


def _free_run(p, u, limit_m: float, clearance_m: float, obstacles, step_m: float = 0.1) -> float:
    """How far (m, at most limit_m) from p along u a disc keeps clearance_m from every obstacle."""
    d = np.arange(0.0, limit_m + 1e-9, step_m)
    pts = np.asarray(p, dtype=float) + d[:, None] * u
    free = _gap(pts, obstacles) >= clearance_m
    if free.all():
        return float(d[-1])
    return float(d[int(np.argmin(free))] - step_m) if free[0] else 0.0


def random_scenario_doc(seed: int, size_m: float = 20.0, n_known: int = 8, n_unknown: int = 3,
                        moving: bool | None = None, cruise_mps: float = 1.0, altitude_m: float = 3.0,
                        min_gap_m: float = 1.6) -> dict:
    """A closed-loop scenario: known obstacles, unknown cylinders on and beside the AGPF global route,
    and (with `moving`, or at random when None) one sphere timed to cross the route as the vehicle arrives.

    Every obstacle keeps `min_gap_m` of free space to every other (a way round always exists) and
    2.5 m to start and goal. Deterministic in `seed`.
    """
    rng = np.random.default_rng(seed)
    start = [1.5, 1.5]
    goal = [size_m - 1.5, size_m - 1.5]
    doc, known, route, s = _plannable_layout(rng, f"scenario{seed}", size_m, n_known, min_gap_m, start, goal,
                                             altitude_m)
    length = float(s[-1])
    obstacles = list(known)
    placed = 0
    for _try in range(200):
        if placed >= n_unknown:
            break
        at = float(rng.uniform(4.0, length - 4.0))
        i = int(np.searchsorted(s, at))
        tangent = _unit_tangent(route, i)
        normal = np.array([-tangent[1], tangent[0]])
        offset = 0.0 if rng.random() < 0.7 else float(rng.choice([-1, 1]) * rng.uniform(0.7, 1.5))
        c = route[i] + offset * normal
        o = {"id": f"u{placed}", "shape": "cylinder", "center": [round(float(c[0]), 2), round(float(c[1]), 2), 3.0],
             "radius": round(float(rng.uniform(0.2, 0.5)), 2), "height": 6.0, "known": False}
        if _fits(o, c, obstacles, start, goal, size_m, min_gap_m):
            obstacles.append(o)
            placed += 1
    if moving is None:
        moving = bool(rng.random() < 0.5)
    if moving:
        at = float(rng.uniform(5.0, length - 5.0))
        i = int(np.searchsorted(s, at))
        tangent = route[min(i + 1, len(route) - 1)] - route[max(i - 1, 0)]
        heading = float(np.arctan2(tangent[1], tangent[0]))
        # from ahead-left or ahead-right, 90 to 180 deg to the vehicle's heading (crossing to head-on)
        come_from = heading + float(rng.choice([-1, 1]) * rng.uniform(0.0, np.pi / 2))
        speed = float(rng.uniform(0.5, 1.0))
        lead = 7.0
        p0 = route[i] + lead * np.array([np.cos(come_from), np.sin(come_from)])
        p1 = route[i] - 2 * size_m * np.array([np.cos(come_from), np.sin(come_from)])  # it leaves the map
        arrive_s = at / cruise_mps + 1.0  # the vehicle starts from hover
        obstacles.append({"id": "d0", "shape": "sphere", "center": [round(float(p0[0]), 2), round(float(p0[1]), 2), altitude_m],
                          "radius": round(float(rng.uniform(0.3, 0.5)), 2), "known": False,
                          "motion": {"waypoints": [[round(float(p0[0]), 2), round(float(p0[1]), 2)],
                                                   [round(float(p1[0]), 2), round(float(p1[1]), 2)]],
                                     "speed": round(speed, 2), "start_s": round(max(arrive_s - lead / speed, 0.0), 2),
                                     "loop": False}})
    doc["obstacles"] = obstacles
    doc["description"] = (f"random closed-loop scenario {seed}: {n_known} known, {placed} unknown"
                          + (", 1 moving" if moving else ""))
    return doc


def wide_scenario_doc(seed: int, cruise_mps: float = 1.0, altitude_m: float = 3.0) -> dict:
    """The widened closed-loop suite (`--suite wide`): harder than `random_scenario_doc` on every axis.

    - A square of 12 to 20 m, known obstacles at one per 30 m^2 (5 to 13), 1.2 m kept between any two.
    - up to 3 to 6 unknown obstacles (as many as fit the route): cylinders (r 0.2-0.5 m) and short walls (boxes 0.6-1.8 m x 0.2-0.5 m at any
      yaw), most on the AGPF global route, some beside it.
    - 0, 1 or 2 moving spheres (r 0.25-0.5 m, 0.5-1.5 m/s), each crossing the route at any angle (head-on,
      from the side, from behind) timed to meet the vehicle there within +-1.5 s, at any height that cuts
      the scan plane. None flies through a static obstacle: each comes from up to 7 m back along a free line
      (0.3 m kept), stops where its way is next blocked, and never waits where the vehicle takes off or lands.
    Deterministic in `seed`; a way round always exists (the gaps, and 2.5 m kept free at start and goal).
    """
    rng = np.random.default_rng([seed, 14])
    size_m = float(round(rng.uniform(12.0, 20.0), 1))
    n_known = int(round(size_m * size_m / 30.0))
    min_gap_m = 1.2
    start = [1.5, 1.5]
    goal = [size_m - 1.5, size_m - 1.5]
    doc, known, route, s = _plannable_layout(rng, f"wide{seed}", size_m, n_known, min_gap_m, start, goal,
                                             altitude_m, tries=2000)
    length = float(s[-1])
    obstacles = list(known)

    def on_route(at: float):
        i = int(np.searchsorted(s, at))
        return route[i], _unit_tangent(route, i)

    n_unknown = int(rng.integers(3, 7))
    placed = 0
    for _try in range(300):
        if placed >= n_unknown:
            break
        p, tangent = on_route(float(rng.uniform(3.5, length - 3.5)))
        normal = np.array([-tangent[1], tangent[0]])
        offset = 0.0 if rng.random() < 0.7 else float(rng.choice([-1, 1]) * rng.uniform(0.6, 1.5))
        c = p + offset * normal
        centre = [round(float(c[0]), 2), round(float(c[1]), 2), 3.0]
        if rng.random() < 0.35:
            o = {"id": f"u{placed}", "shape": "box", "center": centre, "known": False,
                 "size": [round(float(rng.uniform(0.6, 1.8)), 2), round(float(rng.uniform(0.2, 0.5)), 2), 6.0],
                 "yaw_deg": round(float(rng.uniform(0, 180)), 1)}
        else:
            o = {"id": f"u{placed}", "shape": "cylinder", "center": centre, "known": False,
                 "radius": round(float(rng.uniform(0.2, 0.5)), 2), "height": 6.0}
        if _fits(o, c, obstacles, start, goal, size_m, min_gap_m):
            obstacles.append(o)
            placed += 1
    n_moving = int(rng.choice([0, 1, 2], p=[0.2, 0.5, 0.3]))
    statics = list(obstacles)
    moving = 0
    for _try in range(150 * n_moving):
        if moving >= n_moving:
            break
        at = float(rng.uniform(4.0, max(length - 4.0, 4.5)))
        p, tangent = on_route(at)
        heading = float(np.arctan2(tangent[1], tangent[0]))
        come_from = heading + float(rng.uniform(-np.pi, np.pi))  # any angle
        speed = float(rng.uniform(0.5, 1.5))
        radius = float(rng.uniform(0.25, 0.5))
        u = np.array([np.cos(come_from), np.sin(come_from)])
        # it flies through nothing: it comes from as far as 7 m back along its line is free (0.3 m from every
        # static obstacle, 3 m at least) and stops where its way ahead is next blocked (or leaves the map)
        back = _free_run(p, u, 7.0, radius + 0.3, statics)
        ahead = _free_run(p, -u, 3 * size_m, radius + 0.3, statics)
        if back < 3.0 or ahead < 2.0:
            continue
        lead = back
        p0, p1 = p + lead * u, p - ahead * u
        if min(np.hypot(*(p0 - start)), np.hypot(*(p0 - goal))) < 3.0 + radius:
            continue  # it waits at p0 until it starts: not where the vehicle takes off or lands
        arrive_s = at / cruise_mps + 1.0 + float(rng.uniform(-1.5, 1.5))  # the vehicle starts from hover
        z = altitude_m + float(rng.uniform(-0.6, 0.6)) * radius  # cuts the scan plane
        j = moving
        moving += 1
        obstacles.append({"id": f"d{j}", "shape": "sphere", "center": [round(float(p0[0]), 2),
                                                                       round(float(p0[1]), 2), round(z, 2)],
                          "radius": round(radius, 2), "known": False,
                          "motion": {"waypoints": [[round(float(p0[0]), 2), round(float(p0[1]), 2)],
                                                   [round(float(p1[0]), 2), round(float(p1[1]), 2)]],
                                     "speed": round(speed, 2), "start_s": round(max(arrive_s - lead / speed, 0.0), 2),
                                     "loop": False}})
    doc["obstacles"] = obstacles
    doc["description"] = (f"widened closed-loop scenario {seed}: {size_m:g} m, {len(known)} known, {placed} unknown, "
                          f"{moving} moving")
    return doc


def _closing_barrier(rng, p, tangent, known, size_m: float, index: int) -> list[dict] | None:
    """An unknown wall or fence of posts across the route at p, from known obstacle (or the map's edge) to known
    obstacle: it closes the gap the route passes through. None when either side runs over 8 m into free space."""
    normal = np.array([-tangent[1], tangent[0]])
    reach = []
    for sign in (1.0, -1.0):
        run = _free_run(p, sign * normal, 8.0, 0.0, known)
        end = p + sign * (run + 0.1) * normal
        inside = bool(np.all((end > 0.0) & (end < size_m)))
        if run >= 8.0 - 1e-9 and inside:
            return None
        reach.append(min(run + 0.15, _edge_run(p, sign * normal, size_m) + 0.3))
    a, b = p + reach[0] * normal, p - reach[1] * normal
    length = float(np.hypot(*(a - b)))
    centre = (a + b) / 2
    yaw = float(np.degrees(np.arctan2(normal[1], normal[0])))
    if rng.random() < 0.6:
        return [{"id": f"wall{index}", "shape": "box", "known": False, "yaw_deg": round(yaw, 1),
                 "center": [round(float(centre[0]), 2), round(float(centre[1]), 2), 3.0],
                 "size": [round(length, 2), round(float(rng.uniform(0.2, 0.4)), 2), 6.0]}]
    r = float(rng.uniform(0.08, 0.15))
    spacing = 2 * r + float(rng.uniform(0.25, 0.45))  # gaps narrower than the vehicle (0.6 m)
    n = int(np.ceil(length / spacing)) + 1
    posts = []
    for k in range(n):
        c = b + (a - b) * (k / max(n - 1, 1))
        posts.append({"id": f"fence{index}_{k}", "shape": "cylinder", "known": False, "radius": round(r, 2),
                      "center": [round(float(c[0]), 2), round(float(c[1]), 2), 3.0], "height": 6.0})
    return posts


def _edge_run(p, u, size_m: float) -> float:
    """How far from p along u the map's edge is."""
    out = np.inf
    for axis in (0, 1):
        if u[axis] > 1e-9:
            out = min(out, (size_m - p[axis]) / u[axis])
        elif u[axis] < -1e-9:
            out = min(out, -p[axis] / u[axis])
    return float(out)


def blocked_scenario_doc(seed: int, altitude_m: float = 3.0) -> dict:
    """The blocked suite (`--kind blocked`): the known map's route is closed by unknown walls or fences of posts,
    another route stays open; the vehicle must find it (replanning on the observed map).

    - A square of 14 to 24 m, known obstacles at one per 30 m^2, 1.2 m kept between any two.
    - 1 barrier (2 with probability 0.3) across the AGPF known route, 40-75 % along it, from known obstacle to
      known obstacle or the map's edge: a wall (box 0.2-0.4 m thick) or a fence of posts (r 0.08-0.15 m,
      gaps 0.25-0.45 m, narrower than the vehicle). Each second barrier crosses the route replanned round the
      first, so it closes that one too.
    - 0 to 3 unknown cylinders (r 0.2-0.5 m) on or beside the route.
    A way round always exists (AGPF plans through the true map, 0.5 m protective zones; `hindsight_route_m`
    gives the hindsight-optimal route's length, A* on the true map). Deterministic in `seed`.
    """
    from shared.planning.planners import plan
    from shared.world.geometry import resample_polyline

    rng = np.random.default_rng([seed, 15])
    for _attempt in range(200):
        size_m = float(round(rng.uniform(14.0, 24.0), 1))
        start, goal = [1.5, 1.5], [size_m - 1.5, size_m - 1.5]
        doc, known, route, s = _plannable_layout(rng, f"blocked{seed}", size_m, int(round(size_m * size_m / 30.0)),
                                                 1.2, start, goal, altitude_m, tries=2000)
        obstacles = list(known)
        n_barriers = 2 if rng.random() < 0.3 else 1
        barriers = 0
        for _try in range(40):
            if barriers == n_barriers:
                break
            length = float(s[-1])
            at = float(rng.uniform(0.4, 0.75)) * length
            if at < 4.0 or length - at < 4.0:
                continue
            i = int(np.searchsorted(s, at))
            barrier = _closing_barrier(rng, route[i], _unit_tangent(route, i), obstacles, size_m, barriers)
            if barrier is None or any(min(np.hypot(*(np.array(o["center"][:2]) - start)),
                                          np.hypot(*(np.array(o["center"][:2]) - goal))) < 3.0 for o in barrier):
                continue
            truth = plan("agpf", _all_known(doc, [*obstacles, *barrier]))
            if not truth.success:
                continue  # it closes every way
            obstacles += barrier
            barriers += 1
            route = resample_polyline(truth.path, 0.1)  # the next barrier closes the way round this one
            s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
        if barriers == 0:
            continue
        n_unknown, placed = int(rng.integers(0, 4)), 0
        for _try in range(100):
            if placed >= n_unknown:
                break
            i = int(rng.integers(0, len(route)))
            tangent = _unit_tangent(route, i)
            normal = np.array([-tangent[1], tangent[0]])
            c = route[i] + (0.0 if rng.random() < 0.6 else float(rng.choice([-1, 1]) * rng.uniform(0.6, 1.5))) * normal
            o = {"id": f"u{placed}", "shape": "cylinder", "known": False, "radius": round(float(rng.uniform(0.2, 0.5)), 2),
                 "center": [round(float(c[0]), 2), round(float(c[1]), 2), 3.0], "height": 6.0}
            if not _fits(o, c, obstacles, start, goal, size_m, 1.2):
                continue
            if plan("agpf", _all_known(doc, [*obstacles, o])).success:
                obstacles.append(o)
                placed += 1
        doc["obstacles"] = obstacles
        doc["description"] = (f"blocked scenario {seed}: {size_m:g} m, {len(known)} known, {barriers} closing "
                              f"barrier(s), {placed} unknown cylinders")
        return doc
    raise RuntimeError(f"no blocked layout for seed {seed}")  # pragma: no cover


MOVER_KINDS = ("cross", "headon", "overtake", "wait", "stop", "narrow")
LIDAR_RANGE_M = LidarParams().range_m  # what the vehicle sees (paper Table 3): a mover is first seen about there
ESCAPE_ACCEL_MPS2 = 1.0  # the generator's sideways escape: half of the envelope's braking, after REACT_S
REACT_S = 0.3  # a scan and a cycle to see and answer
# at world time 0 the vehicle hovers at altitude; it sets off SET_OFF_S later and speeds up at SPEED_UP_MPS2 to
# cruise (measured: agpf sim on map3 flew 0.24 / 0.85 m in the first 0.64 / 1.24 s at 1 m/s, 0.38 / 1.59 / 3.14 m
# in 0.64 / 1.24 / 1.84 s at 3 m/s; "at cruise from 0.3 s" put the vehicle 1.5 m ahead of itself at 3 m/s, so
# movers were timed to meet a vehicle that was not there yet and the escape check judged from the wrong place)
SET_OFF_S = 0.1
SPEED_UP_MPS2 = 2.0
ESCAPE_SPEED_X = 1.5  # the escape's speed: up to this x cruise ...
# ... and never above what the speed envelope lets the vehicle fly in open space with the default LiDAR (R_L 5 m:
# services/planner_local/envelope.py max_open_speed, 3.19 m/s; tests tie the two). [decision] At 3 m/s cruise the
# check allowed 4.5 m/s, a speed the vehicle cannot fly and stop within what it sees: 19 of seeds 0-199 held a
# mover that only such an escape cleared.
ESCAPE_MAX_MPS = 3.19


def _along_route_m(t, cruise_mps: float):
    """How far along its route the generator expects the vehicle at mission times t (s)."""
    tau = np.maximum(np.asarray(t, dtype=float) - SET_OFF_S, 0.0)
    t_up = cruise_mps / SPEED_UP_MPS2
    return np.where(tau < t_up, 0.5 * SPEED_UP_MPS2 * tau * tau,
                    0.5 * cruise_mps * t_up + cruise_mps * (tau - t_up))


def _arrival_s(at_m: float, cruise_mps: float) -> float:
    """When the generator expects the vehicle at arc length at_m of its route (the inverse of _along_route_m)."""
    up_m = cruise_mps * cruise_mps / (2.0 * SPEED_UP_MPS2)
    if at_m < up_m:
        return SET_OFF_S + math.sqrt(2.0 * at_m / SPEED_UP_MPS2)
    return SET_OFF_S + cruise_mps / SPEED_UP_MPS2 + (at_m - up_m) / cruise_mps


def _mover_at(t: np.ndarray, p0, p1, speed_mps: float, start_s: float) -> np.ndarray:
    """Where a mover of the suite is at times t: at p0 until start_s, then at speed towards p1, then at p1."""
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    length = float(np.hypot(*(p1 - p0)))
    run = np.clip((t - start_s) * speed_mps, 0.0, length)
    return p0 + (run / max(length, 1e-9))[:, None] * (p1 - p0)


def _vehicle_on_route(route, s, cruise_mps: float, after_s: float, dt: float):
    """(times, positions) of the vehicle as the generator expects it: along its route, setting off and speeding
    up to cruise as the internal quad does (_along_route_m), every dt until after_s past its end."""
    t = np.arange(0.0, _arrival_s(s[-1], cruise_mps) + after_s, dt)
    along = np.clip(_along_route_m(t, cruise_mps), 0.0, s[-1])
    return t, np.column_stack([np.interp(along, s, route[:, 0]), np.interp(along, s, route[:, 1])])


def _escape_exists(route, s, cruise_mps: float, p0, p1, speed_mps: float, start_s: float, radius_m: float,
                   statics, horizon_s: float = 6.0, dt: float = 0.05) -> bool:
    """Whether the vehicle can keep out of a mover's way (the generator's check of a feasible escape).

    The vehicle flies its route as _vehicle_on_route expects (as the internal quad does). It first sees the mover
    within LIDAR_RANGE_M and acts REACT_S later (REACT_S after the mover starts, if it waits till then); from there
    a point mass accelerating at ESCAPE_ACCEL_MPS2 in one of 16 directions (braking and sidestepping among them), up
    to ESCAPE_SPEED_X x cruise and at most ESCAPE_MAX_MPS, must keep the mover's radius + 0.35 m from its centre for
    horizon_s, and 0.3 m from every static obstacle. Before it acts, the route itself must not bring the two within
    touching distance."""
    t, vehicle = _vehicle_on_route(route, s, cruise_mps, horizon_s, dt)
    mover = _mover_at(t, p0, p1, speed_mps, start_s)
    gap = np.hypot(*(vehicle - mover).T)
    seen = np.nonzero(gap <= LIDAR_RANGE_M)[0]
    if not len(seen):
        return True  # it never comes near
    # a mover standing still tells nothing of where it will go: the vehicle knows once it moves (a scan or three
    # to see the motion: REACT_S after the later of first sight and its start)
    known = max(seen[0], int(np.searchsorted(t, start_s)))
    k = min(known + int(round(REACT_S / dt)), len(t) - 1)
    if gap[:k + 1].min() < radius_m + 0.3:
        return False  # it touches before the vehicle could act
    q0 = vehicle[k]
    v0 = (vehicle[min(k + 1, len(t) - 1)] - vehicle[k]) / dt
    tau = np.arange(0.0, horizon_s, dt)
    theirs = _mover_at(t[k] + tau, p0, p1, speed_mps, start_s)
    vmax = min(ESCAPE_SPEED_X * cruise_mps, ESCAPE_MAX_MPS)
    for angle in np.linspace(0.0, 2 * np.pi, 16, endpoint=False):
        a = ESCAPE_ACCEL_MPS2 * np.array([np.cos(angle), np.sin(angle)])
        pos, vel, path = q0.copy(), v0.copy(), np.empty((len(tau), 2))
        for n in range(len(tau)):  # accelerate, the speed capped at vmax
            path[n] = pos
            vel = vel + a * dt
            speed = float(np.hypot(*vel))
            if speed > vmax:
                vel *= vmax / speed
            pos = pos + vel * dt
        if np.hypot(*(path - theirs).T).min() >= radius_m + 0.35 and _gap(path, statics).min() >= 0.3:
            return True
    return False


def _square_layout(rng, name: str, min_size_m: float, m2_per_known: float, min_gap_m: float, altitude_m: float):
    """A square of min_size_m to 22 m, start and goal 1.5 m in from opposite corners, known obstacles at one per
    m2_per_known: (size, start, goal, _plannable_layout's document, known obstacles, route, arc length)."""
    size_m = float(round(rng.uniform(min_size_m, 22.0), 1))
    start, goal = [1.5, 1.5], [size_m - 1.5, size_m - 1.5]
    return size_m, start, goal, _plannable_layout(rng, name, size_m, int(round(size_m * size_m / m2_per_known)),
                                                  min_gap_m, start, goal, altitude_m, tries=2000)


def movers_scenario_doc(seed: int, cruise_mps: float = 1.0, altitude_m: float = 3.0) -> dict:
    """The movers suite (`--suite movers`): encounters with moving spheres the vehicle must get out of the way of.

    - A square of 14 to 22 m, known obstacles at one per 40 m^2, 1.2 m between any two; 0 to 2 unknown
      cylinders on or beside the AGPF route.
    - 1 to 3 movers (spheres r 0.25-0.5 m cutting the scan plane), each timed to meet the vehicle at a point of its
      route (at least 4 m apart), of a kind named in its id (`d0-overtake`):
      - `cross`: from the side, 30-150 deg off the heading, at 0.3-2 x cruise;
      - `headon`: from ahead, within 30 deg, 0.3-2 x cruise;
      - `overtake`: from behind, within 30 deg of the heading, 1.3-2 x cruise;
      - `wait`: standing 1.2-2.5 m beside the route, it starts across it 2 s before the vehicle arrives
        (0.5-1.5 x cruise);
      - `stop`: it comes across and stops on the route 1-3 s before the vehicle arrives (then it stands there);
      - `narrow`: a crossing where the route passes within 1.5 m of a known obstacle.
    - A feasible escape, checked: each mover flies through no static obstacle (0.3 m kept), waits and stops 3 m
      clear of start and goal, and `_escape_exists` finds a way out of its path for a point mass that reacts
      0.3 s after first seeing it at 5 m (or after it starts) and accelerates at 1 m/s^2 (braking,
      sidestepping or speeding up, to 1.5 x cruise, at most the envelope's 3.19 m/s);
      a `stop` mover leaves a way round (AGPF plans through the true map with it standing there).
    Deterministic in `seed`.
    """
    from shared.planning.planners import plan

    rng = np.random.default_rng([seed, 16])
    size_m, start, goal, (doc, known, route, s) = _square_layout(rng, f"movers{seed}", 14.0, 40.0, 1.2, altitude_m)
    length = float(s[-1])
    obstacles = list(known)

    def on_route(at: float):
        i = min(int(np.searchsorted(s, at)), len(route) - 1)
        return route[i], _unit_tangent(route, i)

    n_unknown, placed = int(rng.integers(0, 3)), 0
    for _try in range(100):
        if placed >= n_unknown:
            break
        p, tangent = on_route(float(rng.uniform(3.5, length - 3.5)))
        c = p + (0.0 if rng.random() < 0.6 else float(rng.choice([-1, 1]) * rng.uniform(0.6, 1.5))) * \
            np.array([-tangent[1], tangent[0]])
        o = {"id": f"u{placed}", "shape": "cylinder", "known": False, "radius": round(float(rng.uniform(0.2, 0.4)), 2),
             "center": [round(float(c[0]), 2), round(float(c[1]), 2), 3.0], "height": 6.0}
        if _fits(o, c, obstacles, start, goal, size_m, 1.2):
            obstacles.append(o)
            placed += 1
    statics = list(obstacles)
    near_known = _gap(route[::5], known) < 1.5
    narrow_at = s[::5][near_known & (s[::5] > 4.0) & (s[::5] < length - 3.0)]  # within 1.5 m of a known one
    n_movers = int(rng.integers(1, 4))
    movers, used_at = [], []
    for j in range(n_movers):
        kind = str(rng.choice(MOVER_KINDS))
        if kind == "narrow" and not len(narrow_at):
            kind = "cross"
        for _try in range(120):
            at = float(rng.choice(narrow_at)) if kind == "narrow" else float(rng.uniform(4.0, max(length - 3.0, 4.5)))
            if any(abs(at - a) < 4.0 for a in used_at):
                continue
            p, tangent = on_route(at)
            heading = float(np.arctan2(tangent[1], tangent[0]))
            radius = float(rng.uniform(0.25, 0.5))
            arrive_s = _arrival_s(at, cruise_mps)  # when the vehicle gets there
            if kind == "overtake":
                bearing, ratio = np.pi + float(rng.uniform(-1, 1)) * np.radians(30), float(rng.uniform(1.3, 2.0))
            elif kind == "headon":
                bearing, ratio = float(rng.uniform(-1, 1)) * np.radians(30), float(rng.uniform(0.3, 2.0))
            elif kind in ("wait",):
                bearing, ratio = float(rng.choice([-1, 1])) * float(rng.uniform(60, 120)) * np.pi / 180, \
                    float(rng.uniform(0.5, 1.5))
            else:  # cross, stop, narrow
                bearing, ratio = float(rng.choice([-1, 1])) * float(rng.uniform(30, 150)) * np.pi / 180, \
                    float(rng.uniform(0.3, 2.0) if kind != "stop" else rng.uniform(0.5, 1.5))
            speed = ratio * cruise_mps
            u = np.array([np.cos(heading + bearing), np.sin(heading + bearing)])  # where it comes from, seen from p
            if kind == "wait":
                back = round(float(rng.uniform(1.2, 2.5)), 1)  # a multiple of _free_run's step
                if _free_run(p, u, back, radius + 0.3, statics) < back - 1e-9:
                    continue
                start_s = max(arrive_s - 2.0, 0.0)
            else:
                back = _free_run(p, u, 8.0 if kind != "overtake" else 10.0, radius + 0.3, statics)
                if back < 3.0:
                    continue
                start_s = max(arrive_s - back / speed, 0.0)
            ahead = 0.0 if kind == "stop" else _free_run(p, -u, 3 * size_m, radius + 0.3, statics)
            if kind != "stop" and ahead < 2.0:
                continue
            p0, p1 = p + back * u, p - ahead * u
            if kind == "stop":
                start_s = max(arrive_s - float(rng.uniform(1.0, 3.0)) - back / speed, 0.0)
            if min(np.hypot(*(p0 - start)), np.hypot(*(p0 - goal)), np.hypot(*(p1 - start)),
                   np.hypot(*(p1 - goal))) < 3.0 + radius:
                continue  # it waits or stops where the vehicle takes off or lands
            if not _escape_exists(route, s, cruise_mps, p0, p1, speed, start_s, radius, statics):
                continue
            mover = {"id": f"d{j}-{kind}", "shape": "sphere", "radius": round(radius, 2), "known": False,
                     "center": [round(float(p0[0]), 2), round(float(p0[1]), 2),
                                round(altitude_m + float(rng.uniform(-0.5, 0.5)) * radius, 2)],
                     "motion": {"waypoints": [[round(float(p0[0]), 2), round(float(p0[1]), 2)],
                                              [round(float(p1[0]), 2), round(float(p1[1]), 2)]],
                                "speed": round(speed, 2), "start_s": round(start_s, 2), "loop": False}}
            if kind == "stop":  # where it stands, a way round must stay open
                stand = {"id": "stand", "shape": "cylinder", "center": [float(p1[0]), float(p1[1]), 3.0],
                         "radius": radius, "height": 6.0}
                if not plan("agpf", _all_known(doc, [*statics, stand])).success:
                    continue
            movers.append(mover)
            used_at.append(at)
            break
    doc["obstacles"] = obstacles + movers
    doc["description"] = (f"movers scenario {seed}: {size_m:g} m, {len(known)} known, {placed} unknown, "
                          f"movers {', '.join(m['id'] for m in movers)}")
    return doc


VOLUME_KINDS = ("beam", "lowwall", "overhang", "canopy", "mover", "drop")


def _r2(v) -> float:
    return round(float(v), 2)


def _volume_obstacle(rng, kind: str, j: int, p, tangent, altitude_m: float) -> list[dict]:
    """One obstacle of the 3-D suite at route point p (with its supports): it reaches 0-0.25 m into the vehicle's
    body from above or below the scan plane (a canopy may also cut the plane a little)."""
    normal = np.array([-tangent[1], tangent[0]])
    yaw = _r2(np.degrees(np.arctan2(tangent[1], tangent[0])))
    oid = f"v{j}-{kind}"
    if kind in ("beam", "lowwall"):
        length, side = float(rng.uniform(2.5, 6.0)), float(rng.uniform(-1.0, 1.0))
        c = p + side * normal
        if kind == "beam":  # a pipe across the route, its underside 0-0.25 m above the altitude, on posts or not
            t = float(rng.uniform(0.1, 0.3))
            under = altitude_m + float(rng.uniform(0.0, 0.25))
            out = [{"id": oid, "shape": "box", "center": [_r2(c[0]), _r2(c[1]), _r2(under + t / 2)],
                    "size": [_r2(t), _r2(length), _r2(t)], "yaw_deg": yaw, "known": False}]
            if rng.random() < 0.5:
                for k, end in enumerate((-1, 1)):
                    e = c + end * (length / 2) * normal
                    top = under + t
                    out.append({"id": f"{oid}-post{k}", "shape": "cylinder", "center": [_r2(e[0]), _r2(e[1]), _r2(top / 2)],
                                "radius": _r2(rng.uniform(0.1, 0.15)), "height": _r2(top), "known": False})
            return out
        top = altitude_m - float(rng.uniform(0.0, 0.25))  # a wall whose top is 0-0.25 m below the altitude
        return [{"id": oid, "shape": "box", "center": [_r2(c[0]), _r2(c[1]), _r2(top / 2)],
                 "size": [_r2(rng.uniform(0.2, 0.4)), _r2(length), _r2(top)], "yaw_deg": yaw, "known": False}]
    if kind == "overhang":  # a slab over or beside the route, its underside 0-0.25 m above the altitude
        c = p + float(rng.uniform(-0.8, 0.8)) * normal
        h, under = float(rng.uniform(0.3, 2.0)), altitude_m + float(rng.uniform(0.0, 0.25))
        return [{"id": oid, "shape": "box", "center": [_r2(c[0]), _r2(c[1]), _r2(under + h / 2)],
                 "size": [_r2(rng.uniform(1.0, 2.5)), _r2(rng.uniform(1.0, 2.5)), _r2(h)],
                 "yaw_deg": _r2(rng.uniform(0, 180)), "known": False}]
    # a tree: a trunk through the plane and a canopy whose lowest point is 0.2 m below to 0.25 m above the altitude
    c = p + float(rng.uniform(-1.5, 1.5)) * normal
    r = float(rng.uniform(0.8, 1.5))
    centre_z = altitude_m + r + float(rng.uniform(-0.2, 0.25))
    return [{"id": oid, "shape": "sphere", "center": [_r2(c[0]), _r2(c[1]), _r2(centre_z)], "radius": _r2(r),
             "known": False},
            {"id": f"{oid}-trunk", "shape": "cylinder", "center": [_r2(c[0]), _r2(c[1]), _r2(centre_z / 2)],
             "radius": _r2(rng.uniform(0.1, 0.2)), "height": _r2(centre_z), "known": False}]


def volume_scenario_doc(seed: int, cruise_mps: float = 1.0, altitude_m: float = 3.0) -> dict:
    """The 3-D suite (`--suite 3d`): what a planar LiDAR cannot see, on a random known layout.

    - A square of 16 to 22 m, known obstacles at one per 60 m^2, 1.6 m between any two.
    - 2 to 4 unknown obstacles on or near the AGPF route, at least 3.5 m apart along it, of a kind named in the id
      (`v1-beam`), each reaching 0-0.25 m into the vehicle's 0.3 m body from above or below the scan plane:
      - `beam`: a pipe (0.1-0.3 m thick, 2.5-6 m long) across the route, underside above the altitude, on two
        posts half the time;
      - `lowwall`: a wall (2.5-6 m long) across the route, its top below the altitude;
      - `overhang`: a slab (1-2.5 m square) over or beside the route, its underside above the altitude;
      - `canopy`: a tree beside the route: a trunk through the plane and a canopy (r 0.8-1.5 m) whose lowest point
        is 0.2 m below to 0.25 m above the altitude;
      - `mover`: a sphere (r 0.3-0.5 m) whose centre is above or below the plane by its radius and 0-0.2 m,
        crossing the route at 30-150 deg and 0.3-1.5 x cruise, timed to meet the vehicle, with a way out as the
        movers suite checks it (`_escape_exists`, on its horizontal motion) and within the VLP-16's +-15 deg when it
        first comes within 5 m (`_in_view_when_near`);
      - `drop`: the same, but it starts 0.8-2 m higher (or lower) and comes down (or up) to that height on its
        way to the meeting point, then goes on across.
    - Always a way past: AGPF plans through the true map (every static obstacle known, as the flight band cuts
      it), and every obstacle keeps 2.5 m from start and goal.
    Deterministic in `seed`.
    """
    from shared.planning.planners import plan

    rng = np.random.default_rng([seed, 27])
    size_m, start, goal, (doc, known, route, s) = _square_layout(rng, f"volume{seed}", 16.0, 60.0, 1.6, altitude_m)
    length = float(s[-1])
    ends = np.array([start, goal], dtype=float)
    statics, movers, used_at = list(known), [], []
    for j in range(int(rng.integers(2, 5))):
        kind = str(rng.choice(VOLUME_KINDS))
        for _try in range(60):
            at = float(rng.uniform(3.5, max(length - 3.5, 3.6)))
            if any(abs(at - a) < 3.5 for a in used_at):
                continue
            i = min(int(np.searchsorted(s, at)), len(route) - 1)
            p, tangent = route[i], _unit_tangent(route, i)
            if kind in ("mover", "drop"):
                mover = _volume_mover(rng, j, p, tangent, at, cruise_mps, altitude_m, statics, ends, route, s,
                                      kind == "drop")
                if mover is None:
                    continue
                movers.append(mover)
            else:
                new = _volume_obstacle(rng, kind, j, p, tangent, altitude_m)
                inside = all(1.0 <= v <= size_m - 1.0 for o in new for v in o["center"][:2])
                if not inside or _gap(ends, new).min() < 2.5 \
                        or not plan("agpf", _all_known(doc, [*statics, *new])).success:
                    continue
                statics += new
            used_at.append(at)
            break
    doc["obstacles"] = statics + movers
    kinds = [o["id"] for o in doc["obstacles"] if o["id"].startswith("v") and o["id"].count("-") == 1]
    doc["description"] = f"3-D scenario {seed}: {size_m:g} m, {len(known)} known, {', '.join(kinds) or 'nothing else'}"
    return doc


def _volume_mover(rng, j: int, p, tangent, at: float, cruise_mps: float, altitude_m: float, statics, ends,
                  route, s, drop: bool = False):
    """A sphere off the scan plane crossing the route at p when the vehicle gets there (`drop`: coming down or up
    to that height on its way), or None."""
    radius = float(rng.uniform(0.3, 0.5))
    heading = float(np.arctan2(tangent[1], tangent[0]))
    bearing = float(rng.choice([-1, 1])) * float(rng.uniform(30, 150)) * np.pi / 180
    speed = float(rng.uniform(0.3, 1.5)) * cruise_mps
    u = np.array([np.cos(heading + bearing), np.sin(heading + bearing)])
    back = _free_run(p, u, 8.0, radius + 0.3, statics)
    ahead = _free_run(p, -u, 30.0, radius + 0.3, statics)
    if back < 3.0 or ahead < 2.0:
        return None
    p0, p1 = p + back * u, p - ahead * u
    if min(np.hypot(*(ends - p0).T).min(), np.hypot(*(ends - p1).T).min()) < 3.0 + radius:
        return None
    side = float(rng.choice([-1, 1]))
    z = altitude_m + side * (radius + float(rng.uniform(0.0, 0.2)))
    z0 = z + side * float(rng.uniform(0.8, 2.0)) if drop else z
    first_leg = float(np.hypot(back, z0 - z))
    start_s = max(_arrival_s(at, cruise_mps) - first_leg / speed, 0.0)
    # the movers suite's check of a way out, on the horizontal motion (a drop's first leg is slower across)
    if not _escape_exists(route, s, cruise_mps, p0, p1, speed * back / first_leg, start_s, radius, statics):
        return None
    waypoints = [[_r2(p0[0]), _r2(p0[1]), _r2(z0)], [_r2(p[0]), _r2(p[1]), _r2(z)], [_r2(p1[0]), _r2(p1[1]), _r2(z)]]
    if not _in_view_when_near(route, s, cruise_mps, Motion(np.array(waypoints), speed, start_s), radius, altitude_m):
        return None
    return {"id": f"v{j}-{'drop' if drop else 'mover'}", "shape": "sphere", "radius": _r2(radius), "known": False,
            "center": waypoints[0], "motion": {"waypoints": waypoints if drop else [w[:2] for w in waypoints[::2]],
                                                "speed": _r2(speed), "start_s": _r2(start_s), "loop": False}}


VIEW_DEG = SPINNING["vlp16"].elevations_deg[-1]  # the VLP-16's vertical field of view (+-15 deg), the suite's sensor


def _in_view_when_near(route, s, cruise_mps: float, motion: Motion, radius_m: float, altitude_m: float,
                       dt: float = 0.05) -> bool:
    """Whether a mover is within the sensor's vertical field of view (VIEW_DEG) from the vehicle flying its route
    at the moment it first comes within LIDAR_RANGE_M once under way (or never comes that near): a sphere that
    drops onto the vehicle from above the field of view is no test of a planner."""
    t, vehicle = _vehicle_on_route(route, s, cruise_mps, 6.0, dt)
    for ti, q in zip(t, vehicle):
        if ti < motion.start_s:
            continue
        c = motion.offset_at(ti)[0]
        near = float(np.hypot(*(c[:2] - q))) - radius_m
        if near <= LIDAR_RANGE_M:
            return abs(c[2] - altitude_m) - radius_m <= np.tan(np.radians(VIEW_DEG)) * max(near, 0.0)
    return True


def hindsight_route_m(doc: dict, volume: bool = False) -> float:
    """The hindsight-optimal route's length: A* on the true map (every static obstacle known); `volume`: 3-D A*
    on the true voxel map (shared.planning.volume, 0.25 m), from the start at the altitude to the goal at the
    height it is flown to (World.goal_height)."""
    from shared.planning.planners import path_length, plan

    world = _all_known(doc, [o for o in doc["obstacles"] if not o.get("motion")])
    if not volume:
        return float(plan("astar", world).length_m)
    from shared.planning.params import PlannerParams
    from shared.planning.volume import VolumeMap, VolumeParams

    result = VolumeMap(world, PlannerParams(), VolumeParams(dims="3")).plan(
        [*world.start[:2], world.altitude_m], [*world.goal[:2], world.goal_height(world.goal)])
    return float(path_length(result.astar_path)) if result.success else float("nan")


def heights_scenario_doc(seed: int, cruise_mps: float = 1.0, altitude_m: float = 3.0) -> dict:
    """The 3-D suite with goals at other heights (`--suite heights`): a `volume_scenario_doc` world with a ceiling
    1.5-4 m above the altitude and its goal on a known pad (2 x 2 m, 0.5-5 m high) at 1 m above the pad's top,
    where the vehicle lands. Always a way there: 3-D AGPF plans it through the true map (a lower pad when not).
    Deterministic in `seed`."""
    from shared.planning.params import PlannerParams
    from shared.planning.volume import VolumeMap, VolumeParams

    doc = volume_scenario_doc(seed, cruise_mps, altitude_m)
    rng = np.random.default_rng([seed, 28])
    doc["ceiling"] = float(round(altitude_m + rng.uniform(1.5, 4.0), 2))
    gx, gy = (float(v) for v in doc["goal"][:2])
    top = doc["ceiling"] - 0.3 - 1.0 - 0.5  # the goal 1 m above the pad, the body under the ceiling, 0.5 m spare
    for height in (float(rng.uniform(0.5, min(5.0, top))), 1.0, 0.5):
        pad = {"id": "pad", "shape": "box", "center": [gx, gy, height / 2], "size": [2.0, 2.0, height]}
        trial = {**doc, "obstacles": [*doc["obstacles"], pad], "goal": [gx, gy, round(height + 1.0, 2)]}
        world = _all_known(trial, [o for o in trial["obstacles"] if not o.get("motion")])
        start = [*world.start[:2], world.altitude_m]
        if VolumeMap(world, PlannerParams(), VolumeParams(dims="3")).plan(start, world.goal).success:
            trial["description"] = doc["description"] + f"; goal on a {height:.1f} m pad, ceiling {doc['ceiling']:g} m"
            return trial
    return doc


def _terrain_heights(rng, size_m: float, start, goal) -> np.ndarray:
    """The terrain suite's height field (1 m cells, terraces of 0.5 m, at most 6 m): 3-6 hills and, half the time,
    a ridge across the world between start and goal with a saddle; flat within 3 m of the start (it takes off
    from the ground)."""
    n = int(math.ceil(size_m))
    x, y = np.meshgrid(np.arange(n) + 0.5, np.arange(n) + 0.5)
    h = np.zeros((n, n))
    for _ in range(int(rng.integers(3, 7))):
        c, top, wide = rng.uniform(0, size_m, 2), rng.uniform(1.0, 3.0), rng.uniform(2.0, 5.0)
        h += top * np.exp(-((x - c[0]) ** 2 + (y - c[1]) ** 2) / (2 * wide * wide))
    if rng.random() < 0.5:  # a ridge across the diagonal's middle, square to it, from edge to edge
        u = (np.asarray(goal, float) - start) / np.linalg.norm(np.subtract(goal, start))
        along = (x - size_m / 2) * u[0] + (y - size_m / 2) * u[1] + rng.uniform(-3, 3)
        across = -(x - size_m / 2) * u[1] + (y - size_m / 2) * u[0]
        saddle = rng.uniform(-size_m / 3, size_m / 3)
        dip = 1.0 - rng.uniform(0.3, 0.6) * np.exp(-((across - saddle) ** 2) / (2 * 2.5 ** 2))
        h += rng.uniform(2.5, 4.5) * np.exp(-(along ** 2) / (2 * rng.uniform(1.5, 3.0) ** 2)) * dip
    h[np.hypot(x - start[0], y - start[1]) < 3.0] = 0.0
    h = np.round(np.minimum(h, 6.0) / 0.5) * 0.5
    h[h < 0.5] = 0.0
    return h


def terrain_scenario_doc(seed: int, cruise_mps: float = 1.0, altitude_m: float = 3.0) -> dict:
    """The terrain suite (`--suite terrain`): ground that rises and falls under the route, and what stands on it.

    - A square of 20 to 30 m of terrain (`_terrain_heights`: 1 m cells, terraces of 0.5 m, 3-6 hills of 1-3 m,
      half the time a ridge of 2.5-4.5 m across the way with a saddle), `min_agl` 0.5-1.5 m, a ceiling 2.5-4 m above the terrain's top and
      min_agl; start and goal 2 m in from opposite corners, the start on flat ground, the goal on the ground
      (flown to at the floor there, landed on the terrain).
    - 2-5 unknown obstacles near the 3-D route over the known terrain, of a kind named in the id (`t1-tree`):
      - `tree`: a trunk (r 0.1-0.2 m) from the ground to a canopy (r 0.8-1.5 m) whose centre is within 0.6 m of the
        route's height there, 0-1.5 m beside the route;
      - `boulder`: a sphere (r 0.5-1.2 m) sunk 30 % into the ground under the route, 0-1 m beside it;
      - `mast`: a thin cylinder (r 0.1-0.15 m) from the ground to 1-3 m above the route, 0-1 m beside it.
    - Always a way: 3-D AGPF plans through the true map (every obstacle known), and every obstacle keeps 2.5 m
      from start and goal.
    Deterministic in `seed`.
    """
    from shared.planning.params import PlannerParams
    from shared.planning.volume import VolumeMap, VolumeParams

    rng = np.random.default_rng([seed, 30])
    size_m = float(round(rng.uniform(20.0, 30.0), 1))
    start, goal = [2.0, 2.0], [size_m - 2.0, size_m - 2.0]
    heights = _terrain_heights(rng, size_m, start, goal)
    min_agl = float(round(rng.uniform(0.5, 1.5), 2))
    doc = {"name": f"terrain{seed}", "bounds": {"min": [0, 0], "max": [size_m, size_m]}, "altitude": altitude_m,
           "min_agl": min_agl, "ceiling": float(round(heights.max() + min_agl + rng.uniform(2.5, 4.0), 2)),
           "start": [*start, altitude_m], "goal": [*goal, 0.0],
           "terrain": {"origin": [0, 0], "cell_m": 1.0, "heights": heights.tolist()}, "obstacles": []}
    doc["ceiling"] = max(doc["ceiling"], altitude_m + 1.5)

    def route(obstacles):
        world = parse_world({**doc, "obstacles": [{**o, "known": True} for o in obstacles]})
        r = VolumeMap(world, PlannerParams(), VolumeParams(dims="3")).plan(
            [*start, altitude_m], [*goal, world.goal_height(world.goal)])
        return world, (r.path if r.success else None)

    world, path = route([])
    if path is None:  # no way over this terrain (a ceiling too low): flatten it
        doc["terrain"]["heights"] = (heights * 0.5).round(0).tolist()
        world, path = route([])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))])
    s = np.arange(0.0, arc[-1], 0.25)
    dense = np.column_stack([np.interp(s, arc, path[:, k]) for k in range(3)])  # every 0.25 m across
    obstacles, used_at, ends = [], [], np.array([start, goal], dtype=float)
    for j in range(int(rng.integers(2, 6))):
        kind = str(rng.choice(TERRAIN_KINDS))
        for _try in range(40):
            at = float(rng.uniform(3.0, max(s[-1] - 3.0, 3.1)))
            if any(abs(at - a) < 3.0 for a in used_at):
                continue
            i = min(int(np.searchsorted(s, at)), len(dense) - 1)
            tangent = dense[min(i + 1, len(dense) - 1), :2] - dense[max(i - 1, 0), :2]
            normal = np.array([-tangent[1], tangent[0]]) / max(float(np.linalg.norm(tangent)), 1e-9)
            new = _terrain_obstacle(rng, kind, j, dense[i, :2] + normal * float(rng.uniform(-1.5, 1.5)) *
                                    (1.0 if kind == "tree" else 2 / 3), float(dense[i, 2]), world)
            if _gap(ends, new).min() < 2.5 or not all(0.5 <= v <= size_m - 0.5 for o in new for v in o["center"][:2]):
                continue
            if route([*obstacles, *new])[1] is None:
                continue
            obstacles += new
            used_at.append(at)
            break
    doc["obstacles"] = obstacles
    kinds = [o["id"] for o in obstacles if o["id"].count("-") == 1]
    doc["description"] = (f"terrain scenario {seed}: {size_m:g} m, terrain to {heights.max():g} m, min_agl "
                          f"{min_agl:g} m, ceiling {doc['ceiling']:g} m, {', '.join(kinds) or 'nothing else'}")
    return doc


TERRAIN_KINDS = ("tree", "boulder", "mast")


def _terrain_obstacle(rng, kind: str, j: int, xy, route_z: float, world) -> list[dict]:
    """One unknown obstacle of the terrain suite standing on the ground at xy, the route at route_z there."""
    ground = float(world.terrain.height_at(xy[0], xy[1]))
    oid, x, y = f"t{j}-{kind}", _r2(xy[0]), _r2(xy[1])
    if kind == "tree":
        r = float(rng.uniform(0.8, 1.5))
        z = max(route_z + float(rng.uniform(-0.6, 0.6)), ground + r + 0.3)
        return [{"id": oid, "shape": "sphere", "center": [x, y, _r2(z)], "radius": _r2(r), "known": False},
                {"id": f"{oid}-trunk", "shape": "cylinder", "center": [x, y, _r2(z / 2)],
                 "radius": _r2(rng.uniform(0.1, 0.2)), "height": _r2(z), "known": False}]
    if kind == "boulder":
        r = float(rng.uniform(0.5, 1.2))
        return [{"id": oid, "shape": "sphere", "center": [x, y, _r2(ground + 0.4 * r)], "radius": _r2(r),
                 "known": False}]
    top = route_z + float(rng.uniform(1.0, 3.0))
    return [{"id": oid, "shape": "cylinder", "center": [x, y, _r2(top / 2)], "radius": _r2(rng.uniform(0.1, 0.15)),
             "height": _r2(top), "known": False}]


CORRIDOR_KINDS = ("door", "overtake", "stop")
CLIMB_MPS, CLIMB_ACCEL_MPS2 = 1.0, 1.0  # the generator's vertical escape: the climb rate, half the envelope's


def _vertical_escape_exists(t, vehicle, mover, radius_m: float, known_at: int, z0: float, floor: float,
                            top: float, dt: float) -> bool:
    """Whether a point mass can keep a mover's radius + 0.35 m (in 3-D) by going over or under it: flying the route
    as expected until REACT_S after the mover is known (index known_at), then braking to a stop at
    ESCAPE_ACCEL_MPS2 (or flying on) while it climbs or sinks at CLIMB_ACCEL_MPS2 up to CLIMB_MPS, between floor
    and top (the body's centre). `vehicle`: (T, 2) along the route at times t; `mover`: (T, 3)."""
    k = min(known_at + int(round(REACT_S / dt)), len(t) - 1)
    gap = np.linalg.norm(np.column_stack([vehicle, np.full(len(t), z0)]) - mover, axis=1)
    if gap[:k + 1].min() < radius_m + 0.35:
        return False  # it touches before the vehicle could act
    v0 = (vehicle[min(k + 1, len(t) - 1)] - vehicle[k]) / dt
    speed0 = float(np.hypot(*v0))
    u = v0 / max(speed0, 1e-9)
    tau = t[k:] - t[k]
    ramp = CLIMB_MPS / CLIMB_ACCEL_MPS2
    along = np.where(tau < ramp, 0.5 * CLIMB_ACCEL_MPS2 * tau ** 2, 0.5 * CLIMB_MPS * ramp + CLIMB_MPS * (tau - ramp))
    for brake in (True, False):
        stop = np.minimum(tau, speed0 / ESCAPE_ACCEL_MPS2)  # braking, then standing
        run = speed0 * stop - 0.5 * ESCAPE_ACCEL_MPS2 * stop ** 2 if brake else speed0 * tau
        xy = vehicle[k] + run[:, None] * u
        for goal in (top, floor):
            z = z0 + math.copysign(1.0, goal - z0) * np.minimum(along, abs(goal - z0))
            if np.linalg.norm(np.column_stack([xy, z]) - mover[k:], axis=1).min() >= radius_m + 0.35:
                return True
    return False


def corridor_scenario_doc(seed: int, cruise_mps: float = 1.0, altitude_m: float = 3.0) -> dict:
    """The corridors suite (`--suite corridors`): movers in a corridor too narrow to pass them beside, where the
    only way out is over or under them (a 3-D LiDAR's and 3-D flight's test; with a planar one there is none).

    - A straight corridor 12-20 m long between known walls that reach the ceiling, 1.5 m wide to 1.1 m more than
      the mover's diameter (r 0.3-0.5 m: no way past it beside); the route at 1.5-2.5 m, the ceiling 2.2-3.2 m
      above it, the floor at 0.5 m.
    - 1 or 2 spheres in the flight band, each out of a side door from the space behind the wall, where
      it waits unseen (the door 1.2 m wider than the sphere), of a kind named in its id (`d0-door`):
      - `door`: out of a door ahead and head-on down the corridor, at 0.5-1.5 x cruise, when the vehicle is
        3.5-6 m short of the door;
      - `overtake`: out of a door behind the vehicle (2-4 m behind it) and after it at 1.3-2 x cruise, catching
        it in the corridor;
      - `stop`: out of a door ahead, it stops in the corridor 1-3 s before the vehicle arrives, and stays.
    - A feasible escape, checked (`_vertical_escape_exists`): from REACT_S after the mover is known (in the
      corridor and within 5 m, or moving there), a point mass braking at 1 m/s^2 (or flying on) and climbing or
      sinking at 1 m/s^2 up to 1 m/s keeps 0.35 m from it in 3-D.
    Deterministic in `seed`."""
    rng = np.random.default_rng([seed, 29])
    alt = float(round(rng.uniform(1.5, 2.5), 2))
    ceiling = float(round(alt + rng.uniform(2.2, 3.2), 2))
    length = float(round(rng.uniform(12.0, 20.0), 1))
    x0, x1, yc = 3.0, 3.0 + length, 6.0
    start, goal = [1.0, yc, alt], [x1 + 2.0, yc, alt]
    doc = {"name": f"corridors{seed}", "bounds": {"min": [-2.0, 0.0], "max": [x1 + 5.0, 12.0]}, "altitude": alt,
           "ceiling": ceiling, "start": start, "goal": goal}
    route = np.array([start[:2], goal[:2]])
    s = np.array([0.0, goal[0] - start[0]])
    t, vehicle = _vehicle_on_route(route, s, cruise_mps, 6.0, 0.05)
    n_movers = int(rng.integers(1, 3))
    radius = float(round(rng.uniform(0.3, 0.5), 2))
    width = float(round(rng.uniform(1.5, 2 * radius + 1.1), 2))
    movers, doors = [], []
    for j in range(n_movers):
        kind = str(rng.choice(CORRIDOR_KINDS))
        for _try in range(60):
            side = float(rng.choice([-1.0, 1.0]))
            room_y = yc + side * (width / 2 + 2.5)
            z = float(round(alt + rng.uniform(-0.3, 0.3) * radius, 2))
            if kind == "overtake":
                door = float(rng.uniform(x0 + 1.5, x0 + 5.0))
                speed = float(rng.uniform(1.3, 2.0)) * cruise_mps
                behind = float(rng.uniform(2.0, 4.0))
                enter_s = _arrival_s(door - start[0] + behind, cruise_mps)
                end = [x1 + 4.0, yc]
            else:
                door = float(rng.uniform(x0 + 6.0, x1 - 1.5))
                speed = float(rng.uniform(0.5, 1.5)) * cruise_mps
                short = float(rng.uniform(3.5, 6.0)) if kind == "door" else 0.0
                enter_s = (_arrival_s(door - start[0] - short, cruise_mps) if kind == "door" else
                           _arrival_s(door - start[0], cruise_mps) - float(rng.uniform(1.0, 3.0)))
                end = [-2.0, yc] if kind == "door" else [door, yc]
            if any(abs(door - d) < 3.0 for d in doors) or enter_s < 1.0:
                continue
            start_s = enter_s - abs(room_y - yc) / speed
            if start_s < 0.5:
                continue
            waypoints = [[_r2(door), _r2(room_y)], [_r2(door), yc]] + ([[_r2(end[0]), yc]] if kind != "stop" else [])
            motion = Motion(np.array([[*w, z] for w in waypoints]), speed, start_s)
            mover = np.array([motion.offset_at(float(x))[0] for x in t])
            inside = np.abs(mover[:, 1] - yc) <= width / 2
            near = np.nonzero(inside & (np.hypot(*(vehicle - mover[:, :2]).T) <= LIDAR_RANGE_M))[0]
            if kind == "overtake":  # it must catch the vehicle before the corridor's end
                gap = np.hypot(*(vehicle - mover[:, :2]).T)
                if not len(near) or gap[near[0]:].min() > radius + 0.3 or \
                        vehicle[near[0] + int(np.argmin(gap[near[0]:])), 0] > x1 - 1.0:
                    continue
            if len(near) and not _vertical_escape_exists(t, vehicle, mover, radius, int(near[0]), alt,
                                                         0.5, ceiling - 0.35, 0.05):
                continue
            movers.append({"id": f"d{j}-{kind}", "shape": "sphere", "radius": radius, "known": False,
                           "center": [_r2(door), _r2(room_y), z],
                           "motion": {"waypoints": waypoints, "speed": _r2(speed), "start_s": _r2(start_s),
                                      "loop": False}})
            doors.append(door)
            break
    walls = []
    for k, side in enumerate((-1.0, 1.0)):
        y = yc + side * (width / 2 + 0.1)
        cuts = sorted(d for d, m in zip(doors, movers) if (m["center"][1] - yc) * side > 0)
        edges = [x0] + [v for d in cuts for v in (d - 0.6 - radius, d + 0.6 + radius)] + [x1]
        for i in range(0, len(edges), 2):
            a, b = edges[i], edges[i + 1]
            if b - a > 0.05:
                walls.append({"id": f"wall{k}_{i // 2}", "shape": "box", "center": [_r2((a + b) / 2), _r2(y), ceiling / 2],
                              "size": [_r2(b - a), 0.2, ceiling]})
    doc["obstacles"] = walls + movers
    doc["description"] = (f"corridors scenario {seed}: {length:g} m long, {width:g} m wide, route at {alt:g} m, "
                          f"ceiling {ceiling:g} m; movers {', '.join(m['id'] for m in movers) or 'none'}")
    return doc


SUITES = {"wide": wide_scenario_doc, "classic": random_scenario_doc, "blocked": blocked_scenario_doc,
          "movers": movers_scenario_doc, "3d": volume_scenario_doc, "heights": heights_scenario_doc,
          "terrain": terrain_scenario_doc, "corridors": corridor_scenario_doc}
TIMED_SUITES = ("movers", "3d", "heights", "terrain", "corridors")  # their movers are timed to the vehicle's cruise
VOLUME_SUITES = ("3d", "heights", "terrain", "corridors")  # flown with a 3-D LiDAR unless lidar.model is set
