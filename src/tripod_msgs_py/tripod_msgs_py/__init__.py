"""tripod_msgs_py: The interface contract: topic names, QoS, canonical names and numpy/ROS message conversions."""
