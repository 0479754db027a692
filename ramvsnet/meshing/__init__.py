"""Meshes from a run: predicted distance volumes integrated into a voxel grid (marching cubes), and a TSDF baseline."""
