# Table II, cube pouring (benchmarks/table2/): a cup (compound, open top) holding 8 cubes of
# 1.5 cm stands on a static stand ("stand", its start place); the robot starts holding the cup
# from the side (hand on the cup's -y side), carries it to the open pot, tilts it, brings it back upright and sets it down
# on the stand (the paper's start constraint).
# cup frame: centre of the bottom face; outer 0.06 x 0.06 x 0.10, walls 0.005, floor 0.006.
# stand frame: centre of its bottom face (0.09 x 0.09, 0.05 high; the cup stands 0.05 above it). pot frame: centre of the bottom
# face; inner 0.20 x 0.20, walls 0.08 high.
# All poses in fr3_link0, (x, y, z, qx, qy, qz, qw); table top at z = 0. The cubes' poses
# here are their places in the cup at the nominal cup pose (the harness moves them with it).
version: 1
name: table2_pouring
gravity: [0.0, 0.0, -9.81]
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
