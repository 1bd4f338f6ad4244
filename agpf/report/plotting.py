"""Figures drawn with matplotlib into files (Agg backend: no window)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from shared.world.model import FLIGHT_BAND_M, VEHICLE_RADIUS_M, is_terrain  # noqa: E402

COLORS = {"astar": "#1f77b4", "apf": "#d62728", "ju": "#ff7f0e", "agpf": "#2ca02c"}
LABELS = {"astar": "A*", "apf": "APF", "ju": "Ju's fusion", "agpf": "AGPF"}


def draw_map(ax, known, *, inflation: bool = True) -> None:
    """Obstacles at the flight altitude, with the protective zone in gray."""
    grid = known.grid
    if inflation:
        shade = np.where(grid.inflated & ~grid.occupied, 0.85, 1.0)
        ax.imshow(shade, origin="lower", extent=grid.extent(), cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    draw_terrain(ax, known.world)
    for o in known.world.known_static:
        if is_terrain(o):
            continue
        c = o.center
        if o.shape == "box":
            yaw = math.radians(o.yaw_deg)
            hx, hy = o.size[0] / 2, o.size[1] / 2
            corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
            rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
            ax.add_patch(Polygon(corners @ rot.T + c[:2], closed=True, color="0.35"))
        else:
            dz = known.world.altitude_m - c[2]
            r = o.radius if o.shape == "cylinder" else math.sqrt(max(o.radius**2 - dz**2, 0.0))
            ax.add_patch(Circle(c[:2], r, color="0.35"))
    draw_fence(ax, known.world.geofence)
    b0, b1 = known.world.bounds_min, known.world.bounds_max
    ax.set_xlim(b0[0], b1[0])
    ax.set_ylim(b0[1], b1[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")


def draw_terrain(ax, world) -> None:
    """A world's terrain from above: its heights shaded (yellow to brown, darker higher), contours every metre."""
    t = world.terrain
    if t is None:
        return
    ny, nx = t.heights.shape
    extent = (t.origin[0], t.origin[0] + nx * t.cell_m, t.origin[1], t.origin[1] + ny * t.cell_m)
    top = max(float(t.heights.max()), 1.0)
    shown = np.ma.masked_where(t.heights <= 0.0, t.heights)
    img = ax.imshow(shown, origin="lower", extent=extent, cmap="YlOrBr", vmin=0.0, vmax=1.15 * top,
                    interpolation="nearest", alpha=0.75, zorder=0)
    xc = t.origin[0] + (np.arange(nx) + 0.5) * t.cell_m
    yc = t.origin[1] + (np.arange(ny) + 0.5) * t.cell_m
    levels = np.arange(1.0, top + 1e-9, 1.0)
    if len(levels):
        lines = ax.contour(xc, yc, t.heights, levels=levels, colors="0.25", linewidths=0.5, zorder=1)
        ax.clabel(lines, fmt="%g m", fontsize=6)
    ax.figure.colorbar(img, ax=ax, fraction=0.03, pad=0.01, label="terrain (m)")


def draw_fence(ax, fence) -> None:
    """A geofence's areas: inclusion outlined dashed, exclusion hatched, in red."""
    first = True
    for a in fence.areas:
        style = dict(fill=False, ec="#d62728", lw=1.2, ls="--" if a.inclusion else "-",
                     hatch=None if a.inclusion else "//", label="geofence" if first else None)
        patch = Circle(a.center, a.radius_m, **style) if a.center is not None else \
            Polygon(np.array(a.polygon), closed=True, **style)
        ax.add_patch(patch)
        first = False


def draw_path(ax, result, label: str | None = None, color: str | None = None) -> None:
    color = color or COLORS.get(result.algo, "k")
    text = label or LABELS.get(result.algo, result.algo)
    if not result.success:
        text += f" ({result.reason.replace('_', ' ')})"
    ax.plot(result.path[:, 0], result.path[:, 1], "-", color=color, lw=1.8, label=text)
    if not result.success:
        ax.plot(*result.path[-1], "x", color=color, ms=9, mew=2)


def draw_endpoints(ax, start, goal) -> None:
    ax.plot(*start[:2], "o", color="k", ms=6)
    ax.plot(*goal[:2], "*", color="gold", mec="k", ms=13)


