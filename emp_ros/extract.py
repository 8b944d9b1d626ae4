"""``emp-extract``: demonstration bag -> task file (+ extraction report and PNG summary).

Usage::

    emp-extract demo1 -o demo1_task.npz
    emp-extract demo1 -o task.npz --end-object rack --start-object robot --n-components 6
    emp-extract demo1 -o task.npz --tcp2gripper 0 0 -0.11 0.92388 0.38268 0 0 --no-plot

Reads a bag written by ``emp-record-demo`` (or any rosbag2 bag with the same topics):
the demonstration gripper's tag-body poses (``--gripper-topic``, PoseStamped), its opening
(``--gripper-state-topic``: sensor_msgs/JointState -- width = ``position[0]``, or the sum of
the positions when there are two finger joints --, std_msgs/Float64 width [m], or
std_msgs/Bool closed) and the object poses ``<--object-prefix>/<name>/pose``. Pose stamps
are the messages' header stamps (the camera image times); Float64 / Bool gripper states,
which have no header, use the recorder's receive time. Every pose must be in the base frame
(``--base-frame``, default ``fr3_link0``; an empty frame id is accepted). Ground-truth topics
(``/sim/...``) are never read.

Then :func:`emp_perception.extract.extract_demonstration` (clean, still phases, relevant
objects, keyposes), :func:`emp_perception.extract.fit_task` (certified policy) and
:func:`emp_perception.extract.write_outputs`: ``<out>.npz`` (the task file the policy node
loads), ``<out>_extraction.yaml`` and ``<out>_summary.png``. Prints one summary line per
stage with its wall time.

Exit codes: 0 on success, 1 when the bag or the demonstration is unusable (one line saying
why: missing / truncated bag, no gripper poses, too short, no motion, ...), 2 on bad
arguments.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from emp_core.io.bag import BagError, BagReader, deserialize_message
from emp_core.robot.fr3 import BASE_FRAME

__all__ = ["read_demo_bag", "main", "DEFAULT_GRIPPER_TOPIC", "DEFAULT_GRIPPER_STATE_TOPIC"]

DEFAULT_GRIPPER_TOPIC = "/demo_gripper/pose"
DEFAULT_GRIPPER_STATE_TOPIC = "/demo_gripper/joint_states"
_POSE = "geometry_msgs/msg/PoseStamped"
_STATE_TYPES = ("sensor_msgs/msg/JointState", "std_msgs/msg/Float64", "std_msgs/msg/Bool")


def _stamp(header) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def read_demo_bag(
    path: str | Path,
    *,
    gripper_topic: str = DEFAULT_GRIPPER_TOPIC,
    gripper_state_topic: str | None = DEFAULT_GRIPPER_STATE_TOPIC,
    object_prefix: str = "/objects",
    base_frame: str = BASE_FRAME,
    closed_below: float = 0.06,
):
    """Read a demonstration bag into a :class:`~emp_perception.extract.DemoRecording`.

    Parameters
    ----------
    path : path
        The bag directory (or ``.mcap`` file).
    gripper_topic, gripper_state_topic, object_prefix : str
        See the module docstring (``gripper_state_topic`` None or missing: no gripper state).
    base_frame : str
        Frame every pose must be expressed in.
    closed_below : float
        A width below this [m] means closed.

    Raises
    ------
    BagError
        Missing, truncated or corrupted bag.
    ExtractionError
        No gripper pose topic or messages, a pose in another frame, an unsupported gripper
        state type.
    """
    from emp_perception.extract import DemoRecording, ExtractionError, GripperTrack, PoseTrack

    p = Path(path)
    with BagReader(p) as reader:
        topics = {t.name: t for t in reader.info.topics}
        if gripper_topic not in topics:
            raise ExtractionError(
                f"{p}: no {gripper_topic} topic (topics: {sorted(topics)}): "
                "was the tracker running "
                "and publishing the demonstration gripper's pose?"
            )
        if topics[gripper_topic].msgtype != _POSE:
            raise ExtractionError(
                f"{p}: {gripper_topic} is {topics[gripper_topic].msgtype}, expected {_POSE}"
            )
        if topics[gripper_topic].message_count == 0:
            raise ExtractionError(
                f"{p}: {gripper_topic} holds no messages: the gripper was never tracked"
            )
        prefix = object_prefix.rstrip("/") + "/"
        obj_topics = {
            name: name[len(prefix) : -len("/pose")]
            for name, t in topics.items()
            if name.startswith(prefix)
            and name.endswith("/pose")
            and t.msgtype == _POSE
            and "/" not in name[len(prefix) : -len("/pose")]
        }
        state = None
        if gripper_state_topic and gripper_state_topic in topics:
            state = topics[gripper_state_topic].msgtype
            if state not in _STATE_TYPES:
                raise ExtractionError(
                    f"{p}: {gripper_state_topic} is {state}; supported: {list(_STATE_TYPES)}"
                )
        wanted = [gripper_topic, *obj_topics] + ([gripper_state_topic] if state else [])
        poses: dict[str, list] = {name: [] for name in [gripper_topic, *obj_topics]}
        g_t, g_w, g_c = [], [], []
        for m in reader.messages(wanted):
            msg = deserialize_message(m.data, m.msgtype)
            if m.topic in poses:
                fid = msg.header.frame_id
                if fid not in ("", base_frame):
                    raise ExtractionError(
                        f"{p}: {m.topic} is in frame {fid!r}, expected {base_frame!r}"
                    )
                q, o = msg.pose.position, msg.pose.orientation
                poses[m.topic].append((_stamp(msg.header), q.x, q.y, q.z, o.x, o.y, o.z, o.w))
            elif state == "sensor_msgs/msg/JointState":
                if len(msg.position) == 0:
                    continue
                w = (
                    float(msg.position[0])
                    if len(msg.position) == 1
                    else float(np.sum(msg.position[:2]))
                )
                g_t.append(_stamp(msg.header))
                g_w.append(w)
            elif state == "std_msgs/msg/Float64":
                g_t.append(m.timestamp_ns * 1e-9)
                g_w.append(float(msg.data))
            else:
                g_t.append(m.timestamp_ns * 1e-9)
                g_c.append(bool(msg.data))

    def track(rows: list) -> PoseTrack:
        a = np.array(rows, dtype=float).reshape(-1, 8)
        a = a[np.argsort(a[:, 0], kind="stable")]
        a = a[np.all(np.isfinite(a), axis=1)]
        n = np.linalg.norm(a[:, 4:], axis=1)
        a = a[np.abs(n - 1.0) < 1e-3]
        return PoseTrack(t=a[:, 0], poses=a[:, 1:])

    gripper_state = None
    if g_t:
        order = np.argsort(np.asarray(g_t), kind="stable")
        t = np.asarray(g_t)[order]
        if g_w:
            w = np.asarray(g_w)[order]
            ok = np.isfinite(w)
            gripper_state = GripperTrack.from_widths(t[ok], w[ok], closed_below)
        else:
            gripper_state = GripperTrack(t=t, closed=np.asarray(g_c)[order])
    return DemoRecording(
        gripper=track(poses[gripper_topic]),
        objects={name: track(poses[topic]) for topic, name in obj_topics.items()},
        gripper_state=gripper_state,
        base_frame=base_frame,
        source=str(p),
    )


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="emp-extract", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", type=Path, help="demonstration bag (directory or .mcap)")
    ap.add_argument("-o", "--output", type=Path, required=True, help="task file to write (.npz)")
    ap.add_argument("--gripper-topic", default=DEFAULT_GRIPPER_TOPIC)
    ap.add_argument(
        "--gripper-state-topic", default=DEFAULT_GRIPPER_STATE_TOPIC, help="'' for none"
    )
    ap.add_argument("--object-prefix", default="/objects")
    ap.add_argument("--base-frame", default=BASE_FRAME)
    ap.add_argument(
        "--tcp2gripper",
        type=float,
        nargs=7,
        default=None,
        metavar="V",
        help="TCP in the gripper's tag-body frame: x y z qx qy qz qw "
        "(default: the bundled gripper's)",
    )
    ap.add_argument(
        "--end-object", default=None, help="override the end object (default: nearest static one)"
    )
    ap.add_argument(
        "--start-object",
        default=None,
        help="override the start: an object name or 'robot' (default: nearest within the radius)",
    )
    ap.add_argument("--start-radius", type=float, default=None, help="[m] (default 0.15)")
    ap.add_argument(
        "--closed-below", type=float, default=None, help="width [m] below which closed (0.06)"
    )
    ap.add_argument("--n-components", type=int, default=None, help="Gaussians (default: automatic)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-plot", action="store_true", help="do not write the PNG summary")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point of ``emp-extract``; returns the exit code."""
    args = _parser().parse_args(argv)
    from emp_core.exceptions import EmpError
    from emp_perception.extract import (
        ExtractionSettings,
        extract_demonstration,
        fit_task,
        write_outputs,
    )

    prog = "emp-extract"
    kwargs = {}
    if args.tcp2gripper is not None:
        kwargs["tcp2gripper"] = args.tcp2gripper
    for name in ("end_object", "start_object", "start_radius", "closed_below"):
        if getattr(args, name) is not None:
            kwargs[name] = getattr(args, name)
    try:
        settings = ExtractionSettings(**kwargs)
    except (EmpError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    try:
        t0 = time.perf_counter()
        rec = read_demo_bag(
            args.bag,
            gripper_topic=args.gripper_topic,
            gripper_state_topic=args.gripper_state_topic or None,
            object_prefix=args.object_prefix,
            base_frame=args.base_frame,
            closed_below=settings.closed_below,
        )
        t_read = time.perf_counter() - t0
        print(
            f"{prog}: read {args.bag}: {rec.gripper.n} gripper poses, objects "
            f"{ {k: v.n for k, v in rec.objects.items()} }, gripper state "
            f"{'none' if rec.gripper_state is None else rec.gripper_state.t.size} ({t_read:.2f} s)"
        )
        ex = extract_demonstration(rec, settings)
        ex.timings_s["read"] = t_read
        t_extract = sum(ex.timings_s[k] for k in ("clean", "phases", "demonstration", "objects"))
        start = (
            ex.start_object
            if ex.start_object == "robot"
            else (f"{ex.start_object} keypose {np.round(ex.start_keypose, 4).tolist()}")
        )
        print(
            f"{prog}: demonstration {ex.demo.duration:.2f} s ({ex.demo.n_samples} samples), "
            f"ends: {ex.end_reason}; end object {ex.end_object}, keypose "
            f"{np.round(ex.end_keypose, 4).tolist()}; start: {start} ({t_extract:.2f} s)"
        )
        for w in ex.warnings:
            print(f"{prog}: warning: {w}", file=sys.stderr)
        t1 = time.perf_counter()
        seg = fit_task(ex, n_components=args.n_components, seed=args.seed)
        ex.timings_s["fit"] = time.perf_counter() - t1
        print(f"{prog}: fitted K = {seg.policy.n_components} ({ex.timings_s['fit']:.2f} s)")
        out = write_outputs(args.output, ex, seg, plot=not args.no_plot)
    except (EmpError, BagError, OSError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    stages = ", ".join(f"{k} {v:.2f} s" for k, v in ex.timings_s.items())
    print(f"{prog}: wrote {', '.join(str(v) for v in out.values())} ({stages})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
