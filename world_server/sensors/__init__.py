"""Simulated sensors: the VLP-16 lidar (``lidar``) with its ray-casting backends (``casters``)."""