def plot_plan(known, result, path: Path) -> None:
    """One plan over its map: `agpf plan --plot`."""
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    draw_map(ax, known)
    if result.astar_path is not None and result.algo != "astar":
        ax.plot(result.astar_path[:, 0], result.astar_path[:, 1], ".", color=COLORS["astar"], ms=2.5,
                label="A* waypoints")
    draw_path(ax, result)
    draw_endpoints(ax, result.path[0], known.world.goal)
    ax.set_title(f"{known.world.name}: {LABELS.get(result.algo, result.algo)} — {result.reason}, "
                 f"{result.length_m:.2f} m")
    ax.legend(loc="upper left", fontsize=8)
    save(fig, path)


def plot_plan3d(known, result, path: Path) -> None:
    """A 3-D plan (`agpf plan --plot` on a world flown in 3-D): from above over the known obstacles, and from the
    side along the route."""
    world = known.world
    fig = plt.figure(figsize=(10, 8.4))
    grid = fig.add_gridspec(2, 1, height_ratios=[2.2, 1.0])
    ax, side = fig.add_subplot(grid[0]), fig.add_subplot(grid[1])
    draw_map(ax, known, inflation=False)
    for o in world.known_static:  # the plane's map shows the altitude's section only: every footprint here
        if not is_terrain(o):
            ax.add_patch(_section_patch(o, o.center[2], o.center, color="0.35", alpha=0.6, lw=0.3))
    p = result.path
    ax.plot(p[:, 0], p[:, 1], "-", color=COLORS.get("agpf", "#1f77b4"), lw=1.8, label="AGPF (3-D)")
    draw_endpoints(ax, p[0], world.goal)
    ax.set_title(f"{world.name}: AGPF in 3-D — {result.reason}, {result.length_m:.2f} m", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    draw_side_view(side, world, p, np.zeros((0, 4)))
    save(fig, path)


def save(fig, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


MODE_COLORS = {"FOLLOW_GLOBAL": "#2ca02c", "AVOID_STATIC": "#d62728", "AVOID_DYNAMIC": "#9467bd",
               "RETURN": "#ff7f0e", "HOLD": "0.5", "GOAL_REACHED": "gold"}


def _section_patch(o, alt: float, center, **style):
    """The obstacle's footprint in the flight band round alt (its widest section there: what the planners avoid)."""
    if o.shape == "box":
        yaw = math.radians(o.yaw_deg)
        hx, hy = o.size[0] / 2, o.size[1] / 2
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        return Polygon(corners @ rot.T + center[:2], closed=True, **style)
    h = o.band_height(alt, FLIGHT_BAND_M) if o.shape == "sphere" else None
    z = alt if h is None else h + center[2] - o.center[2]
    r = o.radius if o.shape == "cylinder" else math.sqrt(max(o.radius**2 - (z - center[2]) ** 2, 0.0))
    return Circle(center[:2], r, **style)


def draw_side_view(ax, world, route: np.ndarray, traj: np.ndarray, near_m: float = 0.5, hidden=None) -> None:
    """Height against the distance along the first planned route: every obstacle that reaches into the flight band
    off the scan plane where its footprint comes within near_m of the route (what the route runs into, or under or
    over), and the height the vehicle flew, with its body and the band. A 3-D flight's route (N, 3): every
    obstacle near it at any height, and the planned heights."""
    route = np.asarray(route, dtype=float)
    heights = route.shape[1] == 3
    dense = _resampled(route[:, :2], 0.05)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(dense, axis=0).T))])
    alt = world.altitude_m
    hidden = set(world.off_plane(known=True)) if hidden is None else hidden  # the ids to draw
    for o in world.obstacles:
        if (o.id not in hidden and not heights) or o.is_moving or is_terrain(o):
            continue
        sdf = o.band_sdf(dense[:, 0], dense[:, 1], o.center[2], o.half_height, 0.0) if heights else \
            o.band_sdf(dense[:, 0], dense[:, 1], alt, FLIGHT_BAND_M, 0.0)
        near = sdf < 0.0 if (sdf < 0.0).any() else sdf < near_m  # where the route crosses it, else passes it
        if not near.any():
            continue
        bottom, top = o.z_range
        color = "0.35" if o.known else "#e45756"
        ax.add_patch(Rectangle((s[near].min(), bottom), max(s[near].max() - s[near].min(), 0.05), top - bottom,
                               color=color, alpha=0.55))
        ax.annotate(o.id, (s[near].mean(), top if heights else min(top, alt + 1.2)), fontsize=7, ha="center",
                    va="bottom", color=color)
    if heights:  # the planned heights, at the stations of the route's own points
        rs = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route[:, :2], axis=0).T))])
        ax.plot(rs, route[:, 2], "-", color="#1f77b4", lw=1.2, label="global path (3-D)")
    if len(traj):  # each flown point at the station of the route it is nearest to
        d = np.hypot(traj[:, None, 1] - dense[None, :, 0], traj[:, None, 2] - dense[None, :, 1])
        station = s[np.argmin(d, axis=1)]
        order = np.argsort(station, kind="stable")
        ax.plot(station[order], traj[order, 3], ".", color="k", ms=1.5, label="vehicle (at its nearest station)")
    if world.terrain is not None:
        ax.fill_between(s, 0.0, world.terrain.height_at(dense[:, 0], dense[:, 1]), color="#a0522d", alpha=0.6,
                        lw=0, label="terrain")
        ax.plot(s, world.floor_at(dense[:, 0], dense[:, 1]), ":", color="0.4", lw=0.8,
                label=f"floor ({world.floor_m:g} m, min_agl {world.min_agl_m:g} m)")
    elif heights:
        ax.axhline(world.floor_m, color="0.5", ls=":", lw=0.8, label=f"floor ({world.floor_m:g} m)")
    if heights:
        ax.axhline(world.top_m, color="0.5", ls="--", lw=0.8, label=f"ceiling ({world.top_m:g} m)")
        ax.set_ylim(0, world.top_m + 0.5)
        ax.set_title("side view along the route: the heights planned and flown, the obstacles beside the route",
                     fontsize=9)
    else:
        ax.fill_between([0, s[-1]], alt - VEHICLE_RADIUS_M, alt + VEHICLE_RADIUS_M, color="#1f77b4", alpha=0.25,
                        label=f"its body at the altitude ({VEHICLE_RADIUS_M:g} m)")
        for sign in (-1, 1):
            ax.axhline(alt + sign * FLIGHT_BAND_M, color="#1f77b4", ls=":", lw=0.8,
                       label=f"flight band (+-{FLIGHT_BAND_M:g} m)" if sign > 0 else None)
        ax.axhline(alt, color="#ffb000", lw=0.8, label="the planar LiDAR's scan plane")
        ax.set_ylim(alt - 1.5, alt + 1.5)
        ax.set_title("side view along the route: obstacles that reach into the flight band off the scan plane",
                     fontsize=9)
    ax.set_xlim(0, max(float(s[-1]), 1.0))
    ax.set_xlabel("distance along the first planned route (m)")
    ax.set_ylabel("height (m)")
    ax.legend(loc="lower right", fontsize=6, ncol=2)


