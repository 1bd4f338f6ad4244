"""`agpf warm` (make setup runs it): every numba kernel of the project is reached by a warm-up and is cached."""

from agpf.warm import kernel_modules, warm


def test_every_kernel_is_warmed_and_on_disk():
    res = warm()
    assert res["ok"], res
    assert res["kernels"] >= 10 and res["in_cache"] == res["kernels"]
    assert {"shared.planning.astar", "shared.planning.rollout", "services.vehicle_sim.quad",
            "services.planner_local.local_grid"} <= set(kernel_modules())
