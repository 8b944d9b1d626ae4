# Record a demonstration the way the paper does: through the camera. The simulator plays the
# scripted demonstration of the scene (a tagged handheld gripper carrying the book to the rack),
# renders the camera, the tag tracker turns images into gripper and object poses in fr3_link0,
# and emp-record-demo writes them (plus the gripper width) to a rosbag2 MCAP bag. The recorder
# starts the demonstrator once it receives gripper poses and stops when the demonstrator is
# done; its exit stops the graph.
#
#   EMP_DEMO_BAG=demo1 emp-launch config/graphs/record_demo.yaml   # (default bag: ./demo_bag)
#   emp-extract demo1 -o demo1_task.npz          # -> task file + report + PNG summary
#   EMP_SCENE=demo_book_placing EMP_TASK_FILE=demo1_task.npz emp-launch config/graphs/closed_loop.yaml
#   (start the arm near the demonstration's start, e.g. -p q_init:=[...] on the sim, as
#   tests/test_record_demo.py does: from Q_HOME the controller drives joint 6 into its limit
#   while turning the hand by 90 deg)
#
# The robot is held still by the controller (lockstep sim time). Rendering is inline
# (camera_worker: false): one 640x480 frame every 0.1 s of simulated time, deterministic.
# The tracker's uncertainty gates are widened for this ~0.8 m camera (its predicted standard
# deviations are several times the measured errors there).
# Schema and behaviour: docs/launch.md. Relative paths resolve against this folder.
description: scripted demonstration through the sim camera -> tag tracker -> demonstration bag
on_exit: stop_all
stop_timeout: 20.0  # the tracker may be mid-frame (a tag detection takes seconds on a loaded machine)
nodes:
  - name: sim
    module: sim.sim_node
    parameters:
      - scene: ${EMP_SCENE:-demo_book_placing}
        mode: lockstep
        step_hz: 1000.0
        camera_worker: false
  - name: controller
    module: emp_ros.controller_node
    parameters:
      - use_sim_time: true
  - name: tracker
    module: emp_ros.tracker_node
    parameters:
      - use_sim_time: true
        image_reliable: true         # the sim publishes reliably; best effort drops 640x480 frames
        max_position_std_m: 0.012
        max_rotation_std_deg: 4.0
        max_jump_m: 0.1              # the hand moves up to ~0.5 m/s: 50 mm between frames
  - name: recorder
    module: emp_ros.record_demo
    args: [-o, "${EMP_DEMO_BAG:-demo_bag}", --start-demonstrator, --until-done, --ground-truth]
    ros_args: [-p, "use_sim_time:=true"]
    required: true
