"""emp_perception: camera images to body poses, and a recorded demonstration to a task.

ROS-free (numpy, OpenCV, the math of :mod:`emp_core`); the nodes of :mod:`emp_ros` call it
(``emp-tracker`` runs :class:`~emp_perception.tags.TagTracker`, ``emp-extract`` and the
extraction node run :mod:`emp_perception.extract`).

* :mod:`~emp_perception.bodies` -- the tag configuration: rigid bodies carrying AprilTags
  (``tag2body``), the base reference, the YAML file format.
* :mod:`~emp_perception.tags` -- tag tracking, one module per stage: ``camera`` (pinhole
  model), ``detection`` (+ ``edges``: sub-pixel corners), ``pnp`` (one tag's pose),
  ``fusion`` (one pose per body from all its tags), ``tracker`` (frames in, base-frame body
  poses out).
* :mod:`~emp_perception.filters` -- :class:`~emp_perception.filters.PoseFilter`, the jitter
  filter and jump gate every tracked body passes.
* :mod:`~emp_perception.extract` -- demonstration to task: ``recording`` (the tracks),
  ``settings``, ``robust`` (track statistics), ``pipeline`` (still phases, cleaned
  demonstration, relevant objects, keyposes), ``fitting`` (the certified policy),
  ``report`` and ``plot`` (the files written).

Notation: poses (7,) = (x, y, z, qx, qy, qz, qw) [m], scalar-last unit quaternions; (4, 4)
transforms named by their frames (``body2camera``, ``camera2base``); ``camera`` is the OpenCV
optical frame (z forward, x right, y down); pixels (u, v) with pixel centres at integers.
"""
