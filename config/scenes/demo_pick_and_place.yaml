# Pick and place of two cubes into a box, demonstrated the way the paper records it: a handheld
# tagged gripper moved by a (scripted) demonstrator, seen by a camera; the tracker turns the images
# into gripper and object poses, emp-record-demo records them (issue 7: a recorded multi-step
# demonstration with known sub-goals, tests/test_segmentation_recorded.py).
#
# Objects and layout: those of config/scenes/pick_and_place.yaml (cube_a, cube_b, box). Tags:
# config/tags_pick_and_place.yaml (the base reference cube and the demonstration gripper of
# config/tags.yaml; 26 mm tags on the cubes, 32 mm ones on the box walls) -- run the tracker with
# that tag config.
#
# The script (all TCP poses pointing down, z = approach, aligned with the cube / box yaw):
# start -> above cube_a -> grasp it [close] -> lift 12 cm, stop -> above spot 1 of the box ->
# place [open] -> lift 10 cm, stop -> above cube_b -> grasp it [close] -> lift, stop -> above
# spot 2 -> place [open] -> retreat. The hand stops at the grasps / places (the gripper acts in
# the stop) and after each lift; it passes through the "above" via-points without stopping.
# Sub-goals in UVD's sense (the motion after them heads away from where the next one ends): the
# four gripper events and the three stops after a lift (each lift rises away from the next
# goal, which lies lower). The other via-points lie on the way to the next goal.
# All poses in fr3_link0, (x, y, z, qx, qy, qz, qw) [m]; table top at z = 0.
version: 1
name: demo_pick_and_place
gravity: [0.0, 0.0, -9.81]
tags: ../tags_pick_and_place.yaml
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
  # 800x600, fx = fy = 800 px (53 x 41 deg field of view), ~0.85 m from the cubes, looking down
  # at ~45 deg: the cubes' 26 mm tags span ~20-25 px (at 640x480 with the same field of view
  # the tracker lost the cubes most of the time), the gripper's 40 mm ones ~40 px. 10 Hz of
  # simulated time (the recording takes ~45 s of wall time here, rendering inline).
  width: 800
  height: 600
  fx: 800.0
  fy: 800.0
  cx: 399.5
  cy: 299.5
  near: 0.05
  far: 4.0
  position: [1.08, 0.04, 0.78]
  look_at: [0.54, 0.04, 0.10]
  up: [0.0, 0.0, 1.0]
  rate_hz: 10.0
demo_gripper:
  tag_body: demo_gripper
  tcp2body: [0.0, 0.0, -0.11, 0.9238795, 0.3826834, 0.0, 0.0]   # TCP in the tag-cube frame
  pose: [0.50, 0.0, 0.24, 1.0, 0.0, 0.0, 0.0]       # at rest (replaced by the script's start)
  width: 0.08
  demonstration:
    start: trigger             # emp-record-demo --start-demonstrator publishes sim/demonstrator/start
    start_delay_s: 0.5         # (start: auto) simulated time before the script starts [s]
    seed: 0
    gripper_speed: 0.2         # [m/s]: 0.2 s to close on a cube, 0.2 s to open
    grasp_radius: 0.05         # closing picks up the nearest movable object within [m]
    noise: {tremor_m: 0.0004, tremor_rad: 0.002, drift_m: 0.002, drift_rad: 0.01,
            bulge_m: 0.02, placement_m: 0.002, placement_rad: 0.01, timing: 0.1}
    via_points:
      - {pose: [0.50, 0.0, 0.24, 1.0, 0.0, 0.0, 0.0], hold_s: 0.5}        # start, still
      - {frame: cube_a, pose: [0.0, 0.0, 0.10, 1.0, 0.0, 0.0, 0.0], duration_s: 1.1}
      - {frame: cube_a, pose: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], duration_s: 0.6, hold_s: 0.6,
         gripper_width: 0.04, gripper_at_s: 0.2}                          # grasp cube_a
      - {frame: cube_a, pose: [0.0, 0.0, 0.12, 1.0, 0.0, 0.0, 0.0], duration_s: 0.6,
         hold_s: 0.4}                                                     # lift, stop
      - {frame: box, pose: [-0.045, 0.0, 0.14, 1.0, 0.0, 0.0, 0.0], duration_s: 1.3}
      - {frame: box, pose: [-0.045, 0.0, 0.04, 1.0, 0.0, 0.0, 0.0], duration_s: 0.6, hold_s: 0.6,
         gripper_width: 0.08, gripper_at_s: 0.2}                          # place at spot 1
      - {frame: box, pose: [-0.045, 0.0, 0.14, 1.0, 0.0, 0.0, 0.0], duration_s: 0.6,
         hold_s: 0.4}                                                     # lift, stop
      - {frame: cube_b, pose: [0.0, 0.0, 0.10, 1.0, 0.0, 0.0, 0.0], duration_s: 1.1}
      - {frame: cube_b, pose: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], duration_s: 0.6, hold_s: 0.6,
         gripper_width: 0.04, gripper_at_s: 0.2}                          # grasp cube_b
      - {frame: cube_b, pose: [0.0, 0.0, 0.12, 1.0, 0.0, 0.0, 0.0], duration_s: 0.6,
         hold_s: 0.4}                                                     # lift, stop
      - {frame: box, pose: [0.045, 0.0, 0.14, 1.0, 0.0, 0.0, 0.0], duration_s: 1.1}
      - {frame: box, pose: [0.045, 0.0, 0.04, 1.0, 0.0, 0.0, 0.0], duration_s: 0.6, hold_s: 0.6,
         gripper_width: 0.08, gripper_at_s: 0.2}                          # place at spot 2
      - {frame: box, pose: [0.045, 0.0, 0.16, 1.0, 0.0, 0.0, 0.0], duration_s: 0.6,
         hold_s: 0.9}                                                     # retreat, still
