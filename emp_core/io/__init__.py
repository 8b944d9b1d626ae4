"""ROS 2 file and wire formats without rclpy: rosbag2 (MCAP) bags and CDR codecs."""