def _resampled(xy: np.ndarray, spacing_m: float) -> np.ndarray:
    from shared.world.geometry import resample_polyline

    return resample_polyline(xy, spacing_m) if len(xy) > 1 else xy


def plot_sim(world, run, path: Path) -> None:
    """A closed-loop flight in the paper's Fig. 27-32 style (`agpf sim --plot`).

    Left: the map (known obstacles gray, unknown red, moving ones at a few
    times), the global path, the flown trajectory coloured by mode, local A*
    waypoints and local targets with their times. Right: with moving obstacles,
    the vehicle-obstacle distance against the collision threshold and U_DO at the
    vehicle; otherwise the distance to the global path over time.
    """
    if run.fleet_trajectories:
        plot_fleet(world, run, path)
        return
    res = run.result
    hidden = set(world.off_plane(known=True))  # drawn hatched, and a side view below
    side = bool(hidden) or run.global_route is not None  # a 3-D flight: its heights from the side
    if side:
        fig = plt.figure(figsize=(13, 8.4))
        grid = fig.add_gridspec(2, 2, width_ratios=[1.15, 1], height_ratios=[3.0, 1.1])
        ax, ax2, ax_side = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, :])
    else:
        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 6.2), gridspec_kw={"width_ratios": [1.15, 1]})
    alt = world.altitude_m
    draw_terrain(ax, world)
    for o in world.obstacles:
        if o.is_moving or is_terrain(o):
            continue
        ax.add_patch(_section_patch(o, alt, o.center, color="0.35" if o.known else "#e45756",
                                    alpha=1.0 if o.known else 0.85, hatch="////" if o.id in hidden else None,
                                    ec="k" if o.id in hidden else None, lw=0.3))
    draw_fence(ax, world.geofence)
    traj = run.trajectory
    t_end = traj[-1, 0] if len(traj) else 0.0
    for o in world.obstacles:
        if not o.is_moving:
            continue
        times = np.linspace(0.0, t_end, 7)
        track = np.array([o.center_at(t) for t in np.linspace(0.0, t_end, 200)])
        ax.plot(track[:, 0], track[:, 1], ":", color="#9467bd", lw=1)
        for t in times:
            c = o.center_at(t)
            ax.add_patch(_section_patch(o, alt, c, fill=False, ec="#9467bd", lw=1))
            ax.annotate(f"{t:.0f}s", c[:2], fontsize=6, color="#9467bd", ha="center", va="center")
    gp = run.global_path
    for i, (_, old) in enumerate(run.replaced_paths):
        ax.plot(old[:, 0], old[:, 1], "--", color="#1f77b4", lw=0.9, alpha=0.45,
                label="global path, replanned away" if i == 0 else None)
    ax.plot(gp[:, 0], gp[:, 1], "-", color="#1f77b4", lw=1.5, alpha=0.7,
            label="global path (AGPF)" + (", last" if run.replaced_paths else ""))
    for i, (t, mode, case, target, astar_wps, local_path) in enumerate(run.snapshots):
        if len(astar_wps):
            ax.plot(astar_wps[:, 0], astar_wps[:, 1], ".", color="#e45756", ms=2,
                    label="local A* waypoints" if i == 0 else None)
        ax.plot(*target, "*", color=MODE_COLORS.get(mode, "k"), mec="k", mew=0.4, ms=9,
                label="local target" if i == 0 else None)
        ax.annotate(f"{t:.0f}s" + (f" C{case}" if case else ""), target, fontsize=6, xytext=(3, 3),
                    textcoords="offset points")
    _draw_flown(ax, world, traj, run.mode_changes)
    verdict = ("reached the goal" if res["reached_goal"] else "did not reach the goal") + \
        (", COLLIDED" if res["collided"] else ", no collision")
    ax.set_title(f"{world.name}: {res['planner'].upper()} local planning — {verdict}", fontsize=10)
    ax.legend(loc="upper left", fontsize=7)

    d = run.distance_series
    thr = res["collision_threshold_m"]
    if any(o.is_moving for o in world.obstacles) and len(d):
        ax2.plot(d[:, 0], d[:, 2], "-", color="#9467bd", label="vehicle to moving obstacle")
        ax2.axhline(thr, color="#d62728", ls="--", label=f"collision threshold ({thr:g} m)")
        ax2.set_ylabel("distance to the obstacle's surface (m)")
        ax2.set_ylim(0, min(float(np.nanmax(d[:, 2][np.isfinite(d[:, 2])], initial=5.0)), 6.0))
        u = run.u_series
        if len(u) and np.isfinite(u[:, 1]).any():
            ax3 = ax2.twinx()
            ax3.plot(u[:, 0], u[:, 1], "-", color="0.5", lw=1, label="U_DO at the vehicle (Eq. 18)")
            ax3.axhline(0.0, color="0.7", lw=0.8)
            ax3.set_ylim(-1.1, 1.1)
            ax3.set_ylabel("U_DO")
            ax3.legend(loc="upper right", fontsize=7)
        ax2.set_title("vehicle-obstacle distance (Fig. 30b/32b style)", fontsize=10)
    else:
        from agpf.mission.outcome import distance_to_polyline
        off = distance_to_polyline(traj[:, 1:3], gp) if len(traj) else np.zeros(0)
        begun = -np.inf
        for t_replaced, old in run.replaced_paths:  # each sample against the global path in force then
            now = (traj[:, 0] >= begun) & (traj[:, 0] < t_replaced)
            if now.any():
                off[now] = distance_to_polyline(traj[now, 1:3], old)
            begun = t_replaced
        ax2.plot(traj[:, 0], off, "-", color="k", label="distance to the global path" + (
            " in force (replanned)" if run.replaced_paths else ""))
        ax2.plot(d[:, 0], d[:, 1], "-", color="#e45756", lw=1, label="clearance to obstacles")
        ax2.axhline(thr, color="#d62728", ls="--", label=f"collision threshold ({thr:g} m)")
        ax2.set_ylabel("m")
        ax2.set_title("offset from the global path and clearance", fontsize=10)
    for t, mode in run.mode_changes:
        ax2.axvline(t, color=MODE_COLORS.get(mode, "k"), lw=0.8, alpha=0.6)
    ax2.set_xlabel("time (s)")
    ax2.legend(loc="upper left", fontsize=7)
    if side:
        first = run.replaced_paths[0][1] if run.replaced_paths else gp
        draw_side_view(ax_side, world, run.global_route if run.global_route is not None else first, traj,
                       hidden=hidden)
    save(fig, path)


