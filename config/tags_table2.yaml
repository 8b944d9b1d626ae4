# AprilTag bodies of the tagged Table II scenes (config/scenes/table2_book_tagged.yaml,
# table2_pouring_tagged.yaml, table2_pick_and_place_tagged.yaml): the demonstrations of python -m benchmarks.table2 --demo-source camera
# are recorded through the simulated camera with these tags (benchmarks/table2/camera.py).
# Format: emp_perception/bodies.py; family tag36h11; sizes are the black square's edge [m] (the
# printed plate with its quiet zone is 1.5 x that); poses (x, y, z, qx, qy, qz, qw) [m]. Every
# tag sits 0.5 mm outside the body's surface (visual-only plates: the geometry is that of the
# untagged scenes table2_book.yaml, table2_pouring.yaml, pick_and_place.yaml).
#
# The demonstration gripper (tags 10-14) is the one of config/tags.yaml. The base reference
# tag cube (tags 0-4, 0.10 m) stands at (0.25, 0.0, 0.05), behind the objects of every layout (seen
# from the cameras in front, at +x: two faces at 40-50 deg; seen face-on from above its depth was
# 16 mm off), clear of every object and of the demonstrated paths. The cubes and the box of pick and
# place carry the tags of config/tags_pick_and_place.yaml (ids 40-59).
version: 1
family: tag36h11
base_frame: fr3_link0

base_reference:
  body: base_ref
  body2base: [0.25, 0.0, 0.05, 0.0, 0.0, 0.0, 1.0]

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

  # book: 0.16 x 0.03 x 0.22 box, frame at its centre (the tags of config/tags.yaml)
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

  # rack of table2_book.yaml (frame at the centre of the base plate's bottom face): two tags on
  # the back wall's outer face (x = 0.11), one on each outer divider (y = +-0.1175)
  - name: rack
    role: object
    tags:
      - {id: 30, size: 0.065, face: +x, position: [0.1105, 0.055, 0.09]}
      - {id: 31, size: 0.065, face: +x, position: [0.1105, -0.055, 0.09]}
      - {id: 32, size: 0.08, face: +y, position: [0.0, 0.118, 0.09]}
      - {id: 33, size: 0.08, face: -y, position: [0.0, -0.118, 0.09]}

  # stand of table2_pouring.yaml: 0.09 x 0.09 x 0.05 block, frame at its bottom face's centre
  - name: stand
    role: object
    tags:
      - {id: 60, size: 0.032, face: +x, position: [0.0455, 0.0, 0.025]}
      - {id: 61, size: 0.032, face: -x, position: [-0.0455, 0.0, 0.025]}
      - {id: 62, size: 0.032, face: +y, position: [0.0, 0.0455, 0.025]}
      - {id: 63, size: 0.032, face: -y, position: [0.0, -0.0455, 0.025]}

  # cup of table2_pouring.yaml: 0.06 x 0.06 x 0.10, frame at its bottom face's centre; held from
  # -y (no tag there) with the fingers on the +-x faces around z = 0.06 (those tags sit lower)
  - name: cup
    role: object
    tags:
      - {id: 64, size: 0.03, face: +x, position: [0.0305, 0.0, 0.023]}
      - {id: 65, size: 0.03, face: -x, position: [-0.0305, 0.0, 0.023]}
      - {id: 66, size: 0.038, face: +y, position: [0.0, 0.0305, 0.05]}

  # pot of table2_pouring.yaml: 0.22 x 0.22 outer, walls 0.08 high, frame at its bottom's centre
  - name: pot
    role: object
    tags:
      - {id: 70, size: 0.045, face: +x, position: [0.1105, 0.05, 0.04]}
      - {id: 71, size: 0.045, face: +x, position: [0.1105, -0.05, 0.04]}
      - {id: 72, size: 0.045, face: -x, position: [-0.1105, 0.05, 0.04]}
      - {id: 73, size: 0.045, face: -x, position: [-0.1105, -0.05, 0.04]}
      - {id: 74, size: 0.045, face: +y, position: [0.05, 0.1105, 0.04]}
      - {id: 75, size: 0.045, face: +y, position: [-0.05, 0.1105, 0.04]}
      - {id: 76, size: 0.045, face: -y, position: [0.05, -0.1105, 0.04]}
      - {id: 77, size: 0.045, face: -y, position: [-0.05, -0.1105, 0.04]}

  # pick and place (config/tags_pick_and_place.yaml): 4 cm cubes, frame at the centre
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

  # box: outer walls at x = +-0.11, y = +-0.08, 0.05 high; frame at the centre of its bottom face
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
