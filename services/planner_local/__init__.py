"""Local planner service: the AGPF local planner core is `core.py` (grid in `local_grid.py`); the Zenoh shell comes with issue 4."""
