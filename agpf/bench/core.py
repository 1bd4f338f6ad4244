"""`agpf bench global`: planning speed against the issue's targets, with references measured in the same run.

Cases: map1, map2 and a generated 100 m x 100 m world (1000 x 1000 cells).
Per case: our A*, pyastar2d (C++ A*, optional `bench` extra) on the same
blocked grid, AGPF (A* + rollout), our rollout alone, and the straightforward
rollout that sums every obstacle point at every step in NumPy.
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import replace

import numpy as np

from agpf.bench.timing import timed
from shared.world.generate import random_world
from shared.planning.metrics import latency_summary
from shared.planning.planners import KnownMap, astar_path, path_length, plan, search_problem, step_budget, warm_up
from shared.planning.params import PlannerParams
from shared.planning.rollout import AGPF, reference_rollout, rollout
from shared.world.model import load_world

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


# ---------------------------------------------------------------- closed loop


def _stats(values, *pcts) -> dict:
    a = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if len(a) == 0:
        return {f"p{p}": None for p in pcts}
    return {f"p{p}": float(np.percentile(a, p)) for p in pcts}


def _progress(rows: dict, done: int, n: int, elapsed_s: float) -> str:
    """One line of a scenario bench's progress: per planner the goals reached and collisions, AGPF's failed seeds
    so far, the time taken and the time left at this pace."""
    def why(r: dict) -> str:
        return "collision" if r["collided"] else "time limit" if "time limit" in r["reason"] else r["reason"][:40]

    parts = []
    for planner, rs in rows.items():
        part = (f"{planner.upper()} {sum(r['reached'] and not r['collided'] for r in rs)} reached, "
                f"{sum(r['collided'] for r in rs)} collisions")
        failed = [f"{r['seed']} ({why(r)})" for r in rs if r["collided"] or not r["reached"]]
        if planner == "agpf" and failed:
            part += f", failed seeds {', '.join(failed[:8])}{' ...' if len(failed) > 8 else ''}"
        parts.append(part)
    left = elapsed_s / done * (n - done)
    return f"{done}/{n} scenarios ({elapsed_s / 60:.0f} min, ~{left / 60:.0f} min left): " + "; ".join(parts)


def bench_scenarios(n: int, seed: int, settings_list: list[str] | None = None, suite: str = "wide",
                    baseline: bool = True) -> dict:
    """AGPF and the APF baseline side by side on n seeded random closed-loop scenarios of a suite
    (shared.world.generate.SUITES: `wide`, the widened one, `classic`, issue 3's, `blocked`, the known route
    closed by unknown barriers, `movers`, encounters with moving obstacles of every geometry, `3d`, obstacles
    off the scan plane that reach into the vehicle's body, `heights`, its goals on pads, or `terrain`, a height
    field with what stands on it; the last three flown with a VLP-16 unless lidar.model is set). Each encounter
    with a mover is reported with its geometry (agpf/bench/encounters.py). Flown lengths are against the first global path and against the hindsight-optimal
    route (A* on the true map; a 3-D flight's, global.dims: 3-D A* on the true voxel map, and the length flown in
    3-D). `baseline` False: AGPF alone (the APF baseline takes as long again)."""
    from agpf.bench.encounters import encounters, summary as encounter_summary
    from agpf.mission.simulate import run_sim
    from services.settings import parse_tree
    from shared.world.generate import SUITES, TIMED_SUITES, VOLUME_SUITES, hindsight_route_m
    from shared.world.model import parse_world

    from agpf.mission.simulate import warm_up as warm_up_loop
    from shared.world.sight import out_of_view

    if suite in VOLUME_SUITES and not any(item.split("=")[0].strip() == "lidar.model"
                                              for item in settings_list or []):
        settings_list = [*(settings_list or []), "lidar.model=vlp16"]  # a 3-D world wants a 3-D LiDAR
    settings = parse_tree(settings_list)
    cruise = settings.get("local")[0].cruise_mps
    warm_up_loop()
    rows = {"agpf": [], "apf": []} if baseline else {"agpf": []}
    volume = settings.get("global")[2]
    started = said = time.monotonic()
    for i in range(n):
        # the movers are timed to meet the vehicle at its cruise
        doc = SUITES[suite](seed + i, cruise_mps=cruise) if suite in TIMED_SUITES \
            else SUITES[suite](seed + i)
        world = parse_world(doc)
        hindsight = hindsight_route_m(doc, volume.flies_volume(world))
        # what a 3-D LiDAR's vertical view hides from the first route (agpf sim warns of it): a failure's cause
        hidden = out_of_view(world, settings) if volume.flies_volume(world) else []
        for planner in rows:
            run = run_sim(world, planner, settings)
            res = run.result
            rows[planner].append({
                "seed": seed + i, "moving": any(o.is_moving for o in world.obstacles),
                "reason": res.get("reason", ""),
                "encounters": [{**e, "seed": seed + i} for e in
                               encounters(world, run.trajectory, cruise)],
                "reached": res["reached_goal"], "collided": res["collided"], "flown_m": res["path_length_m"],
                "out_of_view": hidden,
                "min_clearance_m": res["min_clearance_m"],
                "length_ratio": res["path_length_m"] / res["first_global_length_m"] if res["reached_goal"] else None,
                "hindsight_ratio": res["path_length_m"] / hindsight if res["reached_goal"] and hindsight else None,
                "replans": len(res["replans"]), "handler_errors": res.get("handler_errors", 0),
                "cycles_s": [c for mode, c in run.cycles if mode != "GOAL_REACHED"], "speed_x": res["sim_clock_s"] / max(res["wall_s"], 1e-9)})
        if (i + 1) % 10 == 0 or i + 1 == n or time.monotonic() - said > 60.0:
            said = time.monotonic()
            log.info("%s", _progress(rows, i + 1, n, said - started))
    out = {"bench": "scenarios", "suite": suite, "n": n, "seed": seed,
           "with_moving_obstacle": sum(r["moving"] for r in rows["agpf"]),
           "settings": settings_list or []}
    for planner, rs in rows.items():
        cycles = np.concatenate([r["cycles_s"] for r in rs]) * 1e3
        out[planner] = {
            "success_rate": sum(r["reached"] and not r["collided"] for r in rs) / max(n, 1),
            "reached": sum(r["reached"] for r in rs), "collisions": sum(r["collided"] for r in rs),
            "min_clearance_m": {"min": min((r["min_clearance_m"] for r in rs), default=None),
                                **_stats([r["min_clearance_m"] for r in rs], 5, 50)},
            "flown_over_global_length": _stats([r["length_ratio"] for r in rs], 50, 95),
            "flown_over_hindsight_route": _stats([r["hindsight_ratio"] for r in rs], 50, 95),
            "replans": _stats([r["replans"] for r in rs], 50, 95),
            "planner_cycle_ms": latency_summary(cycles),
            "sim_speed_x_real_time": _stats([r["speed_x"] for r in rs], 50),
            "failed_seeds": [r["seed"] for r in rs if not r["reached"] or r["collided"]],
            "handler_errors": {str(r["seed"]): r["handler_errors"] for r in rs if r["handler_errors"]},  # bugs
            "flown_m": {str(r["seed"]): r["flown_m"] for r in rs if r["reached"]},  # per seed: compare two runs
            "time_limits": [r["seed"] for r in rs if r["reason"].startswith("time limit")],
            "out_of_view": {str(r["seed"]): r["out_of_view"] for r in rs if r["out_of_view"]},
            "failures": [{"seed": r["seed"], "reason": r["reason"], "collided": r["collided"],
                          "out_of_view": r["out_of_view"],
                          "encounters": [e for e in r["encounters"] if e["touched"] or e["min_gap_m"] < 0.1]}
                         for r in rs if not r["reached"] or r["collided"]],
        }
        every = [e for r in rs for e in r["encounters"]]
        if every:
            out[planner]["encounters"] = {**encounter_summary(every), "rows": every}
    _print_scenarios(out)
    return out


def _fmt(v, fmt="{:.2f}") -> str:
    return "—" if v is None else fmt.format(v)


def _print_scenarios(out: dict) -> None:
    from agpf.bench.encounters import format_summary

    f = _fmt
    lines = [f"{out['n']} random scenarios of the {out['suite']} suite from seed {out['seed']} "
             f"({out['with_moving_obstacle']} with a moving obstacle){' ' if out['settings'] else ''}"
             f"{' '.join(out['settings'])}", f"{'':28s}{'AGPF':>12s}{'APF':>12s}"]
    a, b = out["agpf"], out.get("apf")  # b None: AGPF alone (--no-baseline)
    cells = [
        ("success (goal, no collision)", lambda x: f(100 * x["success_rate"], "{:.1f} %")),
        ("collisions", lambda x: str(x["collisions"])),
        ("min clearance, worst (m)", lambda x: f(x["min_clearance_m"]["min"])),
        ("min clearance, median (m)", lambda x: f(x["min_clearance_m"]["p50"])),
        ("flown / global length, p50", lambda x: f(x["flown_over_global_length"]["p50"], "{:.3f}")),
        ("flown / hindsight route, p50", lambda x: f(x["flown_over_hindsight_route"]["p50"], "{:.3f}")),
        ("replans per flight, p50/p95",
         lambda x: f"{f(x['replans']['p50'], '{:.0f}')}/{f(x['replans']['p95'], '{:.0f}')}"),
        ("planner cycle p50 (ms)", lambda x: f(x["planner_cycle_ms"]["p50"])),
        ("planner cycle p99 (ms)", lambda x: f(x["planner_cycle_ms"]["p99"])),
    ]
    for label, cell in cells:
        va, vb = cell(a), cell(b) if b is not None else "—"
        lines.append(f"{label:28s}{va:>12s}{vb:>12s}")
    lines.append(f"{'time limits (AGPF seeds)':28s}{str(a['time_limits'] or '—'):>12s}")
    errors = a.get("handler_errors") or {}
    lines.append(f"{'handlers that raised':28s}{sum(errors.values()):>12d}" + (f"  (seeds {', '.join(errors)})"
                                                                               if errors else ""))
    hidden = a.get("out_of_view") or {}
    if hidden:
        lines.append(f"{'first route out of view':28s}{len(hidden):>12d}  (seeds {', '.join(hidden)}: obstacles the "
                     "LiDAR's vertical view hides)")
    if "encounters" in a:
        lines += ["AGPF's encounters with moving obstacles (gap: closest surface to body, in 3-D for a sphere; course: on a "
                  "collision course when first seen)"] + format_summary(a["encounters"])
    for f_ in a["failures"]:
        lines.append(f"  failed seed {f_['seed']}: {f_['reason']}{' (collision)' if f_['collided'] else ''}"
                     + (f" (out of view: {', '.join(f_['out_of_view'])})" if f_.get("out_of_view") else "") + "; "
                     + ", ".join(f"{e['id']} from {e['bearing_deg']:.0f} deg at {e['speed_ratio']:.1f} x, ttc "
                                 f"{'—' if e['ttc_s'] is None else e['ttc_s']} s, gap {e['min_gap_m']:.2f} m "
                                 f"at t {e['closest_t_s']:.1f} s" for e in f_["encounters"]))
    print("\n".join(lines), file=sys.stderr)


SPEEDS_MPS = (1.0, 2.0, 3.0, 5.0)
SPEED_TARGETS = {"collisions": 0, "success_rate_up_to_3_mps": 0.98, "mean_speed_over_cruise_at_3_mps": 0.7,
                 "planner_cycle_p99_ms": 5.0}


def bench_speed(n: int, seed: int, speeds=SPEEDS_MPS, settings_list: list[str] | None = None) -> dict:
    """The random closed-loop suite flown at each cruise speed (a wish the safety envelope limits).

    Each world is `random_scenario_doc(seed + i, cruise_mps=V)`: 8 known obstacles, 3 unknown cylinders (most
    on the route), and in about half of them a sphere timed to cross the route as the vehicle gets there at V.
    """
    from agpf.mission.simulate import run_sim
    from services.settings import parse_tree
    from agpf.mission.simulate import warm_up as warm_up_loop
    from shared.world.generate import random_scenario_doc
    from shared.world.model import parse_world

    warm_up_loop()
    out = {"bench": "speed", "n": n, "seed": seed, "settings": settings_list or [], "targets": SPEED_TARGETS,
           "speeds": []}
    planner_log = logging.getLogger("agpf.planner_local")
    for v in speeds:
        settings = parse_tree([f"local.cruise_mps={v:g}", *(settings_list or [])])
        rows, cycles = [], []
        level = planner_log.level
        allowed = min(v, _open_speed(settings))
        if allowed < v:
            log.warning("cruise %g m/s is more than the vehicle can stop within its LiDAR range: the envelope "
                        "flies at most %.2f m/s", v, _open_speed(settings))
            planner_log.setLevel(logging.ERROR)  # (said once here, not in every flight)
        for i in range(n):
            world = parse_world(random_scenario_doc(seed + i, cruise_mps=v))
            run = run_sim(world, "agpf", settings)
            res = run.result
            rows.append({"seed": seed + i, "moving": any(o.is_moving for o in world.obstacles),
                         "ok": res["reached_goal"] and not res["collided"], **{k: res[k] for k in (
                             "reached_goal", "collided", "min_clearance_m", "mean_speed_mps", "max_speed_mps",
                             "sim_time_s", "speed_limited_s")}})
            cycles += [c for mode, c in run.cycles if mode != "GOAL_REACHED"]
        planner_log.setLevel(level)
        ok = [r for r in rows if r["ok"]]
        flown = sum(r["sim_time_s"] for r in rows)
        row = {"cruise_mps": v, "envelope_open_mps": allowed, "success_rate": len(ok) / max(n, 1), "collisions": sum(r["collided"] for r in rows),
               "with_moving_obstacle": sum(r["moving"] for r in rows),
               "mean_speed_mps": float(np.mean([r["mean_speed_mps"] for r in ok])) if ok else None,
               "max_speed_mps": max((r["max_speed_mps"] for r in rows), default=None),
               "mission_time_s_median": float(np.median([r["sim_time_s"] for r in ok])) if ok else None,
               "min_clearance_m": min((r["min_clearance_m"] for r in rows if r["min_clearance_m"] is not None),
                                      default=None),
               "speed_limited_fraction": sum(r["speed_limited_s"] for r in rows) / flown if flown else None,
               "planner_cycle_ms": latency_summary(np.asarray(cycles, dtype=float) * 1e3),
               "failed_seeds": [r["seed"] for r in rows if not r["ok"]]}
        out["speeds"].append(row)
        log.info("cruise %g m/s: %d/%d reached without collision, %d collisions, mean speed %s m/s", v, len(ok), n,
                 row["collisions"], "—" if row["mean_speed_mps"] is None else f"{row['mean_speed_mps']:.2f}")
    _print_speed(out)
    return out


def _open_speed(settings) -> float:
    from services.planner_local.envelope import max_open_speed
    return max_open_speed(settings.local_params())


def _print_speed(out: dict) -> None:
    f = _fmt
    lines = [f"{out['n']} random closed-loop worlds from seed {out['seed']}, flown at each cruise speed "
             "(the safety envelope limits it)",
             f"{'cruise':>7s}{'success':>9s}{'coll.':>6s}{'mean v':>8s}{'max v':>7s}{'time p50':>9s}{'min clr':>8s}"
             f"{'limited':>8s}{'cyc p99':>8s}  failed seeds"]
    for r in out["speeds"]:
        lines.append(f"{r['cruise_mps']:>7g}{f(100 * r['success_rate'], '{:.0f} %'):>9s}{r['collisions']:>6d}"
                     f"{f(r['mean_speed_mps']):>8s}{f(r['max_speed_mps']):>7s}"
                     f"{f(r['mission_time_s_median'], '{:.1f}'):>9s}{f(r['min_clearance_m']):>8s}"
                     f"{f(None if r['speed_limited_fraction'] is None else 100 * r['speed_limited_fraction'], '{:.0f} %'):>8s}"
                     f"{f(r['planner_cycle_ms']['p99']):>8s}  {r['failed_seeds']}")
    lines.append("targets: 0 collisions at every speed; >= 98 % success up to 3 m/s; mean speed >= 0.7 x cruise at "
                 "3 m/s; planner cycle p99 <= 5 ms (mean v and time over the successful flights; limited: share of "
                 "flight time the envelope held the speed below the wish)")
    print("\n".join(lines), file=sys.stderr)


def bench_local(runs: int = 5, seed: int = 7) -> dict:
    """The local planner's cycle, one LiDAR scan on a 200-obstacle world, and the simulator's speed on map3."""
    from agpf.mission.simulate import run_sim
    from services.sensor_sim.lidar import LidarSim
    from services.settings import parse_tree
    from shared.world.generate import random_scenario_doc
    from shared.world.model import parse_world

    from agpf.mission.simulate import warm_up as warm_up_loop
    from shared.world.sight import out_of_view

    warm_up_loop()
    cycles: dict[str, list[float]] = {}
    worlds = [load_world(n) for n in ("map3", "map4", "dyn1", "dyn2")]
    worlds += [parse_world(random_scenario_doc(seed + i)) for i in range(10)]
    for world in worlds:
        for mode, c in run_sim(world, "agpf").cycles:
            cycles.setdefault(mode, []).append(c)
    # the landing's GOAL_REACHED cycles (~0.03 ms each, a third of all since agpf sim lands) are no planning
    every = np.concatenate([np.asarray(v) for mode, v in cycles.items() if mode != "GOAL_REACHED"])

    def pct(seconds):
        return {"n": len(seconds), **latency_summary(seconds, 1e3)}

    world = random_world(seed, size_m=40.0, n_obstacles=200)
    lidar = LidarSim(world)
    rng = np.random.default_rng(seed)
    spots = rng.uniform(world.bounds_min + 5, world.bounds_max - 5, (200, 2))
    scan_s = []
    for x, y in spots:
        t0 = time.perf_counter()
        lidar.scan(0.0, (x, y, world.altitude_m))
        scan_s.append(time.perf_counter() - t0)
    scan_ms = np.asarray(scan_s) * 1e3
    clouds = _clouds(world, spots)
    voxels = _voxel_figures(world, spots)
    cycles_3d = []  # the planner on a 3-D LiDAR's band scans: the paper's worlds and the off-plane ones
    for name in ("map3", "map4", "dyn1", "dyn2", "beam", "lowwall"):
        cycles_3d += [c for mode, c in run_sim(load_world(name), None, parse_tree(["lidar.model=vlp16"])).cycles
                      if mode != "GOAL_REACHED"]
    speeds, mission_speeds = [], []
    for _ in range(runs):  # simulated seconds (boot to disarm) per wall second; the mission's alone
        res = run_sim(load_world("map3"), "agpf").result
        speeds.append(res["sim_clock_s"] / res["wall_s"])
        mission_speeds.append(res["sim_time_s"] / res["mission_wall_s"])
    out = {"bench": "local",
           "planner_cycle_ms": {"all": pct(every), **{m: pct(v) for m, v in sorted(cycles.items())}},
           "planner_cycle_target_p99_ms": 3.0,
           "scan_200_obstacles_ms": {**latency_summary(scan_ms), "beams": lidar.params.n_beams,
                                     "obstacles": len(world.obstacles)},
           "scan_target_ms": 2.0,
           "cloud_200_obstacles_ms": clouds, "cloud_target_p99_ms": 5.0, "voxel_map": voxels,
           "planner_cycle_vlp16_ms": pct(np.asarray(cycles_3d)), "planner_cycle_vlp16_target_p99_ms": 5.0,
           "sim_map3_x_real_time": {"median": float(np.median(speeds)), "min": float(np.min(speeds)), "runs": runs},
           "sim_map3_mission_x_real_time": {"median": float(np.median(mission_speeds)),
                                            "min": float(np.min(mission_speeds))},
           "sim_target_x": 50.0}
    c = out["planner_cycle_ms"]["all"]
    print(f"planner cycle over {c['n']} planning cycles (4 paper worlds + 10 random; GOAL_REACHED apart): "
          f"p50 {c['p50']:.2f} ms, "
          f"p99 {c['p99']:.2f} ms, max {c['max']:.2f} ms (target p99 <= 3 ms)", file=sys.stderr)
    for m, v in out["planner_cycle_ms"].items():
        if m != "all":
            print(f"  {m:14s} n={v['n']:5d} p50 {v['p50']:.2f} ms  p99 {v['p99']:.2f} ms", file=sys.stderr)
    s = out["scan_200_obstacles_ms"]
    print(f"360-beam scan, 200-obstacle world: p50 {s['p50']:.2f} ms, p99 {s['p99']:.2f} ms (target <= 2 ms)",
          file=sys.stderr)
    for model, v in clouds.items():
        print(f"{model:7s} cloud ({v['rays']} rays, {v['points_p50']} points) p50 {v['p50']:.2f} ms, p99 {v['p99']:.2f} ms"
              f"; with its band scan p99 {v['with_band']['p99']:.2f} ms (target p99 <= 5 ms for vlp16)", file=sys.stderr)
    for cell, v in voxels["update_ms"].items():
        print(f"voxel map at {cell} m: a VLP-16 cloud into it p50 {v['p50']:.1f} ms, p99 {v['p99']:.1f} ms; "
              f"{v['blocks']} blocks, {v['memory_mb']:.1f} MB held after {v['scans']} scans", file=sys.stderr)
    for cell, v in voxels["memory_100x100x20_m"].items():
        print(f"voxel map of 100 x 100 x 20 m at {cell} m: dense {v['dense_bytes'] / 1e6:.0f} MB; paged "
              f"{v['block_table_bytes'] / 1e3:.0f} kB of table + 4 kB a block seen", file=sys.stderr)
    c = out["planner_cycle_vlp16_ms"]
    print(f"planner cycle on vlp16 band scans ({c['n']} cycles, map3 map4 dyn1 dyn2 beam lowwall): p50 "
          f"{c['p50']:.2f} ms, p99 {c['p99']:.2f} ms (target p99 <= 5 ms)", file=sys.stderr)
    print(f"agpf sim map3: x{out['sim_map3_x_real_time']['median']:.0f} real time from boot to disarm (median of "
          f"{runs}; target >= x50); the mission phase alone (at altitude, to the landing) "
          f"x{out['sim_map3_mission_x_real_time']['median']:.0f}", file=sys.stderr)
    return out


def _clouds(world, spots) -> dict:
    """Each 3-D LiDAR model's scan at the spots of a 200-obstacle world: the cloud, and the cloud with its band
    scan (what sensor_sim does per scan)."""
    from services.sensor_sim.lidar3d import CloudSim, band_scan
    from shared.lidar import SPINNING, LidarParams

    out = {}
    for model in SPINNING:
        params = LidarParams(model=model)
        lidar = CloudSim(world, params)
        lidar.cloud(0.0, (*spots[0], world.altitude_m))
        cloud_s, both_s, points = [], [], []
        for x, y in spots:
            t0 = time.perf_counter()
            cloud = lidar.cloud(0.0, (x, y, world.altitude_m))
            t1 = time.perf_counter()
            band_scan(cloud, params, height_m=world.altitude_m)
            cloud_s.append(t1 - t0)
            both_s.append(time.perf_counter() - t0)
            points.append(len(cloud))
        out[model] = {**latency_summary(np.asarray(cloud_s) * 1e3), "with_band": latency_summary(np.asarray(both_s) * 1e3),
                      "rays": len(lidar.el) * lidar.n_az, "points_p50": int(np.median(points))}
    return out


def _voxel_figures(world, spots) -> dict:
    """The voxel map: a VLP-16 cloud integrated at each spot (0.1 and 0.2 m voxels, rays of up to 8 m), what it
    holds afterwards, and the memory of a 100 x 100 x 20 m map."""
    from services.sensor_sim.lidar3d import CloudSim
    from shared.lidar import LidarParams
    from shared.voxels import VoxelMap, memory_bytes
    from shared.world.model import GROUND_M

    lidar = CloudSim(world, LidarParams(model="vlp16"))
    clouds = [(np.array([x, y, world.altitude_m]), lidar.cloud(0.0, (x, y, world.altitude_m)).astype(float))
              for x, y in spots[:60]]
    size = [*(world.bounds_max - world.bounds_min), world.altitude_m + 4.0]
    out = {"update_ms": {}, "memory_100x100x20_m": {c: memory_bytes([100, 100, 20], c) for c in (0.1, 0.2)}}
    for cell in (0.1, 0.2):
        vm = VoxelMap([*world.bounds_min, 0.0], size, cell)
        vm.integrate(clouds[0][0], clouds[0][1] + clouds[0][0], GROUND_M)  # warm: the kernels and the first blocks
        times = []
        for at, pts in clouds:
            t0 = time.perf_counter()
            vm.integrate(at, pts + at, GROUND_M)  # the ground's returns as planner_local takes them
            times.append(time.perf_counter() - t0)
        out["update_ms"][cell] = {**latency_summary(np.asarray(times) * 1e3), "blocks": vm.blocks,
                                  "memory_mb": vm.memory_bytes / 1e6, "scans": len(clouds)}
    return out


def bench_pipeline(cycles: int = 1000, topology: str = "client", lidar_model: str = "planar") -> dict:
    """Latency from a scan's publication to the setpoint it causes, through Zenoh and a planner_local process.

    `lidar_model` a 3-D LiDAR: each cycle the driver publishes its cloud first, then the band scan cut from it
    (as sensor_sim does), and planner_local tracks the cloud beside the band and maps it into voxels; cycles then
    come at the sensor's 10 Hz, as in flight (back to back, the next cycle would wait for the last one's voxel
    map, which runs after its setpoint is out).

    A driver plays vehicle_sim and sensor_sim: the vehicle moves along the route once over the run (it never
    reaches the goal, where cycles are trivial); per cycle it publishes a scan,
    then the vehicle state of the next tick (planner_local plans on it, with
    that scan) and the clock, and waits for the setpoint of that tick; the
    latency runs from the scan's publication. The router runs in this process, the
    planner in its own, as under `agpf up`. `topology`: "client" (both sides
    clients of the router, the system's layout) or "peer" (peers that connect
    to the router and also listen on tcp/127.0.0.1:0, gossip scouting on: the
    layout of rmw_zenoh, where data can flow peer to peer).
    """
    import json
    import tempfile

    import socket
    import subprocess
    import threading

    from services.sensor_sim.lidar import LidarSim
    from shared import messages as m
    from runtime.bus import ZenohBus, zenoh_config
    from shared.types import VehicleState

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    router = ZenohBus(zenoh_config("router", listen=[endpoint]))
    extra = []
    if topology == "peer":
        peer = {"mode": "peer", "connect": {"endpoints": [endpoint]}, "listen": {"endpoints": ["tcp/127.0.0.1:0"]},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
                "transport": {"shared_memory": {"enabled": False}}}
        conf_file = tempfile.NamedTemporaryFile("w", suffix=".json5", delete=False)
        json.dump(peer, conf_file)
        conf_file.close()
        bus = ZenohBus(zenoh_config(config_file=conf_file.name))
        extra = ["--zenoh-config", conf_file.name]
    elif topology == "client":
        bus = ZenohBus(zenoh_config("client", connect=[endpoint]))
    else:
        raise ValueError(f"topology must be client or peer, got {topology!r}")
    world = load_world("map3")
    known = KnownMap.build(world)
    gplan = plan("agpf", known)
    from shared.lidar import LidarParams

    params = LidarParams(model=lidar_model).validate()
    if params.spinning is not None:
        from services.sensor_sim.lidar3d import CloudSim, band_scan
        cloud_sim = CloudSim(world, params)
        extra += ["--set", f"lidar.model={lidar_model}"]
    proc = subprocess.Popen([sys.executable, "-m", "services.planner_local", "--world", "map3", "--connect", endpoint,
                             *extra], stderr=subprocess.DEVNULL)
    got = threading.Event()
    arrived: dict = {}

    def on_setpoint(key, msg):
        if msg["stamp"] == arrived.get("want"):
            arrived["t"] = time.perf_counter()
            got.set()

    bus.subscribe("agpf/uav0/cmd/setpoint", on_setpoint)
    cycle_ms: dict = {}  # the planner's own time per cycle (plan/local's cycle_ms): the rest is transport and waits
    modes: dict = {}

    def on_plan(key, msg):
        cycle_ms[msg["stamp"]] = msg.get("cycle_ms")
        modes[msg["mode"]] = modes.get(msg["mode"], 0) + 1
    bus.subscribe("agpf/uav0/plan/local", on_plan)
    pubs = {k: bus.publisher(f"agpf/uav0/{k}") for k in ("vehicle/state", "sensor/scan", "sensor/cloud",
                                                          "plan/global")}
    clock = bus.publisher("agpf/sim/clock")
    lidar = LidarSim(world)
    latencies, lost, stamps = [], 0, []
    try:
        end = time.monotonic() + 30
        while "agpf/uav0/health/planner_local" not in bus.alive("agpf/*/health/*") and time.monotonic() < end:
            time.sleep(0.1)
        path = gplan.path
        pubs["plan/global"].put({"stamp": 0.0, "goal": path[-1].tolist(), "path": path.tolist(), "astar": [],
                                 "success": True, "reason": "reached", "length_m": gplan.length_m})
        time.sleep(0.5)
        s_along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        speed = 0.9 * s_along[-1] / (0.1 * (cycles + 20))
        paced = params.spinning is not None
        for k in range(cycles + 20):
            if paced and k:
                time.sleep(max(0.1 - (time.perf_counter() - t0), 0.0))
            t = 0.1 * (k + 1)
            # one pass along the route over the whole run, ending short of the goal: every cycle is a real one
            # (at the goal the planner only holds: 0.05 ms, which a bench of planning must not count)
            xy = np.array([np.interp(speed * t, s_along, path[:, i]) for i in range(2)])
            pos = np.array([xy[0], xy[1], world.altitude_m])
            ahead = np.array([np.interp(speed * t + 0.05, s_along, path[:, i]) for i in range(2)]) - xy
            vel = speed * ahead / max(float(np.hypot(*ahead)), 1e-9)  # along the route, as the vehicle flies it
            state = VehicleState(pos, np.array([vel[0], vel[1], 0.0]), 0.0, 0.0, 0.0, False)
            t_scan = t - 0.01  # a cycle at t takes the newest scan stamped before t
            cloud = None
            if params.spinning is None:
                ranges = lidar.scan(t_scan, pos)
            else:
                points = cloud_sim.cloud(t_scan, pos)
                ranges = band_scan(points, params, height_m=float(pos[2]))
                cloud = m.cloud_payload(t_scan, 0, points, pos, 0.0, params.spinning.range_m)
            got.clear()
            arrived["want"] = t
            t0 = time.perf_counter()
            if cloud is not None:
                pubs["sensor/cloud"].put(cloud)
            pubs["sensor/scan"].put(m.scan_payload(t_scan, 0, ranges, -np.pi, np.pi / 180, pos, 0.0, 5.0))
            pubs["vehicle/state"].put(m.vehicle_state_payload(t, 0, state, True, "OFFBOARD"))  # the tick
            clock.put({"stamp": t, "rate": 1.0})
            if got.wait(1.0):
                if k >= 20:  # the first cycles warm the planner up
                    latencies.append(arrived["t"] - t0)
                    stamps.append(t)
            else:
                lost += 1
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        bus.close()
        router.close()
    ms = np.asarray(latencies) * 1e3
    planner = np.array([cycle_ms.get(t) if cycle_ms.get(t) is not None else np.nan for t in stamps], dtype=float)
    rest = ms - planner
    out = {"bench": "pipeline", "topology": topology, "lidar_model": lidar_model, "cycles": int(len(ms)), "lost": lost,
           "scan_to_setpoint_ms": latency_summary(ms) if len(ms) else None, "target_p99_ms": 5.0,
           "planner_cycle_ms": latency_summary(planner[np.isfinite(planner)]) if np.isfinite(planner).any() else None,
           "modes": modes, "transport_and_waits_ms": latency_summary(rest[np.isfinite(rest)]) if np.isfinite(rest).any() else None}
    if len(ms):
        print(f"[{topology}{'' if lidar_model == 'planar' else ', ' + lidar_model}] scan -> planner_local (its own "
              "process) -> setpoint, over Zenoh on loopback: "
              f"p50 {out['scan_to_setpoint_ms']['p50']:.2f} ms, p99 {out['scan_to_setpoint_ms']['p99']:.2f} ms, "
              f"max {out['scan_to_setpoint_ms']['max']:.2f} ms over {len(ms)} cycles ({lost} lost; "
              "target p99 <= 5 ms)", file=sys.stderr)
        for what, label in (("planner_cycle_ms", "the planner's cycle"), ("transport_and_waits_ms", "the rest")):
            if out[what]:
                print(f"[{topology}{'' if lidar_model == 'planar' else ', ' + lidar_model}]   of which {label}: p50 {out[what]['p50']:.2f} ms, p99 {out[what]['p99']:.2f} ms",
                      file=sys.stderr)
    return out
