"""`agpf bench 3d`: the 3-D global plan on a 100 x 100 x 30 m city (issue 28's figures: A* and the rollout).

A random city (seed): buildings of 3-28 m, trees (a trunk and a canopy), and beams between 2 and 10 m, in
100 x 100 m up to 30 m. At 0.5 m and 0.25 m voxels (inflated 0.5 m): the time to voxelize the world, the 3-D
A*'s first search (its workspace allocated) and its median of three more, the voxels it expanded, the path's
length against the straight line, the memory of the grid and the search; then the 3-D AGPF rollout along the
A* waypoints (the surface cloud's extraction and the rollout, its second run: the first compiles), and the
plan's total (voxelize + first search + surface + rollout); and the guided search planner_global runs on grids of
more than 2 M voxels (corridor_astar3d: at twice the voxel first, then within a corridor of that path), its time
and its cost against the optimum. Two goals: across the city at 2 m above the ground, and onto the tallest
building's roof.

Replans (`bench_3d_replan`, at both voxels, the goal across): 3-D D* Lite's first search from the goal, then a
flight along its path: every 3 m an unknown obstacle appears 3-5 m ahead on the route (a wall across it,
1.5-4 m wide and 1-4 m high, or a sphere on it, r 0.3-1 m; inflated 0.5 m), its voxels are told to D* Lite and
the route repaired from where the vehicle is; 3-D A* from scratch on the same grid gives the cost it must match
and the time it takes.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from agpf.bench.timing import timed
from shared.errors import NoPath
from shared.planning.astar3d import Workspace3d, astar3d, corridor_astar3d
from shared.planning.dstar_lite import DStarLite
from shared.planning.grid3d import voxelize
from shared.planning.params import PlannerParams
from shared.planning.rollout3d import rollout3d, surface_cloud
from shared.planning.volume import GUIDE_RADIUS
from shared.world.model import parse_world

SIZE_M, CEILING_M = 100.0, 30.0
CELLS_M = (0.5, 0.25)


def city_doc(seed: int) -> dict:
    """A random city of buildings, trees and beams (deterministic in seed)."""
    rng = np.random.default_rng([seed, 28])
    obstacles = []

    def clear(x, y, r):
        return min(np.hypot(x - 2, y - 2), np.hypot(x - 98, y - 98)) > r + 4

    while len([o for o in obstacles if o["id"].startswith("bldg")]) < 60:
        x, y = rng.uniform(8, 92, 2)
        w, d, h = rng.uniform(4, 12), rng.uniform(4, 12), rng.uniform(3, 28)
        if clear(x, y, max(w, d)):
            obstacles.append({"id": f"bldg{len(obstacles)}", "shape": "box", "center": [x, y, h / 2],
                              "size": [w, d, h], "yaw_deg": float(rng.uniform(0, 90))})
    for k in range(80):
        x, y = rng.uniform(4, 96, 2)
        trunk, r = rng.uniform(2, 6), rng.uniform(1.5, 3)
        if clear(x, y, r):
            obstacles += [{"id": f"t{k}", "shape": "cylinder", "center": [x, y, trunk / 2],
                           "radius": float(rng.uniform(0.2, 0.4)), "height": trunk},
                          {"id": f"c{k}", "shape": "sphere", "center": [x, y, trunk + r * 0.8], "radius": r}]
    for k in range(20):
        x, y = rng.uniform(10, 90, 2)
        z, length = rng.uniform(2, 10), rng.uniform(10, 30)
        obstacles.append({"id": f"beam{k}", "shape": "box", "center": [x, y, z], "size": [length, 0.3, 0.3],
                          "yaw_deg": float(rng.uniform(0, 180))})
    for o in obstacles:  # plain floats for the schema
        o["center"] = [float(v) for v in o["center"]]
        if "size" in o:
            o["size"] = [float(v) for v in o["size"]]
        for f in ("radius", "height", "yaw_deg"):
            if f in o:
                o[f] = float(o[f])
    return {"name": f"city{seed}", "bounds": {"min": [0, 0], "max": [SIZE_M, SIZE_M]}, "altitude": 2.0,
            "start": [2.0, 2.0, 2.0], "goal": [98.0, 98.0, 2.0], "obstacles": obstacles,
            "description": f"agpf bench 3d city {seed}: 60 buildings, 80 trees, 20 beams"}


def bench_3d(seed: int = 0, climb_cost: float = 0.5) -> dict:
    world = parse_world(city_doc(seed))
    tallest = max((o for o in world.obstacles if o.id.startswith("bldg")), key=lambda o: o.z_range[1])
    roof = np.array([tallest.center[0], tallest.center[1], tallest.z_range[1] + 1.0])
    astar3d(np.zeros((2, 2, 2), bool), (0, 0, 0), (1, 1, 1))  # compiled (numba's cache), not timed
    params = PlannerParams()
    cases = []
    for cell in CELLS_M:
        grid, t_map = timed(lambda: voxelize(world.obstacles, [0, 0, 0], [SIZE_M, SIZE_M, CEILING_M], cell, 0.5), 1)
        start = grid.voxel_of(world.start)
        for name, goal in (("across", world.goal), ("rooftop", roof)):
            g = grid.voxel_of(goal)
            w = Workspace3d()
            (cells, cost, expanded), cold = timed(lambda: astar3d(grid.inflated, start, g, climb_cost, w), 1)
            _, warm = timed(lambda: astar3d(grid.inflated, start, g, climb_cost, w), 3)
            ws, wc = Workspace3d(), Workspace3d()
            (_, guided_cost, guided_n), guided_cold = timed(
                lambda: corridor_astar3d(grid.inflated, start, g, climb_cost, GUIDE_RADIUS, ws, wc), 1)
            _, guided_warm = timed(lambda: corridor_astar3d(grid.inflated, start, g, climb_cost, GUIDE_RADIUS, ws, wc), 3)
            pts = grid.centres(cells)
            length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
            cloud, t_surface = timed(lambda: surface_cloud(grid, params.d_O, params.cloud_spacing_m), 1)
            steps = int(params.max_steps_factor * length / params.delta_m)
            rollout3d(world.start, goal, pts, cloud, grid, params, steps)  # the first run loads the kernel
            (path, reason), t_roll = timed(lambda: rollout3d(world.start, goal, pts, cloud, grid, params, steps), 1)
            cases.append({"cell_m": cell, "goal": name, "voxels": int(np.prod(grid.shape)),
                          "voxelize_s": t_map["median_s"], "first_s": cold["median_s"], "median_s": warm["median_s"],
                          "expanded": expanded, "length_m": length,
                          "straight_m": float(np.linalg.norm(np.asarray(goal) - world.start)),
                          "climb_m": float(np.clip(np.diff(pts[:, 2]), 0, None).sum()),
                          "grid_mb": grid.nbytes() / 1e6, "search_mb": w.nbytes() / 1e6,
                          "surface_s": t_surface["median_s"], "surface_points": len(cloud.points),
                          "rollout_s": t_roll["median_s"],
                          "rollout": reason, "rollout_length_m": float(np.linalg.norm(np.diff(path, axis=0),
                                                                                      axis=1).sum()),
                          "plan_s": sum(t["median_s"] for t in (t_map, cold, t_surface, t_roll)),
                          # guided: at twice the voxel first, then within GUIDE_RADIUS coarse voxels of that path
                          "guided_first_s": guided_cold["median_s"], "guided_median_s": guided_warm["median_s"],
                          "guided_expanded": guided_n, "guided_cost_over_optimal": guided_cost / cost,
                          "plan_guided_s": sum(t["median_s"] for t in (t_map, guided_cold, t_surface, t_roll))})
    service = [_service_plan(seed, cell, climb_cost, {"across": world.goal, "rooftop": roof}) for cell in CELLS_M]
    replans = [bench_3d_replan(world, cell, climb_cost, seed) for cell in CELLS_M]
    _print(cases, seed, climb_cost)
    _print_service(service)
    _print_replans(replans)
    return {"bench": "3d", "seed": seed, "climb_cost": climb_cost, "world": world.name, "cases": cases,
            "service": service, "replans": replans}


def _service_plan(seed: int, cell: float, climb_cost: float, goals: dict) -> dict:
    """What planner_global itself does on the city (ceiling 30 m): its VolumeMap built from the world file, then
    the first plan of each goal (guided search, surface, rollout) and the same plan again."""
    from shared.planning.volume import VolumeMap, VolumeParams

    world = parse_world({**city_doc(seed), "ceiling": CEILING_M})
    vm, build = timed(lambda: VolumeMap(world, PlannerParams(), VolumeParams(voxel_m=cell, climb_cost=climb_cost)), 1)
    out = {"cell_m": cell, "build_s": build["median_s"], "plans": []}
    for name, goal in goals.items():
        result, first = timed(lambda: vm.plan(world.start, goal), 1)
        _, again = timed(lambda: vm.plan(world.start, goal), 1)
        out["plans"].append({"goal": name, "first_s": first["median_s"], "again_s": again["median_s"],
                             "reason": result.reason, "success": bool(result.success)})
    return out


def _print_service(service: list[dict]) -> None:
    out = sys.stderr
    print(f"\nplanner_global's VolumeMap (the world file to the first path: what a mission waits for)\n"
          f"{'voxel':>6} {'build':>7} {'goal':>8} {'first plan':>11} {'again':>7} {'build + first':>14}  result",
          file=out)
    for c in service:
        for p in c["plans"]:
            print(f"{c['cell_m']:5.2f}m {c['build_s']:6.2f}s {p['goal']:>8} {p['first_s']:10.2f}s {p['again_s']:6.2f}s"
                  f" {c['build_s'] + p['first_s']:13.2f}s  {p['reason']}", file=out)


def _discovery(rng, doc: dict, route: np.ndarray, at: int, n: int):
    """An unknown obstacle 3-5 m ahead of route point `at` (m, (N, 3)): a wall across the route or a sphere on it."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
    i = min(int(np.searchsorted(s, s[at] + rng.uniform(3.0, 5.0))), len(route) - 1)
    tangent = route[min(i + 1, len(route) - 1)] - route[max(i - 1, 0)]
    c = [float(v) for v in route[i]]
    if rng.random() < 0.5:
        yaw = math.degrees(math.atan2(tangent[1], tangent[0])) + 90.0
        o = {"id": f"w{n}", "shape": "box", "center": c, "yaw_deg": yaw,
             "size": [float(rng.uniform(1.5, 4.0)), 0.3, float(rng.uniform(1.0, 4.0))]}
    else:
        o = {"id": f"s{n}", "shape": "sphere", "center": c, "radius": float(rng.uniform(0.3, 1.0))}
    return parse_world({**doc, "obstacles": [o]}).obstacles[0]


