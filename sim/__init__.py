"""sim: the PyBullet FR3 stand-in (the only package that imports PyBullet).

- :mod:`sim.scene`: scene YAML -> typed :class:`~sim.scene.Scene` (table, objects, camera).
- :mod:`sim.robot`: :class:`~sim.robot.FrankaSim`, ROS-free, one explicit DIRECT client.
- :mod:`sim.render_worker`: camera rendering in a child process, off the physics loop.
- :mod:`sim.sim_node`: the rclpy node (``emp-sim``, ``python -m sim``).

Frames: the PyBullet world frame is the robot base frame ``fr3_link0``.
"""
