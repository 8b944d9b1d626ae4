# Pick and place of two cubes into an open box (issue 7, the EMP paper's multi-step task).
# Nominal (demonstration) layout: both cubes in front of the robot on its right (-y), the box
# to the side of both (+y). The yaws differ (30, 20, -15 deg) so that every segment of the
# demonstration turns the gripper about the vertical (the orientation DS learns a rate).
# All poses in fr3_link0, (x, y, z, qx, qy, qz, qw); table top at z = 0.
# benchmarks/pick_and_place.py moves the objects (set_object_pose) for its test-time layouts.
version: 1
name: pick_and_place
gravity: [0.0, 0.0, -9.81]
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
