"""Replay devices: recorded logs (CARMEN, ROS 1 / ROS 2 bags) played back as finite devices."""
