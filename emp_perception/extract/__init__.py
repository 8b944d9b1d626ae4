"""Demonstration to task: clean a camera-tracked demonstration, find its keyposes, fit the policy.

Input: a :class:`DemoRecording` (:mod:`~.recording`) -- the demonstration gripper's tag-body
poses as the tracker published them (``fr3_link0``), the gripper's opening (width or
open/closed) and every tracked object's poses, each with its own time stamps (a rosbag2 bag is
read into one by :func:`emp_ros.extract.read_demo_bag`). The pipeline of
:func:`extract_demonstration` (:mod:`~.pipeline`; its thresholds in :class:`ExtractionSettings`,
:mod:`~.settings`; robust track statistics in :mod:`~.robust`):

1. **TCP track.** ``tcp2base = gripper2base * tcp2gripper`` for every gripper sample
   (``tcp2gripper``: the TCP in the gripper's tag-body frame, default
   :data:`DEFAULT_TCP2GRIPPER`); samples sorted, repeated stamps dropped, quaternions made
   sign-continuous, and outliers -- samples farther than ``outlier_m`` / ``outlier_rad``
   from the median of their +-2 neighbours -- removed (counted).
2. **Motion and still phases.** Speed = secant over +-``speed_window_s``; the demonstration
   moves where the speed exceeds ``still_speed`` [m/s] or the angular speed exceeds
   ``still_angular_speed`` [rad/s] (ignoring blips and pauses shorter than ``min_move_s``).
   It *ends* when the gripper starts opening for the first time after the motion started
   (the release), or at the end of the recording (always with ``end_at_release=False``:
   a multi-step demonstration, every gripper event kept for the segmentation). The
   **start pose** is the robust mean of the still samples before the motion (at most
   ``window_s`` of them), the **end pose** that of the still samples between the end of the
   motion and the end (at most ``window_s``); averaging a still phase beats one frame's
   tracking noise by ~sqrt(n).
3. **Cleaned demonstration.** The still windows replaced by their means, and so is every
   pause inside the motion (a still phase of at least ``min_pause_s``: the hand held at a
   grasp, a release, a via-point), the motion samples in between, then
   :func:`emp_core.data.preprocess.preprocess` (trim, resample to ``dt``, smooth, sign-continuous
   quaternions, attractor at ``w >= 0``); the gripper state (True = closed) at every
   resampled sample, read from the gripper-state track itself (denser than the camera-rate
   poses: events keep their time). The demonstration's last
   sample is the end pose.
4. **Relevant objects.** An object that moved during the demonstration (its position
   spread exceeds ``moved_m`` or its rotation spread ``moved_rad``) was manipulated (carried)
   and cannot anchor the end. The **end object** is the static tracked object whose frame
   origin is nearest the end pose (robust mean of all its samples). The **start object** is
   the object (its pose just before the motion) nearest the start pose if it lies within
   ``start_radius`` [m] and nearer than the robot base (the origin of ``fr3_link0``);
   otherwise the motion starts wherever the robot is (``"robot"``).
5. **Keyposes.** ``end keypose = inv(end object2base) * end pose`` (the final TCP pose in
   the end object's frame), likewise the start keypose.

:func:`fit_task` (:mod:`~.fitting`) then learns the certified policy
(:func:`emp_core.tasks.learning.learn_task`: the task's end keypose is the policy's attractor in
the end object's frame), and :func:`write_outputs` (:mod:`~.report`) writes the task file
(:func:`emp_core.tasks.taskfile.save_task_file`, format ``emp-task-file`` version 1), an
extraction report (YAML, format ``emp-extraction`` version 1, documented in
:func:`write_outputs`) and a PNG summary (:func:`plot_extraction`, :mod:`~.plot`).

Poses are (7,) = (x, y, z, qx, qy, qz, qw) [m], scalar-last unit quaternions, in the base
frame ``fr3_link0`` unless said otherwise; times [s] (the recording's stamps). Errors:
:class:`ExtractionError` (a :class:`~emp_core.exceptions.DemonstrationError`, so a
``ValueError``) with a one-line message saying what is missing or wrong.
"""

from .fitting import fit_task, policy_check
from .pipeline import Extraction, ObjectSummary, extract_demonstration
from .plot import plot_extraction
from .recording import DemoRecording, ExtractionError, GripperTrack, PoseTrack
from .report import EXTRACTION_FORMAT_VERSION, extraction_report, write_outputs
from .robust import mean_pose
from .settings import DEFAULT_TCP2GRIPPER, ROBOT_START, ExtractionSettings

__all__ = [
    "DEFAULT_TCP2GRIPPER",
    "EXTRACTION_FORMAT_VERSION",
    "ROBOT_START",
    "ExtractionError",
    "PoseTrack",
    "GripperTrack",
    "DemoRecording",
    "ExtractionSettings",
    "ObjectSummary",
    "Extraction",
    "mean_pose",
    "extract_demonstration",
    "fit_task",
    "policy_check",
    "extraction_report",
    "plot_extraction",
    "write_outputs",
]
