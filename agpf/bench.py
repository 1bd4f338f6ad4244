"""`agpf bench global`: planning speed against the issue's targets, with references measured in the same run.

Cases: map1, map2 and a generated 100 m x 100 m world (1000 x 1000 cells).
Per case: our A*, pyastar2d (C++ A*, optional `bench` extra) on the same
blocked grid, AGPF (A* + rollout), our rollout alone, and the straightforward
rollout that sums every obstacle point at every step in NumPy.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import replace

import numpy as np

from agpf.timing import timed
from shared.generate import random_world
from shared.planners import KnownMap, astar_path, path_length, plan, search_problem, step_budget, warm_up
from shared.params import PlannerParams
from shared.rollout import AGPF, reference_rollout, rollout
from shared.world import load_world

log = logging.getLogger("agpf.bench")

REFERENCE_STEP_CAP = 400  # on the large world the reference runs this many steps; its per-step cost is compared


def _pyastar(known: KnownMap, runs: int):
    try:
        import pyastar2d
    except ImportError:
        return None
    blocked, s, g = search_problem(known, known.world.start[:2], known.world.goal[:2])
    weights = np.where(blocked, np.inf, 1.0).astype(np.float32)
    # pyastar2d indexes (row, col) = (iy, ix)
    path, timing = timed(lambda: pyastar2d.astar_path(weights, (s[1], s[0]), (g[1], g[0]), allow_diagonal=True),
                           runs)
    length = path_length(path[:, ::-1].astype(float) * known.grid.cell_m) if path is not None else float("nan")
    return {**timing, "length_m": length}


def bench_case(name: str, known: KnownMap, params: PlannerParams, runs: int) -> dict:
    world = known.world
    start, goal = world.start[:2], world.goal[:2]
    (wps, expanded), t_astar = timed(lambda: astar_path(known, start, goal), runs)
    octile = KnownMap(world, grid=known.grid, cloud=known.cloud, params=replace(known.params, heuristic="octile"))
    (wps_oct, expanded_oct), t_oct = timed(lambda: astar_path(octile, start, goal), runs)
    result, t_agpf = timed(lambda: plan("agpf", known, params=params), runs)
    steps = step_budget(params, path_length(wps))
    grid = known.grid

    def ours():
        return rollout(AGPF, start, goal, wps, known.cloud, grid.occupied, grid.origin, grid.cell_m, params, steps)

    (path, reason), t_roll = timed(ours, runs)
    points = known.cloud.points3d()
    cap = steps if known.cloud.n_points * steps < 3e9 else REFERENCE_STEP_CAP
    ref_runs = 1 if cap == REFERENCE_STEP_CAP else min(runs, 3)
    (ref_path, ref_reason), t_ref = timed(
        lambda: reference_rollout(AGPF, start, goal, wps, points, grid.occupied, grid.origin, grid.cell_m, params, cap),
        ref_runs)
    n = min(len(ref_path), len(path))
    deviation = float(np.max(np.hypot(*(ref_path[:n] - path[:n]).T))) if n else float("nan")
    ours_per_step = t_roll["median_s"] / max(len(path) - 1, 1)
    ref_per_step = t_ref["median_s"] / max(len(ref_path) - 1, 1)
    return {
        "case": name, "grid_cells": list(grid.shape), "obstacles": len(world.known_static),
        "cloud_points": known.cloud.n_points, "cloud_columns": int(len(known.cloud.xy)),
        "astar": {**t_astar, "length_m": path_length(wps), "expanded": expanded},
        "astar_octile": {**t_oct, "length_m": path_length(wps_oct), "expanded": expanded_oct},
        "pyastar2d": _pyastar(known, runs),
        "agpf": {**t_agpf, "reason": result.reason, "length_m": result.length_m},
        "rollout": {**t_roll, "steps": len(path) - 1, "per_step_s": ours_per_step},
        "reference_rollout": {**t_ref, "steps": len(ref_path) - 1, "per_step_s": ref_per_step,
                              "complete": cap != REFERENCE_STEP_CAP, "reason": ref_reason,
                              "max_deviation_from_ours_m": deviation},
        "rollout_speedup": ref_per_step / ours_per_step,
    }


def bench_global(runs: int = 5, seed: int = 7) -> dict:
    runs = max(runs, 5)
    params = PlannerParams()
    warm_up()
    cases = []
    for name in ("map1", "map2"):
        cases.append(bench_case(name, KnownMap.build(load_world(name), params), params, runs))
        log.info("benchmarked %s", name)
    world = random_world(seed)
    (known, t_map) = timed(lambda: KnownMap.build(world, params), 3)
    big = bench_case(f"random{seed} 100 m", known, params, runs)
    big["map_build"] = t_map
    cases.append(big)
    targets = _targets(cases)
    _print_table(cases, targets)
    return {"runs": runs, "cases": cases, "targets": targets}


def _targets(cases: list[dict]) -> dict:
    small, big = cases[:2], cases[2]
    py = big["pyastar2d"]
    return {
        "agpf_map1_map2_le_10ms": all(c["agpf"]["median_s"] <= 0.010 for c in small),
        "agpf_1000x1000_le_0.3s": big["agpf"]["median_s"] <= 0.3,
        "astar_le_2x_pyastar2d": None if py is None else big["astar"]["median_s"] <= 2 * py["median_s"],
        "astar_vs_pyastar2d_ratio": None if py is None else big["astar"]["median_s"] / py["median_s"],
        "astar_octile_vs_pyastar2d_ratio": None if py is None else big["astar_octile"]["median_s"] / py["median_s"],
        "rollout_ge_50x_reference": all(c["rollout_speedup"] >= 50 for c in cases),
    }


def _ms(t: dict | None) -> str:
    if t is None:
        return "n/a (pip install '.[bench]')"
    return f"{1e3 * t['median_s']:8.2f} ({1e3 * t['min_s']:.2f}-{1e3 * t['max_s']:.2f})"


def _print_table(cases: list[dict], targets: dict) -> None:
    out = sys.stderr
    print("\nagpf bench global — median (min-max) in ms", file=out)
    for c in cases:
        ref = c["reference_rollout"]
        print(f"\n{c['case']}: grid {c['grid_cells'][1]}x{c['grid_cells'][0]}, {c['obstacles']} obstacles, "
              f"{c['cloud_points']} cloud points in {c['cloud_columns']} columns", file=out)
        print(f"  A* (ours)            {_ms(c['astar'])}  length {c['astar']['length_m']:.3f} m, "
              f"{c['astar']['expanded']} expanded", file=out)
        print(f"  A* (ours, octile h)  {_ms(c['astar_octile'])}  length {c['astar_octile']['length_m']:.3f} m, "
              f"{c['astar_octile']['expanded']} expanded", file=out)
        py = c["pyastar2d"]
        print(f"  pyastar2d            {_ms(py)}" + (f"  length {py['length_m']:.3f} m (diagonal costs 1)"
                                                       if py else ""), file=out)
        print(f"  AGPF (A* + rollout)  {_ms(c['agpf'])}  {c['agpf']['reason']}, {c['agpf']['length_m']:.3f} m",
              file=out)
        print(f"  rollout (ours)       {_ms(c['rollout'])}  {c['rollout']['steps']} steps, "
              f"{1e6 * c['rollout']['per_step_s']:.2f} us/step", file=out)
        note = "" if ref["complete"] else f" (first {ref['steps']} steps only)"
        print(f"  rollout (reference)  {_ms(ref)}  {1e6 * ref['per_step_s']:.1f} us/step{note}; "
              f"speed-up x{c['rollout_speedup']:.0f}; max path difference {ref['max_deviation_from_ours_m']:.2e} m",
              file=out)
        if "map_build" in c:
            print(f"  map build (grid + cloud) {_ms(c['map_build'])}", file=out)
    print("\ntargets:", file=out)
    for k, v in targets.items():
        print(f"  {k:32s} {v if not isinstance(v, float) else f'{v:.2f}'}", file=out)