def plot_fleet(world, run, path: Path) -> None:
    """A fleet's flight (`agpf sim --plot` on a world with vehicles): every vehicle's trajectory with its start,
    goal and a dot every 5 s of its flight; right, the gap between the two closest bodies over time."""
    res = run.result
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 6.2), gridspec_kw={"width_ratios": [1.15, 1]})
    draw_terrain(ax, world)
    for o in world.obstacles:
        if is_terrain(o):
            continue
        ax.add_patch(_section_patch(o, world.altitude_m, o.center, color="0.35" if o.known else "#e45756",
                                    alpha=1.0 if o.known else 0.85))
    colors = plt.get_cmap("tab10")
    for k, spec in enumerate(world.vehicles):
        c = colors(k % 10)
        traj = run.fleet_trajectories.get(spec.id, np.zeros((0, 4)))
        v = res["vehicles"].get(spec.id, {})
        ax.plot(*spec.start[:2], "o", color=c, mec="k", ms=7)
        ax.plot(*spec.goal[:2], "X", color=c, mec="k", ms=8)
        if len(traj):
            ax.plot(traj[:, 1], traj[:, 2], "-", color=c, lw=1.6,
                    label=f"{spec.id}: {'goal' if v.get('reached_goal') else 'NOT at goal'}, "
                          f"{v.get('path_length_m', 0):.1f} m, {v.get('sim_time_s', 0):.0f} s"
                          + (", COLLIDED" if v.get("collided") else ""))
            marks = traj[np.searchsorted(traj[:, 0], np.arange(0.0, traj[-1, 0], 5.0))[1:].clip(0, len(traj) - 1)]
            ax.plot(marks[:, 1], marks[:, 2], ".", color=c, ms=6)
    if res.get("closest_approach"):
        t, a, b = res["closest_approach"]
        ax.set_title(f"{world.name}: {len(world.vehicles)} vehicles, closest approach {res['min_separation_m']:.2f} m "
                     f"({a}, {b}; t = {t:.1f} s)", fontsize=10)
    ax.set_xlim(world.bounds_min[0], world.bounds_max[0])
    ax.set_ylim(world.bounds_min[1], world.bounds_max[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.legend(fontsize=7, loc="upper right")
    sep = run.separation_series
    if sep is not None and len(sep):
        ax2.plot(sep[:, 0], sep[:, 1], "-", color="#1f77b4", lw=1.2, label="closest two bodies (surface gap)")
        ax2.axhline(0.0, color="#e45756", lw=1, ls="--", label="contact")
        ax2.set_ylim(min(-0.2, float(sep[:, 1].min()) - 0.2), min(float(sep[:, 1].max()) + 0.5, 8.0))
    ax2.set_xlabel("sim time (s, from boot)")
    ax2.set_ylabel("gap between the two closest vehicles (m)")
    ax2.set_title("dots: every 5 s of each vehicle's flight (left)", fontsize=9)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    save(fig, path)


def plot_speed(world, run, path: Path, near_time_s: float, vehicle_radius_m: float, open_speed_mps: float,
               cruise_mps: float) -> None:
    """Speed against clearance along a flight, with the safety envelope's limits (`agpf sim --speed-plot`)."""
    d = run.distance_series
    res = run.result
    clearance = np.minimum(d[:, 1], d[:, 2]) if len(d) else np.zeros(0)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.6), gridspec_kw={"width_ratios": [1, 1.4]})
    sc = ax.scatter(clearance, d[:, 3], c=d[:, 0], s=6, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="time (s)")
    c = np.linspace(vehicle_radius_m, max(float(np.nanmax(clearance[np.isfinite(clearance)], initial=2.0)), 2.0), 50)
    ax.plot(c, np.minimum((c - vehicle_radius_m) / near_time_s, open_speed_mps), "k--", lw=1,
            label=f"near an obstacle: (clearance - {vehicle_radius_m:g}) / {near_time_s:g} s")
    ax.axhline(open_speed_mps, color="0.4", ls=":", lw=1, label=f"open space: {open_speed_mps:.2f} m/s (5 m LiDAR)")
    ax.axhline(cruise_mps, color="#1f77b4", ls="-", lw=0.8, label=f"cruise_mps = {cruise_mps:g} (the wish)")
    ax.axvline(res["collision_threshold_m"], color="#d62728", ls="--", lw=1, label="collision threshold")
    ax.set_xlabel("clearance to the nearest obstacle's surface (m)")
    ax.set_ylabel("horizontal speed (m/s)")
    ax.set_xlim(0, None)
    ax.set_ylim(0, max(cruise_mps, open_speed_mps) * 1.15)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(f"{world.name} at local.cruise_mps={cruise_mps:g}: speed against clearance", fontsize=10)
    ax2.plot(d[:, 0], d[:, 3], "-", color="#1f77b4", label="speed (m/s)")
    ax2.plot(d[:, 0], clearance, "-", color="#e45756", lw=1, label="clearance (m)")
    ax2.axhline(res["collision_threshold_m"], color="#d62728", ls="--", lw=1)
    for t, mode in run.mode_changes:
        ax2.axvline(t, color=MODE_COLORS.get(mode, "k"), lw=0.8, alpha=0.5)
    ax2.set_ylim(0, max(cruise_mps, open_speed_mps) * 1.15)
    ax2.set_xlabel("time (s); vertical lines: mode changes")
    ax2.legend(fontsize=7, loc="upper right")
    verdict = ("reached the goal" if res["reached_goal"] else "did not reach the goal") + \
        (", COLLIDED" if res["collided"] else ", no collision")
    ax2.set_title(f"{verdict}; mean {res['mean_speed_mps'] or 0:.2f} m/s, max {res['max_speed_mps']:.2f} m/s; "
                  f"speed held by the envelope {res['speed_limited_s']:.1f} of {res['sim_time_s']:.1f} s",
                  fontsize=9)
    save(fig, path)


