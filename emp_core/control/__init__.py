"""Control-side logic without ROS: passive impedance control, obstacle modulation, pose gating."""
