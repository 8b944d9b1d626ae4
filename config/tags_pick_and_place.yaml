# AprilTag bodies of the pick-and-place demonstration scene (config/scenes/demo_pick_and_place.yaml),
# for the simulator (scene 'tags') and the tracker (emp-tracker -p tag_config:=...). Format:
# emp_perception/bodies.py; family tag36h11; sizes are the black square's edge [m] (the printed
# plate with its quiet zone is 1.5 x that); poses (x, y, z, qx, qy, qz, qw) [m].
#
# The base reference cube and the demonstration gripper are those of config/tags.yaml (same ids
# and offsets: the same physical gripper); the cubes and the box get their own tags:
# * cube_a (tags 50-54), cube_b (55-59): 4 cm cubes, one 26 mm tag on each face but the bottom
#   (a plate of 39 mm: the largest that fits a 40 mm face), frame at the cube centre;
# * box (tags 40-49): 32 mm tags on the outer faces of its 5 cm walls (two on each short wall,
#   three on each long one), frame at the centre of its bottom face.
version: 1
family: tag36h11
base_frame: fr3_link0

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

  - name: demo_gripper
    role: gripper
    tags:
      - {id: 10, size: 0.04, face: +x, position: [0.0305, 0.0, 0.0]}
      - {id: 11, size: 0.04, face: -x, position: [-0.0305, 0.0, 0.0]}
      - {id: 12, size: 0.04, face: +y, position: [0.0, 0.0305, 0.0]}
      - {id: 13, size: 0.04, face: -y, position: [0.0, -0.0305, 0.0]}
      - {id: 14, size: 0.04, face: +z, position: [0.0, 0.0, 0.0305]}

  - name: cube_a
    role: object
    tags:
      - {id: 50, size: 0.026, face: +x, position: [0.0205, 0.0, 0.0]}
      - {id: 51, size: 0.026, face: -x, position: [-0.0205, 0.0, 0.0]}
      - {id: 52, size: 0.026, face: +y, position: [0.0, 0.0205, 0.0]}
      - {id: 53, size: 0.026, face: -y, position: [0.0, -0.0205, 0.0]}
      - {id: 54, size: 0.026, face: +z, position: [0.0, 0.0, 0.0205]}

  - name: cube_b
    role: object
    tags:
      - {id: 55, size: 0.026, face: +x, position: [0.0205, 0.0, 0.0]}
      - {id: 56, size: 0.026, face: -x, position: [-0.0205, 0.0, 0.0]}
      - {id: 57, size: 0.026, face: +y, position: [0.0, 0.0205, 0.0]}
      - {id: 58, size: 0.026, face: -y, position: [0.0, -0.0205, 0.0]}
      - {id: 59, size: 0.026, face: +z, position: [0.0, 0.0, 0.0205]}

  # box: outer walls at x = +-0.11, y = +-0.08, 0.05 high
  - name: box
    role: object
    tags:
      - {id: 40, size: 0.032, face: +x, position: [0.1105, 0.04, 0.025]}
      - {id: 41, size: 0.032, face: +x, position: [0.1105, -0.04, 0.025]}
      - {id: 42, size: 0.032, face: -x, position: [-0.1105, 0.04, 0.025]}
      - {id: 43, size: 0.032, face: -x, position: [-0.1105, -0.04, 0.025]}
      - {id: 44, size: 0.032, face: +y, position: [0.065, 0.0805, 0.025]}
      - {id: 45, size: 0.032, face: +y, position: [0.0, 0.0805, 0.025]}
      - {id: 46, size: 0.032, face: +y, position: [-0.065, 0.0805, 0.025]}
      - {id: 47, size: 0.032, face: -y, position: [0.065, -0.0805, 0.025]}
      - {id: 48, size: 0.032, face: -y, position: [0.0, -0.0805, 0.025]}
      - {id: 49, size: 0.032, face: -y, position: [-0.065, -0.0805, 0.025]}
