"""Figures drawn with matplotlib into files (Agg backend: no window)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

COLORS = {"astar": "#1f77b4", "apf": "#d62728", "ju": "#ff7f0e", "agpf": "#2ca02c"}
LABELS = {"astar": "A*", "apf": "APF", "ju": "Ju's fusion", "agpf": "AGPF"}


def draw_map(ax, known, *, inflation: bool = True) -> None:
    """Obstacles at the flight altitude, with the protective zone in gray."""
    grid = known.grid
    if inflation:
        shade = np.where(grid.inflated & ~grid.occupied, 0.85, 1.0)
        ax.imshow(shade, origin="lower", extent=grid.extent(), cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    for o in known.world.known_static:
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
    b0, b1 = known.world.bounds_min, known.world.bounds_max
    ax.set_xlim(b0[0], b1[0])
    ax.set_ylim(b0[1], b1[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")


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


def save(fig, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
