"""Local planner service: the AGPF local planner core (`core.py`, grid in `local_grid.py`) and its shell (`__main__.py`)."""
