# Table II pick and place LIVE (python -m benchmarks.table2 --live, benchmarks/table2/live.py): the
# objects and tags of table2_pick_and_place_tagged.yaml (objects verbatim), no demonstration gripper (the
# robot does the task), and a 640x480 camera placed for the robot's hand (its comment says why)
# that the harness renders at 30 Hz of simulated time (benchmarks/table2/live_camera.py). The
# tracker (emp_ros.tracker_node with config/tags_table2.yaml) uses the camera pose below as its
# extrinsic (a calibrated fixed camera): the base reference cube may be hidden by the arm.
version: 1
name: table2_pick_and_place_live
gravity: [0.0, 0.0, -9.81]
tags: ../tags_table2.yaml
table:
  size: [1.0, 1.4, 0.04]
  position: [0.35, 0.0, -0.02]
  color: [0.55, 0.42, 0.30, 1.0]
  friction: 0.8
objects:
  - name: cube_a
    shape: box
    size: [0.04, 0.04, 0.04]
    mass: 0.05
    pose: [0.45, -0.22, 0.02, 0.0, 0.0, 0.258819, 0.965926]   # yaw +30 deg
    color: [0.85, 0.20, 0.15, 1.0]
    friction: 0.8
  - name: cube_b
    shape: box
    size: [0.04, 0.04, 0.04]
    mass: 0.05
    pose: [0.58, -0.06, 0.02, 0.0, 0.0, 0.173648, 0.984808]   # yaw +20 deg
    color: [0.15, 0.55, 0.20, 1.0]
    friction: 0.8
  - name: box                     # static open box; frame at the centre of its bottom face
    shape: compound
    mass: 0.0
    pose: [0.48, 0.24, 0.0, 0.0, 0.0, -0.130526, 0.991445]    # yaw -15 deg
    color: [0.70, 0.55, 0.30, 1.0]
    friction: 0.8
    parts:                        # inner 0.20 (x) x 0.14 (y), walls 0.01 thick, 0.05 high
      - {size: [0.22, 0.16, 0.006], position: [0.0, 0.0, 0.003]}     # floor (top at 0.006)
      - {size: [0.22, 0.01, 0.05], position: [0.0, -0.075, 0.025]}   # walls
      - {size: [0.22, 0.01, 0.05], position: [0.0, 0.075, 0.025]}
      - {size: [0.01, 0.14, 0.05], position: [-0.105, 0.0, 0.025]}
      - {size: [0.01, 0.14, 0.05], position: [0.105, 0.0, 0.025]}
camera:
  # in front of the workspace (+x), closer and narrower than the tagged scene's (52 x 40 deg):
  # the cubes' 26 mm tags at ~20 px (two faces each), the box's +x wall
  width: 640
  height: 480
  fx: 650.0
  fy: 650.0
  cx: 319.5
  cy: 239.5
  near: 0.05
  far: 4.0
  position: [1.00, 0.02, 0.55]
  look_at: [0.50, 0.02, 0.02]
  up: [0.0, 0.0, 1.0]
  rate_hz: 30.0