def bench_3d_replan(world, cell: float, climb_cost: float, seed: int, replans: int = 20,
                    step_m: float = 3.0) -> dict:
    """3-D D* Lite along a flight that discovers obstacles ahead, against 3-D A* from scratch on the same grid."""
    doc = city_doc(seed)
    grid = voxelize(world.obstacles, [0, 0, 0], [SIZE_M, SIZE_M, CEILING_M], cell, 0.5)
    blocked = grid.inflated.copy()
    s, goal = grid.voxel_of(world.start), grid.voxel_of(world.goal)
    t0 = time.perf_counter()
    search = DStarLite(blocked, goal, climb_cost=climb_cost)
    cells, _, first = search.plan(s)
    first_s = time.perf_counter() - t0
    rng = np.random.default_rng([seed, 28, 2])
    rows = []
    for n in range(replans):
        route = grid.centres(cells)
        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
        if along[-1] < step_m + 6.0:
            break
        at = int(np.searchsorted(along, step_m))
        s = tuple(int(v) for v in cells[at])
        zone = voxelize([_discovery(rng, doc, route, at, n)], [0, 0, 0], [SIZE_M, SIZE_M, CEILING_M], cell,
                        0.5).inflated
        zone[s[2], s[1], s[0]] = zone[goal[2], goal[1], goal[0]] = False
        new = np.argwhere(zone & ~blocked)[:, ::-1]
        blocked |= zone
        t0 = time.perf_counter()
        search.set_blocked(new, True)
        try:
            cells_d, cost_d, exp_d = search.plan(s)
        except NoPath:
            break
        t_d = time.perf_counter() - t0
        t0 = time.perf_counter()
        _, cost_a, exp_a = astar3d(blocked, s, goal, climb_cost)
        t_a = time.perf_counter() - t0
        rows.append({"changed": len(new), "dstar_ms": 1e3 * t_d, "dstar_expanded": exp_d, "astar_ms": 1e3 * t_a,
                     "astar_expanded": exp_a, "cost_gap": abs(cost_d - cost_a) / max(cost_a, 1e-9)})
        cells = cells_d

    def pct(key):
        a = np.array([r[key] for r in rows], dtype=float)
        return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99))} if len(a) else None

    return {"cell_m": cell, "voxels": int(blocked.size), "first_s": first_s, "first_expanded": first,
            "dstar_mb": search.nbytes() / 1e6, "replans": len(rows),
            "changed_voxels": pct("changed"), "dstar_ms": pct("dstar_ms"), "dstar_expanded": pct("dstar_expanded"),
            "astar_ms": pct("astar_ms"), "astar_expanded": pct("astar_expanded"),
            "max_cost_gap": max((r["cost_gap"] for r in rows), default=None)}


