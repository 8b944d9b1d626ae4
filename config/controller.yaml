# Parameters of the passive DS impedance controller (emp_ros/controller_node.py), with their
# defaults (the defaults live in emp_ros.controller_node.SPECS; a test keeps this file equal;
# `emp-controller --help` and `ros2 param describe` give each one's unit and range).
#
#   emp-controller --ros-args --params-file config/controller.yaml -p use_sim_time:=true
#
# Units: SI; Cartesian quantities in the base frame fr3_link0.
/**:
  ros__parameters:
    # --- model (read-only after start) ---
    urdf_path: ""                    # empty: emp_core.robot.fr3.default_urdf_path(), the simulator's URDF
    finger_position: 0.04            # [m] per finger, the opening the gripper holds (fingers locked)
    urdf_tcp_frame: panda_hand_tcp   # URDF frame of the TCP (published as fr3_hand_tcp)
    joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
    base_frame: fr3_link0
    # --- passive DS impedance (Kronander & Billard 2016) ---
    linear_damping: [100.0, 100.0, 100.0]  # [N s/m] eigenvalues: along f(x), then across it
    angular_damping: 5.0             # [N m s/rad] on (w - w_des)
    speed_threshold: 0.01            # [m/s] below: damping basis blends to the previous one
    # --- hold (watchdog): weak spring to the pose latched when the twist stream stops ---
    hold_damping: 300.0              # [N s/m] isotropic linear damping while holding (a brake)
    hold_linear_stiffness: 300.0     # [N/m]
    hold_angular_stiffness: 10.0     # [N m/rad]
    hold_max_error: 0.05             # [m] spring error clip
    hold_max_angle: 0.5              # [rad] spring error clip
    # --- null space and joint limits ---
    nullspace_stiffness: 10.0        # [N m/rad] toward nullspace_posture
    nullspace_damping: 2.0           # [N m s/rad]
    nullspace_posture: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]  # Q_HOME [rad]
    nullspace_projector: dynamic     # dynamic (M-consistent) | pseudoinverse
    joint_limit_margin: 0.1          # [rad] repulsive spring inside this band of an FR3 limit
    joint_limit_stiffness: 20.0      # [N m/rad] (0 disables it)
    # --- limits ---
    torque_limits: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]  # [N m], <= FR3 TAU_MAX
    torque_rate_limit: 1000.0        # [N m/s] change of the torque above gravity, per command
                                     # (x control_period); libfranka aborts above 1000
    control_period: 0.001            # [s] nominal tick for the rate limit
    gravity_compensation: true       # true: command includes g(q) (simulator); false: libfranka
                                     # adds gravity (config/fr3_franka_ros2.yaml); read-only
    joint_velocity_limits: [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26]  # [rad/s] FR3 dq_max
    joint_velocity_margin: 0.5       # [rad/s] guard band below dq_max: no torque driving faster
    joint_velocity_damping: 10.0     # [N m s/rad] guard brake per rad/s inside the band
    # --- inputs / outputs ---
    watchdog_timeout: 0.1            # [s] of the node clock (sim time with use_sim_time)
    max_linear_speed: 1.0            # [m/s] faster desired twists are scaled down
    max_angular_speed: 2.5           # [rad/s]
    publish_divider: 1               # ee_pose / ee_twist every n-th tick
    status_period: 0.1               # [s] of wall time, emp/status and /diagnostics
    joint_state_timeout_s: 0.5       # [s] of wall time without joint_states -> status ERROR
    lockstep_burst_s: 0.25           # [s] wall: after a joint state, serve joint states, twists and
                                     # the status directly (no executor) this long; 0 disables it;
                                     # parameter services wait up to this long
    joint_states_reliability: reliable  # QoS of the joint_states reader: reliable | best_effort
