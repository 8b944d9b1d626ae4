"""Tiny rclpy nodes the launcher and bag tests start as real processes."""
