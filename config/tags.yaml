# AprilTag bodies tracked by emp-tracker (emp_ros/tracker_node.py); format: emp_perception/bodies.py.
# Family tag36h11; sizes are the black square's edge [m]; poses (x, y, z, qx, qy, qz, qw) [m].
# Each tag's printed face sits 0.5 mm outside the body surface (the sim renders a 1 mm plate
# behind it). The objects match config/scenes/book_placing.yaml (book: 0.16 x 0.03 x 0.22 m box;
# rack: 0.20 x 0.20 x 0.19 m compound).
version: 1
family: tag36h11
base_frame: fr3_link0

# The "pseudo-robot base": a 0.10 m tag cube fixed at a known pose in fr3_link0, on the table
# where the camera of config/scenes/book_placing.yaml sees it whole (bottom of its image).
base_reference:
  body: base_ref
  body2base: [0.70, 0.15, 0.05, 0.0, 0.0, 0.0, 1.0]

bodies:
  - name: base_ref
    role: reference
    tags:
      - {id: 0, size: 0.064, face: +x, position: [0.0505, 0.0, 0.0]}
      - {id: 1, size: 0.064, face: -x, position: [-0.0505, 0.0, 0.0]}
      - {id: 2, size: 0.064, face: +y, position: [0.0, 0.0505, 0.0]}
      - {id: 3, size: 0.064, face: -y, position: [0.0, -0.0505, 0.0]}
      - {id: 4, size: 0.064, face: +z, position: [0.0, 0.0, 0.0505]}

  # Demonstration gripper: a 0.06 m tag cube on the handheld gripper (body frame = cube centre).
  - name: demo_gripper
    role: gripper
    tags:
      - {id: 10, size: 0.04, face: +x, position: [0.0305, 0.0, 0.0]}
      - {id: 11, size: 0.04, face: -x, position: [-0.0305, 0.0, 0.0]}
      - {id: 12, size: 0.04, face: +y, position: [0.0, 0.0305, 0.0]}
      - {id: 13, size: 0.04, face: -y, position: [0.0, -0.0305, 0.0]}
      - {id: 14, size: 0.04, face: +z, position: [0.0, 0.0, 0.0305]}

  # Book (box 0.16 x 0.03 x 0.22 m, frame at its centre): two tags on each large face, two
  # small ones on each narrow end.
  - name: book
    role: object
    tags:
      - {id: 20, size: 0.07, face: -y, position: [0.0, -0.0155, 0.055]}
      - {id: 21, size: 0.07, face: -y, position: [0.0, -0.0155, -0.055]}
      - {id: 22, size: 0.07, face: +y, position: [0.0, 0.0155, 0.055]}
      - {id: 23, size: 0.07, face: +y, position: [0.0, 0.0155, -0.055]}
      - {id: 24, size: 0.02, face: +x, position: [0.0805, 0.0, 0.06]}
      - {id: 25, size: 0.02, face: +x, position: [0.0805, 0.0, -0.06]}
      - {id: 26, size: 0.02, face: -x, position: [-0.0805, 0.0, 0.06]}
      - {id: 27, size: 0.02, face: -x, position: [-0.0805, 0.0, -0.06]}

  # Rack (frame at the centre of its base plate's bottom): a tag pair on the front (+x) and
  # back (-x) ends and one tag on each outer divider.
  - name: rack
    role: object
    tags:
      - {id: 30, size: 0.065, face: +x, position: [0.1005, 0.05, 0.10]}
      - {id: 31, size: 0.065, face: +x, position: [0.1005, -0.05, 0.10]}
      - {id: 32, size: 0.065, face: -x, position: [-0.1005, 0.05, 0.10]}
      - {id: 33, size: 0.065, face: -x, position: [-0.1005, -0.05, 0.10]}
      - {id: 34, size: 0.08, face: +y, position: [0.0, 0.0965, 0.10]}
      - {id: 35, size: 0.08, face: -y, position: [0.0, -0.1005, 0.10]}
