"""Global planning: grid, A*, repulsion fields, rollouts, the four planners, metrics (pure)."""
