"""Sensor service: LiDAR ray-cast against FCL geometry and obstacle tracks (issue 3; not built yet)."""
