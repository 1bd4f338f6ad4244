"""Global planner service: its core is `shared.planners.plan` (AGPF on the known map); the shell is `__main__.py`."""
