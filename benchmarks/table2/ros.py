"""``--backend ros`` of :mod:`benchmarks.table2`: one trial through the real ROS nodes.

Graph per trial (its own ``ROS_DOMAIN_ID``, ``FASTDDS_BUILTIN_TRANSPORTS=SHM``):

* the simulator: :class:`sim.sim_node.SimNode` instantiated IN this process (lockstep,
  1 kHz physics, ``control_decimation`` 2, paced at ``lockstep_max_rtf`` 1.0, no camera),
  so that the harness can place the objects of the trial's layout in its PyBullet world,
  run the grasp model (:class:`sim.grasp.RigidGrasp`) and the task's entry monitor after
  every lockstep advance, and judge from the ground-truth state at the end;
* ``emp_ros.controller_node`` (500 Hz, sim time) and ``emp_ros.policy_node`` (the task
  file learned from the ONE demonstration, ``method`` emp or baseline, adaptation in its
  child process) as child processes started by :class:`emp_ros.launch.Launcher`;
* the object poses: the harness streams the simulator's ground truth on
  ``/objects/<name>/pose`` at 30 Hz of simulated time (stamped with sim time), the pose of
  an object held in the gripper frozen at its grasp pose while it is held. Why: the segment
  after a grasp starts at the grasp pose in the grasped object's frame (the multi-step
  learner's start constraint); a stream that follows the carried object drags that start
  along with the hand and the node re-morphs the active segment continuously (the robot
  stalls right after the grasp).

The trial ends when the policy node reports ``task_finished`` on ``/emp/status`` (then
``SETTLE_S`` of simulated settling) or at the task's ``t_max`` of simulated time; the
judge is the in-process one (:mod:`sim.judges` via the task definition). ``dmp`` is not a
policy node method: it runs in-process only.

Pouring starts with the cup in the hand: the arm's start configuration (IK) is the sim
node's ``q_init``; the gripper is closed and the grasp attached before the graph's policy
starts acting (the policy node sends a zero twist until its first adaptation).
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from benchmarks.table2.common import (
    CONTROLLER_PARAMETERS,
    SETTLE_S,
    TrialOutcome,
    ik,
    round_layout,
)
from benchmarks.table2.tasks import get_task
from benchmarks.table2.trial import learned

__all__ = ["run_trial_ros"]

POSE_RATE_HZ = 30.0  # [Hz] of simulated time: the object pose stream (as a tracker's)
WALL_TIMEOUT_FACTOR = 6.0  # wall-clock budget = this x the task's t_max (loaded machine)


def _domain_id() -> int:
    return 150 + (os.getpid() * 7 + int(time.time() * 1000)) % 80


def run_trial_ros(task_name: str, layout: dict, method: str, *, seed: int = 0, cell: str = "",
                  trial: int = 0, demo_source: str = "script"):
    """One trial of ``task_name`` in ``layout`` through the ROS nodes (module docstring),
    the task file learned from the demonstration of ``demo_source``
    (:func:`benchmarks.table2.trial.learned`)."""
    from emp_core.exceptions import InvalidInputError
    from emp_core.geometry.poses import compose_poses, relative_pose
    from emp_core.robot.fr3 import BASE_FRAME, Q_HOME
    from emp_core.robot.model import RobotModel
    from emp_core.tasks.taskfile import save_task_file

    if method not in ("emp", "baseline"):
        raise InvalidInputError(f"--backend ros runs emp / baseline only, got {method!r}")
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
    t_wall = time.perf_counter()
    task = get_task(task_name)
    segments, demo, nominal = learned(task_name, 0, demo_source)
    q0 = np.asarray(Q_HOME, dtype=float)
    if task.start_in_hand:
        held = task.graspable[0]
        start = compose_poses(layout[held], relative_pose(np.asarray(demo.poses[0]), nominal[held]))
        q0 = ik(RobotModel(), start, q0)
    tmp = Path(tempfile.mkdtemp(prefix="table2_ros_"))
    task_file = save_task_file(tmp / f"{task_name}.npz", segments, name=task_name)
    dom = _domain_id()
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from emp_ros.conversions import fill_pose_msg
    from emp_ros.launch import Launcher, parse_graph
    from sim.grasp import RigidGrasp
    from sim.judges import RobotContactLog
    from sim.sim_node import SimNode

    graph = parse_graph({
        "description": "table2 trial: controller + policy (the sim runs in the harness)",
        "env": {"ROS_DOMAIN_ID": str(dom)},
        "on_exit": "stop_all",
        "stop_timeout": 5.0,
        "nodes": [
            {"name": "controller", "module": "emp_ros.controller_node",
             "parameters": [{"use_sim_time": True, "publish_divider": 2,
                             "control_period": 0.002, **CONTROLLER_PARAMETERS}]},
            {"name": "policy", "module": "emp_ros.policy_node",
             "parameters": [{"task_file": str(task_file), "use_sim_time": True,
                             "method": method, "object_topic_prefix": "/objects",
                             "assume_nominal_objects": False}]},
        ],
    }, Path.cwd(), "<table2 graph>")
    log = open(tmp / "graph.log", "w")  # noqa: SIM115
    ctx = Context()
    rclpy.init(context=ctx, domain_id=dom)
    params = [Parameter("scene", value=task.scene), Parameter("mode", value="lockstep"),
              Parameter("step_hz", value=1000.0), Parameter("control_decimation", value=2),
              Parameter("lockstep_max_rtf", value=1.0), Parameter("camera_enabled", value=False),
              Parameter("q_init", value=[float(v) for v in q0]),
              Parameter("demonstrator_enabled", value=False)]
    sim_node = SimNode(context=ctx, parameter_overrides=params)
    sim = sim_node.sim
    for name, pose in layout.items():
        sim.set_object_pose(name, pose)
    grasp = RigidGrasp(sim, task.graspable, capture_radius=task.capture_radius)
    monitor = task.setup(sim, layout, grasp) if task.setup is not None else None
    contacts = RobotContactLog(sim, ignore=task.graspable + task.contact_ok)
    if task.start_in_hand:
        sim.set_gripper_width(0.0)
    state = {"finished_at": None, "segment": 0, "n": len(segments), "steps": 0}
    orig_advance = sim_node._advance

    def advance(n: int) -> None:  # grasp model and monitor after every lockstep advance
        orig_advance(n)
        state["steps"] += n
        if state["steps"] % 10 < n:
            grasp.update()
            contacts.update(sim.time - t_start)
        if monitor is not None and state["steps"] % task.monitor_every < n:
            monitor.update()

    sim_node._advance = advance
    client = rclpy.create_node("table2_client", context=ctx)

    def on_status(msg):
        for st in msg.status:
            if st.name != "emp_policy":
                continue
            kv = {k.key: k.value for k in st.values}
            state["segment"] = int(kv.get("active_segment", state["segment"]) or 0)
            done = kv.get("task_finished", "") in ("True", "true", "1")
            if done and state["finished_at"] is None:
                state["finished_at"] = sim.time

    client.create_subscription(DiagnosticArray, "/emp/status", on_status, 10)
    pubs = {n: client.create_publisher(PoseStamped, f"/objects/{n}/pose", 10)
            for n in task.policy_objects}
    frozen: dict[str, np.ndarray] = {}

    def publish_poses() -> None:
        t_ns = sim.time_ns
        for n, pub in pubs.items():
            if grasp.held == n:
                pose = frozen.setdefault(n, sim.object_pose(n))
            else:
                frozen.pop(n, None)
                pose = sim.object_pose(n)
            m = PoseStamped()
            m.header.frame_id = BASE_FRAME
            m.header.stamp.sec = int(t_ns // 1_000_000_000)
            m.header.stamp.nanosec = int(t_ns % 1_000_000_000)
            fill_pose_msg(m.pose, pose)
            pub.publish(m)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(sim_node)
    ex.add_node(client)
    launcher = Launcher(graph, stdout=log, stderr=log)
    exit_code = {}
    runner = threading.Thread(target=lambda: exit_code.setdefault("rc", launcher.run()),
                              daemon=True)
    reasons: list[str] = []
    trace: list[list[float]] = []
    t_start = sim.time
    try:
        runner.start()
        deadline = time.monotonic() + WALL_TIMEOUT_FACTOR * task.t_max + 60.0
        next_trace = next_pose = 0.0
        while time.monotonic() < deadline and runner.is_alive():
            ex.spin_once(timeout_sec=0.01)
            t = sim.time - t_start
            if t >= next_pose:
                publish_poses()
                next_pose = t + 1.0 / POSE_RATE_HZ
            if t >= next_trace:
                trace.append(sim.ee_pose()[:3].round(4).tolist())
                next_trace += 0.02
            fin = state["finished_at"]
            if fin is not None and sim.time >= fin + SETTLE_S:
                break
            if t >= task.t_max:
                break
        else:
            if not runner.is_alive():
                reasons.append(f"graph exited early (code {exit_code.get('rc')}, log {tmp})")
            else:
                reasons.append("wall-clock budget exceeded")
    finally:
        launcher.request_stop()
        runner.join(30.0)
        ok, why, final = task.judge(sim, layout, grasp, monitor)
        t_end = sim.time - t_start
        ex.shutdown()
        client.destroy_node()
        sim_node.close()
        sim_node.destroy_node()
        rclpy.shutdown(context=ctx)
        log.close()
    if state["finished_at"] is None:
        ok = False
        reasons.append(f"timeout in segment {state['segment']}")
    reasons += why
    if not ok:  # diagnostics of a failure (contacts alone do not fail a trial)
        reasons += contacts.reasons()
    return TrialOutcome(
        task=task_name, cell=cell, method=method, trial=trial, seed=seed, success=bool(ok),
        reasons=reasons, time_s=round(float(t_end), 3),
        segments_done=state["n"] if state["finished_at"] is not None else state["segment"],
        n_segments=state["n"], layout=round_layout(layout), final=final,
        grasps=[(e.kind, e.object, round(e.t, 3)) for e in grasp.events],
        wall_s=round(time.perf_counter() - t_wall, 1), backend="ros", demo_source=demo_source,
        trace=trace)
