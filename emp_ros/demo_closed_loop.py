"""Closed-loop stage of the main demo: the learned task on the simulated FR3, objects moving.

Starts the graph sim (lockstep, paced at 1x) + controller + policy with
:class:`emp_ros.launch.Launcher`, plays the role of the pose source (publishes the target
object's pose at 30 Hz: first where it was in the demonstration, then moved by a few
centimetres and turned, during execution), records the simulator's ground-truth TCP path,
the object poses and the policy's ``/emp/status``, and plots them.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emp_core.robot.fr3 import BASE_FRAME

__all__ = ["ClosedLoopResult", "run_closed_loop", "plot_closed_loop"]

POSE_RATE_HZ = 30.0


@dataclass
class ClosedLoopResult:
    """What the closed-loop run recorded (wall-clock times [s] from the start of the run)."""

    ee_t: list[float] = field(default_factory=list)
    ee_poses: list[np.ndarray] = field(default_factory=list)
    object_t: list[float] = field(default_factory=list)
    object_poses: list[np.ndarray] = field(default_factory=list)
    status_t: list[float] = field(default_factory=list)
    status: list[dict[str, str]] = field(default_factory=list)
    goals: list[tuple[float, np.ndarray]] = field(default_factory=list)
    reached: list[tuple[float, float, float]] = field(
        default_factory=list
    )  # t, pos err [m], ang err [rad]
    settled: tuple[float, float] | None = (
        None  # pos err [m], ang err [rad] 1.5 s after reaching keypose 2
    )
    exit_code: int | None = None


def _graph(task_file: Path, q_init: np.ndarray | None, domain_id: int):
    from .launch import parse_graph

    sim_params = {
        "scene": "empty",
        "mode": "lockstep",
        "step_hz": 1000.0,
        "lockstep_max_rtf": 1.0,
        "camera_enabled": False,
    }
    if q_init is not None:
        sim_params["q_init"] = [float(v) for v in q_init]
    data = {
        "description": "make demo: sim + controller + EMP policy",
        "env": {"ROS_DOMAIN_ID": str(domain_id)},
        "on_exit": "stop_all",
        "stop_timeout": 5.0,
        "nodes": [
            {"name": "sim", "module": "sim.sim_node", "parameters": [sim_params]},
            {
                "name": "controller",
                "module": "emp_ros.controller_node",
                "parameters": [{"use_sim_time": True, "publish_divider": 5}],
            },
            {
                "name": "policy",
                "module": "emp_ros.policy_node",
                "parameters": [
                    {
                        "task_file": str(task_file),
                        "use_sim_time": True,
                        "object_topic_prefix": "/objects",
                        "assume_nominal_objects": False,
                    }
                ],
            },
        ],
    }
    return parse_graph(data, Path.cwd(), "<demo graph>")


def run_closed_loop(
    task_file: Path,
    nominal_object: np.ndarray,
    keypose: np.ndarray,
    *,
    q_init: np.ndarray | None = None,
    log_path: Path | None = None,
    reach_timeout_s: float = 90.0,
    pos_tol: float = 5e-3,
    ang_tol: float = np.deg2rad(3.0),
    domain_id: int | None = None,
) -> ClosedLoopResult:
    """Run the graph and the two-phase scenario; returns what was recorded."""
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from emp_core.geometry.poses import compose_poses
    from emp_core.geometry.rotations import (
        quat_multiply,
        quaternion_distance,
        quaternion_from_rotvec,
    )

    from .conversions import fill_pose_msg, pose_from_msg
    from .launch import Launcher

    dom = int(domain_id if domain_id is not None else 100 + os.getpid() % 100)
    res = ClosedLoopResult()
    log = open(log_path, "w") if log_path else open(os.devnull, "w")  # noqa: SIM115
    launcher = Launcher(_graph(task_file, q_init, dom), stdout=log, stderr=log)
    runner = threading.Thread(target=lambda: setattr(res, "exit_code", launcher.run()), daemon=True)
    runner.start()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=dom)
    # on the graph's clock (simulated time): the policy rejects stamps from the future
    node = rclpy.create_node(
        "emp_demo_client",
        context=ctx,
        parameter_overrides=[Parameter("use_sim_time", value=True)],
    )
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    t0 = time.monotonic()
    lock = threading.Lock()

    def on_ee(msg):
        with lock:
            res.ee_t.append(time.monotonic() - t0)
            res.ee_poses.append(pose_from_msg(msg))

    def on_status(msg):
        for st in msg.status:
            if st.name == "emp_policy":
                with lock:
                    res.status_t.append(time.monotonic() - t0)
                    res.status.append({kv.key: kv.value for kv in st.values})

    node.create_subscription(PoseStamped, "/sim/ee_pose", on_ee, 10)
    node.create_subscription(DiagnosticArray, "/emp/status", on_status, 10)
    pub = node.create_publisher(PoseStamped, "/objects/target/pose", 10)
    current = {"pose": np.array(nominal_object, dtype=float)}
    stop = threading.Event()

    def stream():
        nxt = time.monotonic()
        while not stop.is_set():
            m = PoseStamped()
            m.header.frame_id = BASE_FRAME
            m.header.stamp = node.get_clock().now().to_msg()
            p = current["pose"].copy()
            fill_pose_msg(m.pose, p)
            pub.publish(m)
            with lock:
                res.object_t.append(time.monotonic() - t0)
                res.object_poses.append(p)
            nxt += 1.0 / POSE_RATE_HZ
            time.sleep(max(0.0, nxt - time.monotonic()))

    def wait_reached(goal):
        deadline = time.monotonic() + reach_timeout_s
        while time.monotonic() < deadline and runner.is_alive():
            with lock:
                last = res.ee_poses[-1] if res.ee_poses else None
            if last is not None:
                e_p = float(np.linalg.norm(last[:3] - goal[:3]))
                e_q = float(quaternion_distance(last[3:], goal[3:]))
                if e_p < pos_tol and e_q < ang_tol:
                    res.reached.append((time.monotonic() - t0, e_p, e_q))
                    return True
            time.sleep(0.05)
        return False

    streamer = threading.Thread(target=stream, daemon=True)
    try:
        deadline = time.monotonic() + 60.0
        while (
            pub.get_subscription_count() == 0 and time.monotonic() < deadline and runner.is_alive()
        ):
            time.sleep(0.05)
        streamer.start()
        goal1 = compose_poses(nominal_object, keypose)
        res.goals.append((time.monotonic() - t0, goal1))
        ok1 = wait_reached(goal1)
        if ok1:
            moved = np.array(nominal_object, dtype=float)
            yaw = np.deg2rad(25.0)
            shift = np.array([0.06, -0.08, 0.03])
            steps = int(1.5 * POSE_RATE_HZ)
            for i in range(1, steps + 1):
                s = i / steps
                moved = np.array(nominal_object, dtype=float)
                moved[:3] = nominal_object[:3] + s * shift
                moved[3:] = quat_multiply(
                    quaternion_from_rotvec([0.0, 0.0, s * yaw]), nominal_object[3:]
                )
                current["pose"] = moved
                time.sleep(1.0 / POSE_RATE_HZ)
            goal2 = compose_poses(moved, keypose)
            res.goals.append((time.monotonic() - t0, goal2))
            if wait_reached(goal2):
                time.sleep(1.5)  # let it settle, then measure
                with lock:
                    last = res.ee_poses[-1]
                res.settled = (
                    float(np.linalg.norm(last[:3] - goal2[:3])),
                    float(quaternion_distance(last[3:], goal2[3:])),
                )
    finally:
        stop.set()
        if streamer.is_alive():
            streamer.join(2.0)
        launcher.request_stop()
        runner.join(30.0)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        log.close()
    return res


def plot_closed_loop(res: ClosedLoopResult, demo_positions: np.ndarray, out: Path) -> list[str]:
    """Figures: demo vs executed path, object poses and errors over time, adaptation rate."""
    from matplotlib.figure import Figure

    from emp_core.geometry.rotations import quaternion_distance

    names = []
    ee = np.asarray(res.ee_poses) if res.ee_poses else np.zeros((0, 7))
    obj = np.asarray(res.object_poses) if res.object_poses else np.zeros((0, 7))
    fig = Figure(figsize=(7, 6))
    ax = fig.add_subplot(111, projection="3d")
    ax.plot(*demo_positions.T, "k", lw=2.5, label="demonstration")
    if len(ee):
        ax.plot(*ee[:, :3].T, color="tab:blue", lw=1.5, label="executed (sim ground truth)")
    for i, (_, g) in enumerate(res.goals):
        ax.scatter(
            *g[:3],
            color="tab:red" if i else "tab:green",
            s=40,
            label="moved keypose" if i else "demonstrated keypose",
        )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("demonstration vs executed TCP path")
    ax.legend(fontsize=8)
    fig.savefig(out / "closed_loop_path.png", dpi=110, bbox_inches="tight")
    names.append("closed_loop_path.png")

    fig = Figure(figsize=(8, 8))
    a1, a2, a3 = fig.subplots(3, 1, sharex=True)
    if len(obj):
        for k, c in zip(range(3), "xyz", strict=True):
            a1.plot(res.object_t, obj[:, k], label=f"target {c}")
        a1.set_ylabel("object position [m]")
        a1.legend(fontsize=7, ncol=3)
    if len(ee) and res.goals:
        goal_t = [g[0] for g in res.goals]
        idx = np.searchsorted(goal_t, res.ee_t, side="right") - 1
        goals = np.asarray([res.goals[max(i, 0)][1] for i in idx])
        e_p = np.linalg.norm(ee[:, :3] - goals[:, :3], axis=1)
        e_q = np.rad2deg(quaternion_distance(ee[:, 3:], goals[:, 3:]))
        a2.semilogy(res.ee_t, np.maximum(e_p, 1e-5) * 1e3, label="position error [mm]")
        a2.semilogy(res.ee_t, np.maximum(e_q, 1e-3), label="orientation error [deg]")
        a2.axhline(5.0, color="0.5", ls=":", lw=0.8)
        a2.legend(fontsize=7)
        a2.set_ylabel("error to keypose")
    if res.status:
        rate = [float(s.get("adaptation_rate_hz", "nan")) for s in res.status]
        lat = [float(s.get("adaptation_latency_ms", "nan")) for s in res.status]
        a3.plot(res.status_t, rate, label="adaptations / s")
        a3.plot(res.status_t, lat, label="adaptation latency [ms]")
        a3.legend(fontsize=7)
    a3.set_xlabel("wall time [s]")
    fig.savefig(out / "closed_loop_timeline.png", dpi=110, bbox_inches="tight")
    names.append("closed_loop_timeline.png")
    return names
