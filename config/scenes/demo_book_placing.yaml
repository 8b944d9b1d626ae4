# Book placing, demonstrated the way the paper records it: a handheld tagged gripper moved by a
# (scripted) demonstrator, seen by a camera; the tracker turns the images into gripper and
# object poses (emp-record-demo records them, emp-extract learns the task).
#
# The book (tags 20-27) and the rack (tags 30-35) carry the tags of config/tags.yaml; the base
# reference tag cube (tags 0-4) stands at its configured pose (0.70, 0.15, 0.05); the
# demonstration gripper carries the 0.06 m tag cube (tags 10-14) 0.11 m behind its TCP.
# Both objects are turned by 90 deg about z so that their large tagged faces look at the camera;
# the rack's slots are then spaced along the world x axis.
# All poses in fr3_link0, (x, y, z, qx, qy, qz, qw) [m]; table top at z = 0.
version: 1
name: demo_book_placing
gravity: [0.0, 0.0, -9.81]
tags: ../tags.yaml
table:
  size: [1.0, 1.4, 0.04]
  position: [0.35, 0.0, -0.02]
  color: [0.55, 0.42, 0.30, 1.0]
  friction: 0.8
objects:
  - name: book
    shape: box
    size: [0.16, 0.03, 0.22]     # x (depth), y (thickness), z (height) [m]
    mass: 0.4
    pose: [0.50, 0.22, 0.11, 0.0, 0.0, 0.7071068, 0.7071068]
    color: [0.15, 0.30, 0.75, 1.0]
    friction: 0.9
  - name: rack                   # static; slots open towards +z, spaced along the rack's y
    shape: compound
    mass: 0.0
    pose: [0.50, -0.18, 0.0, 0.0, 0.0, 0.7071068, 0.7071068]
    color: [0.45, 0.30, 0.18, 1.0]
    parts:
      - {size: [0.20, 0.20, 0.01], position: [0.0, 0.0, 0.005]}     # base plate
      - {size: [0.20, 0.01, 0.18], position: [0.0, -0.095, 0.10]}   # dividers: 3 slots of 0.052 m
      - {size: [0.20, 0.01, 0.18], position: [0.0, -0.033, 0.10]}
      - {size: [0.20, 0.01, 0.18], position: [0.0, 0.029, 0.10]}
      - {size: [0.20, 0.01, 0.18], position: [0.0, 0.091, 0.10]}
camera:
  # A RealSense-like colour camera (640x480, fx = fy = 615 px) ~0.8 m from the workspace.
  width: 640
  height: 480
  fx: 615.0
  fy: 615.0
  cx: 319.5
  cy: 239.5
  near: 0.05
  far: 4.0
  position: [1.15, 0.0, 0.78]
  look_at: [0.50, 0.02, 0.24]
  up: [0.0, 0.0, 1.0]
  rate_hz: 10.0
demo_gripper:
  tag_body: demo_gripper
  tcp2body: [0.0, 0.0, -0.11, 0.9238795, 0.3826834, 0.0, 0.0]   # TCP in the tag-cube frame
  pose: [0.50, 0.285, 0.21, 1.0, 0.0, 0.0, 0.0]      # at rest (replaced by the script's start)
  width: 0.08
  demonstration:
    start: trigger             # emp-record-demo --start-demonstrator publishes sim/demonstrator/start
    start_delay_s: 0.5         # (start: auto) simulated time before the script starts [s]
    seed: 0
    gripper_speed: 0.1         # [m/s]
    grasp_radius: 0.15         # closing picks up the nearest movable object within [m]
    noise: {tremor_m: 0.0004, tremor_rad: 0.002, drift_m: 0.002, drift_rad: 0.01,
            bulge_m: 0.02, placement_m: 0.002, placement_rad: 0.01, timing: 0.1}
    via_points:
      # grasp the book's top edge near one end (clear of its large tags), 1 cm below the top,
      # fingers closing across its thickness
      - {frame: book, pose: [0.065, 0.0, 0.10, 1.0, 0.0, 0.0, 0.0], hold_s: 1.0,
         gripper_width: 0.03, gripper_at_s: 0.3}
      # lift it
      - {frame: book, pose: [0.065, 0.0, 0.25, 1.0, 0.0, 0.0, 0.0], duration_s: 0.8}
      # over the middle slot of the rack
      - {frame: rack, pose: [0.065, -0.002, 0.37, 1.0, 0.0, 0.0, 0.0], duration_s: 1.6}
      # down into the slot (book bottom 5 mm above the base plate), release, wait
      - {frame: rack, pose: [0.065, -0.002, 0.225, 1.0, 0.0, 0.0, 0.0], duration_s: 1.0, hold_s: 1.2,
         gripper_width: 0.08, gripper_at_s: 0.6}
      # retreat
      - {frame: rack, pose: [0.065, -0.002, 0.32, 1.0, 0.0, 0.0, 0.0], duration_s: 0.7, hold_s: 0.3}
