"""Control-side logic without ROS: passive impedance control and its damping, obstacle modulation and
tracking, pose gating, and the decision rules of the policy and controller nodes (serving, health,
scheduling, the torque loop) -- each testable without rclpy."""
