"""Stereo vision: features, stereo triangulation and visual odometry."""
