"""Metrics: depth maps, point clouds (DTU and Tanks and Temples protocols) and meshes."""
