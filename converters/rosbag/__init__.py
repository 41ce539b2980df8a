"""ROS 2 bag interop: silog logs to rosbag2 directories (``export``) and back."""
