# Table II cube pouring (config/scenes/table2_pouring.yaml) with tags, a camera and the tagged
# handheld demonstration gripper: the scene benchmarks/table2/camera.py records the ONE pouring
# demonstration in (python -m benchmarks.table2 --demo-source camera). The objects below are those
# of table2_pouring.yaml, verbatim (tests/test_table2_camera.py checks it): the tag plates, the
# base reference tag cube (config/tags_table2.yaml) and the demonstration gripper exist only here;
# the trials run in the untagged scene.
version: 1
name: table2_pouring_tagged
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
  # 1280x960, fx = fy = 900 px (71 x 56 deg field of view) in front of the workspace and to the
  # hand's side (-y): it sees two faces of the gripper's tag cube while the hand holds the cup
  # from -y (from straight in front one face looks at the camera and the pose is ambiguous),
  # the +x faces of the stand and the cup (the hand hides their -y faces at the start), the
  # pot's +x and -y walls and the base reference cube behind the objects
  width: 1280
  height: 960
  fx: 900.0
  fy: 900.0
  cx: 639.5
  cy: 479.5
  near: 0.05
  far: 4.0
  position: [0.90, -0.42, 0.70]
  look_at: [0.47, 0.0, 0.12]
  up: [0.0, 0.0, 1.0]
  rate_hz: 10.0
demo_gripper:                    # moved by benchmarks/table2/camera.py (no scripted demonstration here)
  tag_body: demo_gripper
  tcp2body: [0.0, 0.0, -0.11, 0.9238795, 0.3826834, 0.0, 0.0]   # TCP in the tag-cube frame
  pose: [0.40, 0.0, 0.40, 1.0, 0.0, 0.0, 0.0]       # at rest
  width: 0.08
