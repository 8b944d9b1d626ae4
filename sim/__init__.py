"""sim: the PyBullet FR3 stand-in (the only package that imports PyBullet).

Scene:
- :mod:`sim.scene_model`: the typed scene description (objects, camera, demonstration gripper).
- :mod:`sim.scene`: scene YAML -> :class:`~sim.scene_model.Scene` (the one parser).
- :mod:`sim.scene_bodies`, :mod:`sim.tags`: the scene's PyBullet bodies and their tag plates.

Robot:
- :mod:`sim.robot`: :class:`~sim.robot.FrankaSim`, ROS-free, one explicit DIRECT client;
  :mod:`sim.torque` (command codes, counters), :mod:`sim.urdf_joints` (the URDF's joints),
  :mod:`sim.camera` (camera matrices), :mod:`sim.render_worker` (rendering in a child process).
- :mod:`sim.grasp`, :mod:`sim.judges`: a rigid grasp model and task verdicts for benchmarks.

Demonstrations:
- :mod:`sim.demonstrator`: the scripted human-like demonstration and its player;
  :mod:`sim.demo_gripper`: the tagged handheld gripper's visual model.

ROS:
- :mod:`sim.sim_node`: the rclpy node (``emp-sim``, ``python -m sim``), the only module that
  imports ``emp_ros``; :mod:`sim.node`: its ROS-free logic (parameters, command gate,
  timing, status, camera stream).

Frames: the PyBullet world frame is the robot base frame ``fr3_link0``.
"""
