# Table II, book placing (benchmarks/table2/): a book standing on the table and a static
# rack of three slots entered from the FRONT opening (like a shelf seen from the side).
# Rack frame: origin at the centre of the base plate's bottom face, x = into the rack (the
# front opening at x = -0.10, the back wall at x = +0.10), y = across the slots, z = up.
# Slots 0.065 m wide (dividers 0.01 thick, 0.16 high above the plate), centres at
# y = -0.075, 0, +0.075; seen from the front (looking along +x) the rightmost slot is the
# one at y = -0.075. The book (0.16 deep, 0.03 thick, 0.22 high) sticks out 6 cm above the
# dividers, where the gripper holds it (top-down, fingers across the thickness).
# All poses in fr3_link0, (x, y, z, qx, qy, qz, qw); table top at z = 0.
version: 1
name: table2_book
gravity: [0.0, 0.0, -9.81]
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
