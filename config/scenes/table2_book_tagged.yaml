# Table II book placing (config/scenes/table2_book.yaml) with tags, a camera and the tagged handheld
# demonstration gripper: the scene benchmarks/table2/camera.py records the ONE book demonstration
# in (python -m benchmarks.table2 --demo-source camera). The objects below are those of
# table2_book.yaml, verbatim (tests/test_table2_camera.py checks it): the tag plates, the base
# reference tag cube (config/tags_table2.yaml) and the demonstration gripper exist only here;
# the trials run in the untagged scene.
version: 1
name: table2_book_tagged
gravity: [0.0, 0.0, -9.81]
tags: ../tags_table2.yaml
table:
  size: [1.0, 1.4, 0.04]
  position: [0.35, 0.0, -0.02]
  color: [0.55, 0.42, 0.30, 1.0]
  friction: 0.8
objects:
  - name: book
    shape: box
    size: [0.16, 0.03, 0.22]
    mass: 0.08                   # light: the controller compensates no payload
    pose: [0.55, 0.25, 0.11, 0.0, 0.0, 0.173648, 0.984808]    # yaw +20 deg
    color: [0.15, 0.30, 0.75, 1.0]
    friction: 0.9
  - name: rack
    shape: compound
    mass: 0.0
    pose: [0.50, -0.25, 0.0, 0.0, 0.0, -0.087156, 0.996195]   # yaw -10 deg
    color: [0.45, 0.30, 0.18, 1.0]
    friction: 0.5
    parts:
      - {size: [0.20, 0.235, 0.01], position: [0.0, 0.0, 0.005]}      # base plate (top 0.01)
      - {size: [0.01, 0.235, 0.17], position: [0.105, 0.0, 0.085]}    # back wall
      - {size: [0.20, 0.01, 0.16], position: [0.0, -0.1125, 0.09]}    # dividers
      - {size: [0.20, 0.01, 0.16], position: [0.0, -0.0375, 0.09]}
      - {size: [0.20, 0.01, 0.16], position: [0.0, 0.0375, 0.09]}
      - {size: [0.20, 0.01, 0.16], position: [0.0, 0.1125, 0.09]}
camera:
  # 1280x960, fx = fy = 900 px (71 x 56 deg field of view) in front of the workspace (+x),
  # looking down at ~50 deg: the book's -y face, the rack's back wall and +y divider, the
  # gripper's tag cube (its 40 mm tags span 30-45 px) and the base reference cube behind the
  # objects (two of its faces: a reference seen face-on from above fixed the camera 16 mm off)
  width: 1280
  height: 960
  fx: 900.0
  fy: 900.0
  cx: 639.5
  cy: 479.5
  near: 0.05
  far: 4.0
  position: [1.00, 0.0, 0.95]
  look_at: [0.38, 0.0, 0.15]
  up: [0.0, 0.0, 1.0]
  rate_hz: 10.0
demo_gripper:                    # moved by benchmarks/table2/camera.py (no scripted demonstration here)
  tag_body: demo_gripper
  tcp2body: [0.0, 0.0, -0.11, 0.9238795, 0.3826834, 0.0, 0.0]   # TCP in the tag-cube frame
  pose: [0.40, 0.0, 0.40, 1.0, 0.0, 0.0, 0.0]       # at rest
  width: 0.08
