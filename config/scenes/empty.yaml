# Table only. Frame: fr3_link0 (robot base at the origin, mounted on the table top, z = 0).
version: 1
name: empty
gravity: [0.0, 0.0, -9.81]
table:
  size: [1.0, 1.4, 0.04]        # full extents [m]
  position: [0.35, 0.0, -0.02]  # centre [m]: top surface at z = 0
  color: [0.55, 0.42, 0.30, 1.0]
  friction: 0.8
objects: []
