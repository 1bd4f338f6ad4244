"""Sensor service: LiDAR ray-cast against FCL geometry and obstacle tracks. The core is `lidar.py`; the Zenoh shell comes with issue 4."""
