"""Vehicle service: the PX4-like quadrotor (`quad.py`), the internal autopilot (`autopilot.py`), the offboard client (`offboard.py`) and its shell (`__main__.py`)."""
