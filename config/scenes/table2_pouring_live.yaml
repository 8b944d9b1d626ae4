# Table II pouring LIVE (python -m benchmarks.table2 --live, benchmarks/table2/live.py): the
# objects and tags of table2_pouring_tagged.yaml (objects verbatim), no demonstration gripper (the
# robot does the task), and a 640x480 camera placed for the robot's hand (its comment says why)
# that the harness renders at 30 Hz of simulated time (benchmarks/table2/live_camera.py). The
# tracker (emp_ros.tracker_node with config/tags_table2.yaml) uses the camera pose below as its
# extrinsic (a calibrated fixed camera): the base reference cube may be hidden by the arm.
version: 1
name: table2_pouring_live
gravity: [0.0, 0.0, -9.81]
tags: ../tags_table2.yaml
table:
  size: [1.0, 1.4, 0.04]
  position: [0.35, 0.0, -0.02]
  color: [0.55, 0.42, 0.30, 1.0]
  friction: 0.8
objects:
  - name: stand
    shape: compound
    mass: 0.0
    pose: [0.45, -0.12, 0.0, 0.0, 0.0, 0.0, 1.0]
    color: [0.35, 0.35, 0.40, 1.0]
    friction: 0.8
    parts:
      - {size: [0.09, 0.09, 0.05], position: [0.0, 0.0, 0.025]}
  - name: cup
    shape: compound
    mass: 0.06                   # light: the controller compensates no payload
    pose: [0.45, -0.12, 0.05, 0.0, 0.0, 0.0, 1.0]
    color: [0.80, 0.20, 0.20, 1.0]
    friction: 0.8
    parts:
      - {size: [0.06, 0.06, 0.006], position: [0.0, 0.0, 0.003]}       # floor
      - {size: [0.06, 0.005, 0.10], position: [0.0, -0.0275, 0.05]}    # walls
      - {size: [0.06, 0.005, 0.10], position: [0.0, 0.0275, 0.05]}
      - {size: [0.005, 0.05, 0.10], position: [-0.0275, 0.0, 0.05]}
      - {size: [0.005, 0.05, 0.10], position: [0.0275, 0.0, 0.05]}
  - name: pot
    shape: compound
    mass: 0.0
    pose: [0.55, 0.12, 0.0, 0.0, 0.0, 0.0, 1.0]
    color: [0.30, 0.45, 0.60, 1.0]
    friction: 0.8
    parts:
      - {size: [0.22, 0.22, 0.006], position: [0.0, 0.0, 0.003]}
      - {size: [0.22, 0.01, 0.08], position: [0.0, -0.105, 0.04]}
      - {size: [0.22, 0.01, 0.08], position: [0.0, 0.105, 0.04]}
      - {size: [0.01, 0.20, 0.08], position: [-0.105, 0.0, 0.04]}
      - {size: [0.01, 0.20, 0.08], position: [0.105, 0.0, 0.04]}
  - name: cube_0
    shape: box
    size: [0.015, 0.015, 0.015]
    mass: 0.002
    pose: [0.4410, -0.1290, 0.0640, 0.0, 0.0, 0.0, 1.0]
    color: [0.9, 0.75, 0.1, 1.0]
    friction: 0.5
  - name: cube_1
    shape: box
    size: [0.015, 0.015, 0.015]
    mass: 0.002
    pose: [0.4410, -0.1110, 0.0640, 0.0, 0.0, 0.0, 1.0]
    color: [0.9, 0.75, 0.1, 1.0]
    friction: 0.5
  - name: cube_2
    shape: box
    size: [0.015, 0.015, 0.015]
    mass: 0.002
    pose: [0.4590, -0.1290, 0.0640, 0.0, 0.0, 0.0, 1.0]
    color: [0.9, 0.75, 0.1, 1.0]
    friction: 0.5
  - name: cube_3
    shape: box
    size: [0.015, 0.015, 0.015]
    mass: 0.002
    pose: [0.4590, -0.1110, 0.0640, 0.0, 0.0, 0.0, 1.0]
    color: [0.9, 0.75, 0.1, 1.0]
    friction: 0.5
  - name: cube_4
    shape: box
    size: [0.015, 0.015, 0.015]
    mass: 0.002
    pose: [0.4410, -0.1290, 0.0795, 0.0, 0.0, 0.0, 1.0]
    color: [0.9, 0.75, 0.1, 1.0]
    friction: 0.5
  - name: cube_5
    shape: box
    size: [0.015, 0.015, 0.015]
    mass: 0.002
    pose: [0.4410, -0.1110, 0.0795, 0.0, 0.0, 0.0, 1.0]
    color: [0.9, 0.75, 0.1, 1.0]
    friction: 0.5
  - name: cube_6
    shape: box
    size: [0.015, 0.015, 0.015]
    mass: 0.002
    pose: [0.4590, -0.1290, 0.0795, 0.0, 0.0, 0.0, 1.0]
    color: [0.9, 0.75, 0.1, 1.0]
    friction: 0.5
  - name: cube_7
    shape: box
    size: [0.015, 0.015, 0.015]
    mass: 0.002
    pose: [0.4590, -0.1110, 0.0795, 0.0, 0.0, 0.0, 1.0]
    color: [0.9, 0.75, 0.1, 1.0]
    friction: 0.5
camera:
  # in front of the workspace (+x), 45 deg down, fx 600 (56 x 44 deg): the stand's +x and +y tags
  # and the pot's +x / -y walls over its whole 10 cm slide. The hand holds the cup from -y and hides
  # its tags: the cup is frozen while held (policy node held_at_start) and seen once set down. From
  # the +y side (tried first) the pot hid the stand: it was never tracked in the first trial.
  width: 640
  height: 480
  fx: 600.0
  fy: 600.0
  cx: 319.5
  cy: 239.5
  near: 0.05
  far: 4.0
  position: [1.00, -0.10, 0.60]
  look_at: [0.50, 0.0, 0.08]
  up: [0.0, 0.0, 1.0]
  rate_hz: 30.0
