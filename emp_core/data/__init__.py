"""Data: the demonstration value object, data set loaders, preprocessing, segmentation, synthetic demos.

* :mod:`~emp_core.data.demonstration` -- :class:`~emp_core.data.demonstration.Demonstration`,
  one recorded SE(3) trajectory (times, positions, xyzw quaternions, gripper, meta);
* :mod:`~emp_core.data.datasets` -- loaders of the public data sets (LASA, Franka HDF5, UMI,
  CLFD) and where to find them;
* :mod:`~emp_core.data.preprocess` -- trim, resample, smooth, check (pure functions);
* :mod:`~emp_core.data.segmentation` -- sub-goal segmentation of a multi-step demonstration
  (UVD, gripper cuts);
* :mod:`~emp_core.data.synthetic` -- generated human-like demonstrations (book placing,
  pouring), the minimum-jerk profile and path helpers.

Dependencies (no cycles): demonstration <- datasets, preprocess, segmentation, synthetic.
"""
