"""Adaptation: morph a certified policy to new object poses, and serve it at run time.

* :mod:`~emp_core.adapt.laplacian` -- the chain of an ordered mixture and its Laplacian editing;
* :mod:`~emp_core.adapt.elastic` -- the Elastic Motion Policy (edit, re-learn, certify);
* :mod:`~emp_core.adapt.baseline` -- the rigid object-centric baseline;
* :mod:`~emp_core.adapt.rigid` -- rigid motions of policies (the baseline's, and a morph
  moved with constraints that all moved together);
* :mod:`~emp_core.adapt.nominal` -- the adapter that serves the nominal policy unchanged;
* :mod:`~emp_core.adapt.adapter` -- their base class (last valid policy, failure handling);
* :mod:`~emp_core.adapt.report` -- what an adaptation returns;
* :mod:`~emp_core.adapt.validation` -- checks of the poses an adapter is given;
* :mod:`~emp_core.adapt.samples` -- the demonstration samples the elastic policy re-learns from;
* :mod:`~emp_core.adapt.runtime` -- adaptation beside the control path (thread, child process).
"""