def _print_replans(replans: list[dict]) -> None:
    out = sys.stderr
    print("\nreplans: 3-D D* Lite (the goal across; an obstacle found 3-5 m ahead every 3 m) against 3-D A* from "
          "scratch on the same grid", file=out)
    print(f"{'voxel':>6} {'first search':>13} {'memory':>8} {'replans':>8} {'changed p50':>12}"
          f" {'D* Lite p50 / p99':>18} {'expanded p50':>13} {'A* p50':>9} {'expanded p50':>13} {'cost gap':>9}",
          file=out)
    for r in replans:
        if not r["replans"]:
            print(f"{r['cell_m']:5.2f}m no replan", file=out)
            continue
        print(f"{r['cell_m']:5.2f}m {r['first_s']:12.2f}s {r['dstar_mb']:5.0f} MB {r['replans']:8d}"
              f" {r['changed_voxels']['p50']:12,.0f} {r['dstar_ms']['p50']:8.1f} / {r['dstar_ms']['p99']:5.1f} ms"
              f" {r['dstar_expanded']['p50']:13,.0f} {r['astar_ms']['p50']:6.0f} ms {r['astar_expanded']['p50']:13,.0f}"
              f" {r['max_cost_gap']:9.1e}", file=out)


def _print(cases: list[dict], seed: int, climb_cost: float) -> None:
    out = sys.stderr
    print(f"\nagpf bench 3d — city {seed}, 100 x 100 x 30 m, inflated 0.5 m, climb_cost {climb_cost}: 3-D A*",
          file=out)
    print(f"{'voxel':>6} {'goal':>8} {'voxels':>11} {'voxelize':>9} {'first':>8} {'median':>8} {'expanded':>10}"
          f" {'length / straight':>18} {'climb':>6} {'grid+search':>12}", file=out)
    for c in cases:
        print(f"{c['cell_m']:5.2f}m {c['goal']:>8} {c['voxels']:11,d} {c['voxelize_s']:8.2f}s {c['first_s']:7.2f}s"
              f" {c['median_s']:7.2f}s {c['expanded']:10,d} {c['length_m']:8.1f} / {c['straight_m']:5.1f} m"
              f" {c['climb_m']:5.1f}m {c['grid_mb'] + c['search_mb']:9.0f} MB", file=out)
    print(f"\n{'voxel':>6} {'goal':>8} {'surface':>9} {'points':>9} {'rollout':>8} {'ends':>9} {'length':>8}"
          f" {'plan (voxelize + first search + surface + rollout)':>52}", file=out)
    for c in cases:
        print(f"{c['cell_m']:5.2f}m {c['goal']:>8} {c['surface_s']:8.2f}s {c['surface_points']:9,d} {c['rollout_s']:7.2f}s"
              f" {c['rollout']:>9} {c['rollout_length_m']:6.1f} m {c['plan_s']:51.2f}s", file=out)
    print(f"\n{'voxel':>6} {'goal':>8} {'guided first':>13} {'median':>8} {'expanded':>10} {'cost / optimal':>15}"
          f" {'plan, guided':>13}", file=out)
    for c in cases:
        print(f"{c['cell_m']:5.2f}m {c['goal']:>8} {c['guided_first_s']:12.2f}s {c['guided_median_s']:7.2f}s"
              f" {c['guided_expanded']:10,d} {c['guided_cost_over_optimal']:15.4f} {c['plan_guided_s']:12.2f}s",
              file=out)
