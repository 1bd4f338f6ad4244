"""Seeded world generators (benchmarks and tests)."""

from __future__ import annotations

import numpy as np

from shared.world.model import World, parse_world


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


def random_scenario_doc(seed: int, size_m: float = 20.0, n_known: int = 8, n_unknown: int = 3,
                        moving: bool | None = None, cruise_mps: float = 1.0, altitude_m: float = 3.0,
                        min_gap_m: float = 1.6) -> dict:
    """A closed-loop scenario: known obstacles, unknown cylinders on and beside the AGPF global route,
    and (with `moving`, or at random when None) one sphere timed to cross the route as the vehicle arrives.

    Every obstacle keeps `min_gap_m` of free space to every other (a way round always exists) and
    2.5 m to start and goal. Deterministic in `seed`.
    """
    from shared.world.geometry import resample_polyline
    from shared.planning.planners import plan

    rng = np.random.default_rng(seed)
    start = [1.5, 1.5]
    goal = [size_m - 1.5, size_m - 1.5]
    for _attempt in range(50):
        known = []
        while len(known) < n_known:
            c = rng.uniform(2.0, size_m - 2.0, 2)
            half = float(rng.uniform(0.3, 1.2))
            if min(np.hypot(*(c - start)), np.hypot(*(c - goal))) < 2.5 + half * 1.5:
                continue
            h = 6.0
            if rng.random() < 0.5:
                o = {"id": f"k{len(known)}", "shape": "box", "center": [round(float(c[0]), 2), round(float(c[1]), 2), 3.0],
                     "size": [round(2 * half, 2), round(float(rng.uniform(0.6, 2.4)), 2), h],
                     "yaw_deg": round(float(rng.uniform(0, 180)), 1), "known": True}
            else:
                o = {"id": f"k{len(known)}", "shape": "cylinder", "center": [round(float(c[0]), 2), round(float(c[1]), 2), 3.0],
                     "radius": round(half, 2), "height": h, "known": True}
            if all(_surface_gap(o, k) >= min_gap_m for k in known):
                known.append(o)
        doc = {"name": f"scenario{seed}", "bounds": {"min": [0, 0], "max": [size_m, size_m]}, "altitude": altitude_m,
               "start": [*start, altitude_m], "goal": [*goal, altitude_m], "obstacles": known}
        result = plan("agpf", parse_world(doc))
        if result.success:
            break
    else:  # pragma: no cover - 50 failed layouts in a row
        raise RuntimeError(f"no plannable layout for seed {seed}")
    route = resample_polyline(result.path, 0.1)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
    length = float(s[-1])
    obstacles = list(known)
    placed = 0
    for _try in range(200):
        if placed >= n_unknown:
            break
        at = float(rng.uniform(4.0, length - 4.0))
        i = int(np.searchsorted(s, at))
        tangent = route[min(i + 1, len(route) - 1)] - route[max(i - 1, 0)]
        normal = np.array([-tangent[1], tangent[0]]) / max(np.hypot(*tangent), 1e-9)
        offset = 0.0 if rng.random() < 0.7 else float(rng.choice([-1, 1]) * rng.uniform(0.7, 1.5))
        c = route[i] + offset * normal
        o = {"id": f"u{placed}", "shape": "cylinder", "center": [round(float(c[0]), 2), round(float(c[1]), 2), 3.0],
             "radius": round(float(rng.uniform(0.2, 0.5)), 2), "height": 6.0, "known": False}
        if min(np.hypot(*(c - start)), np.hypot(*(c - goal))) < 3.0:
            continue
        if not (1.0 <= c[0] <= size_m - 1.0 and 1.0 <= c[1] <= size_m - 1.0):
            continue
        if all(_surface_gap(o, k) >= min_gap_m for k in obstacles):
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
