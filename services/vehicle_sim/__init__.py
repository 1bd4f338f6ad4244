"""Vehicle service: the PX4-like quadrotor core is `quad.py`; the MAVLink client and internal autopilot come with issue 4."""
