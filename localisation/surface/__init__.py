"""The fruit's visible surface from an RGB-D frame: points and their numba kernels."""
