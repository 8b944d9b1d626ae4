"""The EMP paper's Table II in simulation: book placing, cube pouring, pick and place.

Run ``python -m benchmarks.table2 --help`` (:mod:`benchmarks.table2.table`). The modules, each
importing only the ones above it:

* :mod:`~benchmarks.table2.common` -- the loop's settings, trial seeds and records, scenes,
  planar poses, IK;
* :mod:`~benchmarks.table2.demos` -- the ONE scripted demonstration of each task and the
  policy learned from it;
* :mod:`~benchmarks.table2.feasibility` -- whether a pouring layout is physically valid;
* :mod:`~benchmarks.table2.tasks` -- layouts (ID, OOD), judges, the task registry;
* :mod:`~benchmarks.table2.camera` -- the demonstrations recorded through the simulated
  camera and the tag tracker (``--demo-source camera``);
* :mod:`~benchmarks.table2.dmp` -- the ``dmp`` method;
* :mod:`~benchmarks.table2.trial` -- one trial in-process (``--backend inproc``);
* :mod:`~benchmarks.table2.ros` -- one trial through the ROS nodes (``--backend ros``);
* :mod:`~benchmarks.table2.table` -- all trials, the results files, the plots, the command
  line;
* :mod:`~benchmarks.table2.live_scenario`, :mod:`~benchmarks.table2.live_camera`,
  :mod:`~benchmarks.table2.live` -- ``--live``: the camera in the loop, moving objects and a
  push, through the ROS nodes (issue 15).
"""

from benchmarks.table2.common import CONTROLLER_PARAMETERS, PAPER, TrialOutcome, ik, trial_seed
from benchmarks.table2.dmp import DmpSequence
from benchmarks.table2.table import Progress, format_table, main
from benchmarks.table2.trial import learned, run_trial

__all__ = [
    "CONTROLLER_PARAMETERS",
    "PAPER",
    "DmpSequence",
    "Progress",
    "TrialOutcome",
    "format_table",
    "ik",
    "learned",
    "main",
    "run_trial",
    "trial_seed",
]
