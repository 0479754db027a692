"""Depth-map fusion into a coloured point cloud: consistency checks, dynamic levels, θ re-fusion, PLY files."""