def _draw_flown(ax, world, traj: np.ndarray, mode_changes) -> None:
    """The flown path (rows t, x, y, z) coloured by the planner's mode, the endpoints and the map's frame."""
    if len(traj) > 1:
        modes_at = _modes_at(mode_changes, traj[:, 0])
        for mode in MODE_COLORS:
            sel = np.array([m == mode for m in modes_at])
            if sel.any():
                xy = np.where(sel[:, None], traj[:, 1:3], np.nan)
                ax.plot(xy[:, 0], xy[:, 1], "-", color=MODE_COLORS[mode], lw=2.2, label=f"flown: {mode}")
    draw_endpoints(ax, world.start, world.goal)
    ax.set_xlim(world.bounds_min[0], world.bounds_max[0])
    ax.set_ylim(world.bounds_min[1], world.bounds_max[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")


def _modes_at(mode_changes, times) -> list[str]:
    out, k = [], 0
    for t in times:
        while k + 1 < len(mode_changes) and mode_changes[k + 1][0] <= t:
            k += 1
        out.append(mode_changes[k][1] if mode_changes else "")
    return out


def plot_recording(mcap_path: Path, png: Path) -> dict:
    """Draw a recorded flight (`agpf up --record`, `agpf sim --record`) as `agpf sim --plot` draws one: the
    mission's outcome computed from the recording (agpf/mission/outcome.py) on the recorded world."""
    from agpf.mission.outcome import fleet_of_recording, outcome_of_recording
    from agpf.mission.replay import load_recording, world_of
    from runtime.mcap_io import read_world
    from shared.errors import InputError
    from shared.world.model import parse_world

    try:
        messages = load_recording(mcap_path)
        # the recorder attaches the simulated world (unknown obstacles too); world/known holds the known ones only
        doc = read_world(mcap_path)
        world = parse_world(doc) if doc is not None else world_of(messages)
    except InputError as exc:
        raise ValueError(f"{mcap_path}: {exc}") from None
    if world.vehicles:  # a fleet: every vehicle
        outcome = fleet_of_recording(messages, world)
        empty = not any(len(m.trajectory_array()) for m in outcome.missions.values())
    else:
        outcome = outcome_of_recording(messages, world)
        empty = not len(outcome.trajectory_array())
    if empty:
        raise ValueError(f"{mcap_path}: no vehicle/state of a flight to draw")
    plans = [r for r in messages if r.key.endswith("/plan/local")]
    items = plans[0].msg.get("settings", []) if plans else []  # local.planner (bare `planner` before the tree)
    planner = next((v for k, _, v in (i.partition("=") for i in items) if k in ("local.planner", "planner")), "agpf")
    result = {**(outcome.result() if world.vehicles else outcome.result(world.goal)), "planner": planner}
    plot_sim(world, outcome.run(result), png)
    return {"world": world.name, "states": int(sum(r.key.endswith("/vehicle/state") for r in messages)),
            "plans": len(plans), "mode_changes": result["mode_changes"], "reached_goal": result["reached_goal"],
            "collided": result["collided"]}


def plot_served(received, png: Path) -> dict:
    """What a Foxglove client received from `agpf view` (agpf/view/client.py), drawn from the served messages
    only: the scene from above at the moment of the closest dynamic approach (AVOID_DYNAMIC, U_DO grid), beside
    the clearance and speed series and the mode, as the layout of config/foxglove/agpf.json arranges them."""
    import json

    msgs = {t: [(ns, json.loads(p)) for ns, _, p in m] for t, m in received.messages.items() if m}
    flights = msgs.get("foxglove/uav0/flight", [])
    markers = msgs.get("foxglove/uav0/markers", [])
    u_do = [(ns, e) for ns, u in markers for e in u["entities"] if e["id"] == "u_do"]
    if not flights:
        raise ValueError("no foxglove/uav0/flight message was received")
    pick = u_do[len(u_do) // 2][0] if u_do else max(flights, key=lambda f: f[1]["speed_mps"])[0]

    def latest(topic, until=pick):
        before = [m for ns, m in msgs.get(topic, []) if ns <= until]
        return before[-1] if before else None

    fig = plt.figure(figsize=(13, 6.5))
    grid = fig.add_gridspec(3, 2, width_ratios=[1.6, 1.0])
    ax = fig.add_subplot(grid[:, 0])
    scene = {}
    for topic in ("foxglove/obstacles", "foxglove/uav0/markers"):
        for ns, update in msgs.get(topic, []):
            if ns > pick:
                break
            for d in update["deletions"]:
                scene.pop((topic, d["id"]), None)
            for e in update["entities"]:
                scene[(topic, e["id"])] = e
    for (topic, eid), e in scene.items():
        if e["frame_id"] != "world":
            continue  # locked to the vehicle's frame: the vehicle is drawn from its transform below
        for arrow in e["arrows"] if eid == "heading" else []:
            p, q = arrow["pose"]["position"], arrow["pose"]["orientation"]
            yaw = math.atan2(2 * q["w"] * q["z"], 1 - 2 * q["z"] ** 2)
            n = arrow["shaft_length"] + arrow["head_length"]
            ax.arrow(p["x"], p["y"], n * math.cos(yaw), n * math.sin(yaw), width=0.05, color="#00d9f2", zorder=5,
                     label="velocity (1 s)")
        for c in e["cubes"]:
            p, s, col = c["pose"]["position"], c["size"], c["color"]
            ax.add_patch(plt.Rectangle((p["x"] - s["x"] / 2, p["y"] - s["y"] / 2), s["x"], s["y"],
                                       color=(col["r"], col["g"], col["b"]), alpha=min(col["a"] * 1.5, 1.0), lw=0))
        for c in e["cylinders"] + e["spheres"]:
            p, col = c["pose"]["position"], c["color"]
            ax.add_patch(Circle((p["x"], p["y"]), c["size"]["x"] / 2, color=(col["r"], col["g"], col["b"]),
                                alpha=col["a"]))
    for topic, style in (("foxglove/uav0/astar", dict(color="0.6", lw=1, ls=":")),
                         ("foxglove/uav0/global_path", dict(color="#3a8dff", lw=1.5)),
                         ("foxglove/uav0/local_path", dict(color="#33dd66", lw=3))):
        m = latest(topic)
        if m:
            xy = np.array([[q["position"]["x"], q["position"]["y"]] for q in m["poses"]])
            ax.plot(xy[:, 0], xy[:, 1], label=topic.split("/")[-1], **style)
    tf, scan = latest("foxglove/tf"), latest("foxglove/uav0/scan")
    if scan:
        pos = scan["pose"]["position"]
        q = scan["pose"]["orientation"]
        yaw = math.atan2(2 * q["w"] * q["z"], 1 - 2 * q["z"] ** 2)
        r = np.array(scan["ranges"])
        a = yaw + scan["start_angle"] + np.arange(len(r)) * (scan["end_angle"] - scan["start_angle"]) / max(len(r) - 1, 1)
        hit = r > 0
        ax.scatter(pos["x"] + r[hit] * np.cos(a[hit]), pos["y"] + r[hit] * np.sin(a[hit]), s=3, color="#e0a800",
                   label="scan")
    if tf:
        t, q = tf["translation"], tf["rotation"]
        yaw = math.atan2(2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2))
        ax.add_patch(Circle((t["x"], t["y"]), 0.3, color="#1a73e8", alpha=0.5))
        ax.arrow(t["x"], t["y"], 0.8 * math.cos(yaw), 0.8 * math.sin(yaw), width=0.06, color="#1a73e8")
        ax.set_xlim(t["x"] - 6, t["x"] + 6)
        ax.set_ylim(t["y"] - 6, t["y"] + 6)
        status = next((e for (topic, eid), e in scene.items() if eid == "status"), None)
        if status and status["texts"]:
            ax.text(t["x"], t["y"] + 1.0, status["texts"][0]["text"], ha="center", fontsize=9,
                    bbox=dict(facecolor="white", alpha=0.8, lw=0))
    ax.set_aspect("equal")
    ax.legend(loc="lower left", fontsize=8)
    t0 = flights[0][0]
    ax.set_title(f"served by agpf view at t = {(pick - t0) / 1e9:.1f} s (top view of the 3-D scene)")
    series = [("clearance (m)", "clearance_m", "#ff7043"), ("speed (m/s)", "speed_mps", "#42a5f5")]
    for row, (title, field, color) in enumerate(series):
        a2 = fig.add_subplot(grid[row, 1])
        xs = [(ns - t0) / 1e9 for ns, f in flights if f.get(field) is not None]
        a2.plot(xs, [f[field] for ns, f in flights if f.get(field) is not None], color=color)
        a2.axvline((pick - t0) / 1e9, color="0.5", lw=0.8)
        a2.set_ylabel(title)
        if field == "clearance_m":
            a2.axhline(0.3, color="r", lw=0.8, ls="--")
    a3 = fig.add_subplot(grid[2, 1])
    plans = msgs.get("agpf/uav0/plan/local", [])
    order = ["FOLLOW_GLOBAL", "AVOID_STATIC", "AVOID_DYNAMIC", "RETURN", "HOLD", "GOAL_REACHED"]
    a3.scatter([(ns - t0) / 1e9 for ns, p in plans], [order.index(p["mode"]) for ns, p in plans], s=4)
    a3.set_yticks(range(len(order)), order, fontsize=7)
    a3.set_xlabel("s (receive time)")
    save(fig, png)
    return {"snapshot_s": (pick - t0) / 1e9, "entities": len(scene)}
