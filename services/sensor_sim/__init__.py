"""Sensor service: the LiDAR and track core (`lidar.py`) and its shell (`__main__.py`)."""
