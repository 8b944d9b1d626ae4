# Closed loop: simulator + controller + EMP policy. The policy reads the objects' poses from the
# simulator's ground truth (/sim/objects/<name>/pose); for the camera + tag tracker path, drop
# object_topic_prefix (default /objects) and add the tracker node.
#
#   EMP_TASK_FILE=/path/to/task.yaml emp-launch config/graphs/closed_loop.yaml
#
# Record a run next to it:  emp-record -o run1 /joint_states /ee_pose /emp/desired_twist \
#     /sim/objects/book/pose /emp/status
# Schema and behaviour: docs/launch.md. Relative paths resolve against this folder.
description: PyBullet FR3 stand-in + impedance controller + EMP policy (lockstep, sim time)
on_exit: stop_all
stop_timeout: 5.0
nodes:
  - name: sim
    module: sim.sim_node
    parameters:
      - scene: ${EMP_SCENE:-book_placing}
        mode: lockstep
        step_hz: 1000.0
        lockstep_max_rtf: 1.0      # paced: leaves CPU to the policy's adaptation worker
        clock_hz: 200.0            # /clock at the policy's control rate (its ticks fall on it)
  - name: controller
    module: emp_ros.controller_node
    parameters:
      - use_sim_time: true
        publish_divider: 5         # /ee_pose at 200 Hz: the policy's control rate
  - name: policy
    module: emp_ros.policy_node
    parameters:
      - task_file: ${EMP_TASK_FILE}
        object_topic_prefix: /sim/objects
        use_sim_time: true
