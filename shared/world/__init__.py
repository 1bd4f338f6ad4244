"""World files, obstacles over time and their FCL geometry (pure)."""
