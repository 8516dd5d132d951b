"""Sensor logs: ROS 2 bags in MCAP (a ``.mcap`` file or a rosbag2 folder), read and written."""
