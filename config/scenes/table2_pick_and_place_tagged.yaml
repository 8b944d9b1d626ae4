# Table II pick and place (config/scenes/pick_and_place.yaml) with tags, a camera and the tagged
# handheld demonstration gripper: the scene benchmarks/table2/camera.py records the ONE
# pick-and-place demonstration in (python -m benchmarks.table2 --demo-source camera). The objects
# below are those of pick_and_place.yaml, verbatim (tests/test_table2_camera.py checks it); the
# camera sees the robot's home pose, where this script starts (demo_pick_and_place.yaml's does
# not). Tags: config/tags_table2.yaml.
version: 1
name: table2_pick_and_place_tagged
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
  # 1280x960, fx = fy = 900 px (71 x 56 deg field of view) in front of the workspace (+x),
  # looking down at ~30 deg: the cubes' side and top tags both (from ~50 deg above, as in the
  # book scene, the cubes were not tracked before the motion) and the gripper at the robot's
  # home pose, where the script starts
  width: 1280
  height: 960
  fx: 900.0
  fy: 900.0
  cx: 639.5
  cy: 479.5
  near: 0.05
  far: 4.0
  position: [1.05, 0.0, 0.65]
  look_at: [0.42, 0.0, 0.28]
  up: [0.0, 0.0, 1.0]
  rate_hz: 10.0
demo_gripper:                    # moved by benchmarks/table2/camera.py (no scripted demonstration here)
  tag_body: demo_gripper
  tcp2body: [0.0, 0.0, -0.11, 0.9238795, 0.3826834, 0.0, 0.0]   # TCP in the tag-cube frame
  pose: [0.40, 0.0, 0.40, 1.0, 0.0, 0.0, 0.0]       # at rest
  width: 0.08
