# Table II book LIVE (python -m benchmarks.table2 --live, benchmarks/table2/live.py): the
# objects and tags of table2_book_tagged.yaml (objects verbatim), no demonstration gripper (the
# robot does the task), and a 640x480 camera placed for the robot's hand (its comment says why)
# that the harness renders at 30 Hz of simulated time (benchmarks/table2/live_camera.py). The
# tracker (emp_ros.tracker_node with config/tags_table2.yaml) uses the camera pose below as its
# extrinsic (a calibrated fixed camera): the base reference cube may be hidden by the arm.
version: 1
name: table2_book_live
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
  # in front of the workspace, lower than the tagged scene's (~40 deg down) and narrower (56 x 44
  # deg): the rack's back-wall and divider tags and the book's side tags are vertical, and from the
  # tagged scene's pose (50 deg down, fx 450 at 640 px) the rack was refused as too uncertain
  # (one foreshortened tag) once it had slid towards +x: the first live book trial failed on it
  width: 640
  height: 480
  fx: 600.0
  fy: 600.0
  cx: 319.5
  cy: 239.5
  near: 0.05
  far: 4.0
  position: [1.10, -0.15, 0.70]
  look_at: [0.45, -0.05, 0.10]
  up: [0.0, 0.0, 1.0]
  rate_hz: 30.0
