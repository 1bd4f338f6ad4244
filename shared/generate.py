"""Seeded world generators (benchmarks and tests)."""

from __future__ import annotations

import numpy as np

from shared.world import World, parse_world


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
