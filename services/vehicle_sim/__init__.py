"""Vehicle service: MAVLink client and the internal PX4-like quadrotor (issues 3-4; not built yet)."""
