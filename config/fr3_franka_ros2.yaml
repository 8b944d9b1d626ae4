# Controller profile for a real Franka Research 3 through franka_ros2 (docs/real_robot.md).
# Only what differs from config/controller.yaml (the defaults); load it after that file:
#
#   emp-controller --ros-args --params-file config/controller.yaml \
#       --params-file config/fr3_franka_ros2.yaml
#
# Limits from Franka's "Control Interface Specification and Robot Limits" (FR3 section) and
# libfranka's rate_limiting.h; see docs/real_robot.md for the values and where they come from.
/**:
  ros__parameters:
    # libfranka's torque interface takes torques WITHOUT gravity (the robot adds g itself):
    # the command is u = tau - g, the torque above gravity compensation.
    gravity_compensation: false
    # libfranka aborts a torque command changing faster than 1000 N m/s (necessary condition).
    # The limit is a step per command (rate x control_period); half of 1000 keeps two of our
    # commands that reach the 1 kHz loop within the same cycle under libfranka's limit.
    torque_rate_limit: 500.0
    control_period: 0.001
    # |tau_d| < tau_max = 87 87 87 87 12 12 12 N m (recommended); lower for the first runs.
    torque_limits: [40.0, 40.0, 40.0, 40.0, 10.0, 10.0, 10.0]
    # FR3 dq_max [rad/s]; the guard stops driving a joint faster within 0.5 rad/s of it.
    joint_velocity_limits: [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26]
    joint_velocity_margin: 0.5
    joint_velocity_damping: 10.0
    # FR3 q_min/q_max (emp_core.robot.fr3): repulsive spring within 0.15 rad of a limit.
    joint_limit_margin: 0.15
    joint_limit_stiffness: 30.0
    # franka_ros2 names (arm_id fr3); the TCP is published as fr3_hand_tcp in fr3_link0.
    joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
    base_frame: fr3_link0
    # slower than in simulation for a first run
    max_linear_speed: 0.25
    max_angular_speed: 1.0
    # joint_state_broadcaster publishes reliable: match it
    joint_states_reliability: reliable
