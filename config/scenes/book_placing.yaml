# Book placing (stand-in for the paper's task): a book standing near the demonstrations' start
# (~(0.53, 0.30) m) and a three-slot rack near their end (~(0.42, -0.21) m).
# All poses in fr3_link0, (x, y, z, qx, qy, qz, qw); table top at z = 0.
version: 1
name: book_placing
gravity: [0.0, 0.0, -9.81]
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
    pose: [0.53, 0.30, 0.11, 0.0, 0.0, 0.0, 1.0]
    color: [0.15, 0.30, 0.75, 1.0]
    friction: 0.9
  - name: rack                   # static; slots open towards +z, spaced along y
    shape: compound
    mass: 0.0
    pose: [0.45, -0.25, 0.0, 0.0, 0.0, 0.0, 1.0]
    color: [0.45, 0.30, 0.18, 1.0]
    parts:
      - {size: [0.20, 0.20, 0.01], position: [0.0, 0.0, 0.005]}     # base plate
      - {size: [0.20, 0.01, 0.18], position: [0.0, -0.095, 0.10]}   # dividers: 3 slots of 0.052 m
      - {size: [0.20, 0.01, 0.18], position: [0.0, -0.033, 0.10]}
      - {size: [0.20, 0.01, 0.18], position: [0.0, 0.029, 0.10]}
      - {size: [0.20, 0.01, 0.18], position: [0.0, 0.091, 0.10]}
camera:
  # Low resolution by default (TinyRenderer cost grows with pixels); raise to 640x480
  # (fx = fy = 615, cx = 319.5, cy = 239.5) for AprilTag work.
  width: 320
  height: 240
  fx: 307.5
  fy: 307.5
  cx: 159.5
  cy: 119.5
  near: 0.05
  far: 4.0
  position: [1.55, 0.0, 0.95]
  look_at: [0.35, 0.0, 0.30]
  up: [0.0, 0.0, 1.0]
  rate_hz: 10.0
