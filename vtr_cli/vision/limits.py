"""Bounds of the stereo vision that readers of stored data check against (a map's disparity
offset), in a module of their own so that the store checks them without importing OpenCV."""

MIN_DISPARITY_PX = 1.0  # the smallest disparity triangulated (px): depth fb / d stays finite
# the VO's estimate of the rig's disparity offset is kept within the smallest disparity
# triangulated: an offset that large is not a calibration residual but a wrong calibration
MAX_OFFSET_PX = MIN_DISPARITY_PX
