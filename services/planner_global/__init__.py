"""Global planner service: its core is `shared.planning.planners.plan` (AGPF on the known map); the shell is `__main__.py`."""
