"""Simulation kernels (numba): car kinematics, footprint collision, ray casting, for batches of cars."""
