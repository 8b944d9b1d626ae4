"""Lockstep control-loop benchmark: simulator + controller as two processes over DDS (SHM).

Run from the repository root: ``python -m benchmarks.control_loop [--duration 10]``; prints a
table and writes ``benchmarks/results/control_loop.json`` (``--out`` to change)::

    {"lockstep_hz": .., "controller_tick_us": {"p50": .., "p99": ..},
     "roundtrip_ms": {"p50": .., "p99": ..}, "reference": {...}, ...}

What it measures (each phase on its own fresh ``ROS_DOMAIN_ID``)
------------------------------------------------------------------
1. **Reference**: ``sim.sim_node`` (lockstep, 1 kHz physics) answered by the zero-torque echo
   peer of ``emp_ros/testing.py`` (tagged answers): the loop rate the transport and the simulator
   allow with a peer that computes nothing.
2. **Controller**: the same simulator answered by ``emp_ros.controller_node`` (``use_sim_time``,
   default parameters), while this process publishes a zero desired twist at ``--twist-hz``
   (wall clock; the policy node's default rate is 200 Hz) -- the full per-tick path (FK,
   Jacobian, dynamics, passive DS law, null space, limits, ``ee_pose``/``ee_twist``).

* ``lockstep_hz`` -- simulated 1 kHz steps per wall second, from two ``/sim/status`` reports
  ``--duration`` seconds apart (after ``--warmup``), no extra subscriber on the loop topics.
* ``controller_tick_us`` -- the controller's compute time per tick, in the loop: wall time from
  receiving a joint state (raw bytes) to having the serialised torque command ready (p50/p99
  over its last 2000 ticks, from ``/emp/status``). ``controller_callback_us`` adds the DDS
  publish (``controller_callback_cpu_us``: the same span in thread CPU time).
  ``controller_tick_isolated_us``: the same compute measured in this process on the real node
  class without DDS (active mode with a desired twist, and hold mode) -- the Python cost alone,
  without the cache and scheduling effects of two processes sharing two cores.
* ``roundtrip_ms`` -- state -> torque latency seen by an observer in this process: arrival of
  the answer tagged with a state's stamp minus arrival of that state (raw subscriptions, only
  during a separate ``--rtt-duration`` window, so the observer does not slow the rate window).

The machine is shared (2 cores): the load average at start and end is recorded with the results.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import struct
import threading
import time
from pathlib import Path

import numpy as np

__all__ = ["main", "run_phase", "parse_command_tag"]

# The node harness lives with the tests (it is also what the node-level tests use).
from emp_ros.testing import NodeProcess, TestClient, unique_domain_id  # noqa: E402

_SIM_PARAMS = {
    "mode": "lockstep",
    "scene": "empty",
    "step_hz": 1000.0,
    "status_period_s": 0.5,
    "ground_truth_hz": 0.0,
    "lockstep_timeout_s": 2.0,
}


def parse_state_stamp(raw: bytes) -> int:
    """Stamp [ns] of a CDR-serialised sensor_msgs/JointState (header first)."""
    sec, nsec = struct.unpack_from("<iI", raw, 4)
    return sec * 1_000_000_000 + nsec


def parse_command_tag(raw: bytes) -> int | None:
    """The ``stamp`` tag [ns] of a CDR-serialised std_msgs/Float64MultiArray, or None."""
    (n_dim,) = struct.unpack_from("<I", raw, 4)
    if n_dim == 0:
        return None
    (n_label,) = struct.unpack_from("<I", raw, 8)
    label = raw[12 : 12 + n_label - 1]
    pos = 12 + n_label
    pos += (-(pos - 4)) % 4  # CDR: 4-byte alignment relative to the end of the 4-byte header
    size, stride = struct.unpack_from("<II", raw, pos)
    return size * 1_000_000_000 + stride if label == b"stamp" else None


def _values(msg) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


def _pct(x, q) -> float:
    return float(np.percentile(np.asarray(x, dtype=float), q)) if len(x) else float("nan")


def run_phase(
    peer: str, duration: float, warmup: float, rtt_duration: float, twist_hz: float
) -> dict:
    """One phase: ``peer`` is ``"echo"`` or ``"controller"``; returns the measured numbers."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from emp_core.robot.fr3 import BASE_FRAME
    from emp_ros.common import command_qos, latched_qos

    dom = unique_domain_id()
    if peer == "echo":
        peer_proc = NodeProcess(
            "emp_ros.zero_torque_echo", domain_id=dom, args=["--tagged"]
        )
    else:
        peer_proc = NodeProcess(
            "emp_ros.controller_node", domain_id=dom, params={"use_sim_time": True}
        )
    out: dict = {"peer": peer, "domain_id": dom}
    with (
        peer_proc,
        NodeProcess("sim.sim_node", domain_id=dom, params=_SIM_PARAMS) as sim,
        TestClient(dom, name="bench_client") as client,
    ):
        status = client.subscribe("/sim/status", DiagnosticArray, latched_qos(1))
        ctl_status = client.subscribe("/emp/status", DiagnosticArray, latched_qos(1))
        stop = threading.Event()
        twister = None
        if peer == "controller" and twist_hz > 0:
            pub = client.publisher("/emp/desired_twist", TwistStamped, command_qos(1))

            def publish_twists() -> None:
                msg = TwistStamped()
                msg.header.frame_id = BASE_FRAME
                while not stop.wait(1.0 / twist_hz):
                    pub.publish(msg)

            twister = threading.Thread(target=publish_twists, daemon=True)
            twister.start()

        def report(after: float):
            """First /sim/status received after monotonic time ``after``: (arrival, values)."""
            n0 = status.count
            msg = status.wait_for(timeout=30.0, after_count=n0)
            if msg is None:
                raise RuntimeError(
                    f"no /sim/status\nsim:\n{sim.log_tail()}\npeer:\n{peer_proc.log_tail()}"
                )
            while status.times[-1] < after:
                msg = status.wait_for(timeout=30.0, after_count=status.count)
            return status.times[-1], _values(msg)

        # wait until the loop runs, then warm up
        deadline = time.monotonic() + 60.0
        while True:
            t, v = report(time.monotonic())
            if int(v["steps"]) > 100:
                break
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"lockstep loop did not start\nsim:\n{sim.log_tail()}\n"
                    f"peer:\n{peer_proc.log_tail()}"
                )
        load0 = os.getloadavg()
        t0, v0 = report(time.monotonic() + warmup)
        t1, v1 = report(t0 + duration)
        out["lockstep_hz"] = (int(v1["steps"]) - int(v0["steps"])) / (t1 - t0)
        out["window_s"] = t1 - t0
        out["sim_counters"] = {
            k: int(v1[k])
            for k in (
                "lockstep_answers",
                "lockstep_stale_answers",
                "lockstep_timeouts",
                "torque_clamped",
            )
        }
        if peer == "controller":
            msg = ctl_status.wait_for(timeout=10.0, after_count=max(ctl_status.count - 1, 0))
            if msg is not None:
                cv = _values(msg)
                out["controller_tick_us"] = {
                    "p50": float(cv["compute_us_p50"]),
                    "p99": float(cv["compute_us_p99"]),
                }
                out["controller_callback_us"] = {
                    "p50": float(cv["tick_time_us_p50"]),
                    "p99": float(cv["tick_time_us_p99"]),
                }
                out["controller_callback_cpu_us"] = {
                    "p50": float(cv["tick_cpu_us_p50"]),
                    "p99": float(cv["tick_cpu_us_p99"]),
                }
                out["controller_status"] = {
                    k: cv[k]
                    for k in ("watchdog", "ticks", "fallbacks", "limit_hits", "max_torque_ratio")
                }

        # round trip, observed from this process (raw subscriptions: no deserialisation cost)
        state_t: dict[int, float] = {}
        answer_t: dict[int, float] = {}
        lock = threading.Lock()

        def on_state(raw: bytes) -> None:
            t = time.perf_counter()
            with lock:
                state_t.setdefault(parse_state_stamp(raw), t)

        def on_answer(raw: bytes) -> None:
            t = time.perf_counter()
            tag = parse_command_tag(raw)
            if tag is not None:
                with lock:
                    answer_t.setdefault(tag, t)

        qos = command_qos(10)
        node = client.node
        s1 = node.create_subscription(JointState, "/joint_states", on_state, qos, raw=True)
        s2 = node.create_subscription(
            Float64MultiArray, "/effort_controller/commands", on_answer, qos, raw=True
        )
        time.sleep(0.5 + rtt_duration)  # discovery of the two readers, then the window
        node.destroy_subscription(s1)
        node.destroy_subscription(s2)
        with lock:
            rtt = [answer_t[k] - state_t[k] for k in state_t if k in answer_t]
        rtt_ms = np.array(rtt) * 1e3
        out["roundtrip_ms"] = {
            "p50": _pct(rtt_ms, 50),
            "p99": _pct(rtt_ms, 99),
            "samples": len(rtt_ms),
        }
        out["loadavg"] = {"start": load0[0], "end": os.getloadavg()[0]}
        stop.set()
        if twister is not None:
            twister.join(2.0)
    return out


def isolated_compute(n_ticks: int = 5000, seed: int = 0) -> dict:
    """The controller node's own tick, in this process, without DDS or a simulator.

    The real node class is fed serialised joint states (a random walk around Q_HOME) through its
    raw callback, with a fresh desired twist (active mode) and with none (hold mode); its
    publishers are replaced by no-ops. Returns the compute time p50/p99 [us] of each mode.
    """
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.context import Context
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from emp_core.robot.fr3 import BASE_FRAME, JOINT_NAMES, Q_HOME
    from emp_ros.controller_node import make_controller_node_class

    class _Null:
        def publish(self, msg) -> None:
            pass

    rng = np.random.default_rng(seed)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    out = {}
    try:
        for mode in ("active", "hold"):
            node = make_controller_node_class()(context=ctx)
            node._cmd_pub = node._pose_pub = node._ee_twist_pub = node._status_pub = _Null()
            js = JointState()
            js.name = list(JOINT_NAMES)
            q = Q_HOME.copy()
            tw = TwistStamped()
            tw.header.frame_id = BASE_FRAME
            tw.twist.linear.x = 0.05
            for k in range(n_ticks):
                dq = rng.normal(scale=0.05, size=7)
                q = q + 1e-3 * dq
                js.header.stamp.sec, js.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
                js.position, js.velocity, js.effort = q.tolist(), dq.tolist(), [0.0] * 7
                raw = serialize_message(js)
                if mode == "active":
                    node._on_twist(tw)
                node._on_joint_state_raw(raw)
            v = node.status_values()
            assert v["watchdog"] == ("active" if mode == "active" else "waiting"), v["watchdog"]
            out[mode] = {"p50": float(v["compute_us_p50"]), "p99": float(v["compute_us_p99"])}
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="rate window per phase [wall s]")
    ap.add_argument("--warmup", type=float, default=2.0, help="[wall s] before the rate window")
    ap.add_argument("--rtt-duration", type=float, default=3.0, help="round-trip window [wall s]")
    ap.add_argument(
        "--twist-hz", type=float, default=200.0, help="zero desired twist rate [Hz wall], 0: none"
    )
    ap.add_argument("--out", default="benchmarks/results/control_loop.json")
    args = ap.parse_args(argv)
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")

    iso = isolated_compute()
    ref = run_phase("echo", args.duration, args.warmup, args.rtt_duration, 0.0)
    ctl = run_phase("controller", args.duration, args.warmup, args.rtt_duration, args.twist_hz)
    result = {
        "lockstep_hz": ctl["lockstep_hz"],
        "controller_tick_us": ctl.get("controller_tick_us"),
        "controller_callback_us": ctl.get("controller_callback_us"),
        "controller_callback_cpu_us": ctl.get("controller_callback_cpu_us"),
        "controller_tick_isolated_us": iso,
        "roundtrip_ms": {"p50": ctl["roundtrip_ms"]["p50"], "p99": ctl["roundtrip_ms"]["p99"]},
        "target_lockstep_hz": 900.0,
        "reference": {
            "peer": "zero-torque echo (emp_ros/testing.py)",
            "lockstep_hz": ref["lockstep_hz"],
            "roundtrip_ms": {"p50": ref["roundtrip_ms"]["p50"], "p99": ref["roundtrip_ms"]["p99"]},
            "controller_over_echo_rate": ctl["lockstep_hz"] / ref["lockstep_hz"],
        },
        "phases": {"echo": ref, "controller": ctl},
        "settings": vars(args),
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "node": platform.node(),
        },
    }
    nan = {"p50": float("nan"), "p99": float("nan")}
    tick = result["controller_tick_us"] or nan
    cb = result["controller_callback_us"] or nan
    cpu = result["controller_callback_cpu_us"] or nan
    rows = [
        ("lockstep rate, sim + controller [Hz]", f"{ctl['lockstep_hz']:.0f}", "target >= 900"),
        (
            "lockstep rate, sim + zero-torque echo [Hz]",
            f"{ref['lockstep_hz']:.0f}",
            f"controller/echo = {result['reference']['controller_over_echo_rate']:.2f}",
        ),
        (
            "controller compute per tick, in the loop [us] p50 / p99",
            f"{tick['p50']:.0f} / {tick['p99']:.0f}",
            "target p50 < 100",
        ),
        (
            "controller compute per tick, isolated [us] p50 / p99",
            f"{iso['active']['p50']:.0f} / {iso['active']['p99']:.0f}",
            f"hold mode: {iso['hold']['p50']:.0f} / {iso['hold']['p99']:.0f}",
        ),
        (
            "controller callback incl. publish [us] p50 / p99",
            f"{cb['p50']:.0f} / {cb['p99']:.0f}",
            f"CPU: {cpu['p50']:.0f} / {cpu['p99']:.0f}",
        ),
        (
            "round trip state -> torque [ms] p50 / p99",
            f"{ctl['roundtrip_ms']['p50']:.2f} / {ctl['roundtrip_ms']['p99']:.2f}",
            f"echo: {ref['roundtrip_ms']['p50']:.2f} / {ref['roundtrip_ms']['p99']:.2f}",
        ),
        (
            "load average (1 min) start / end",
            f"{ctl['loadavg']['start']:.2f} / {ctl['loadavg']['end']:.2f}",
            f"{os.cpu_count()} cpus",
        ),
    ]
    w = max(len(r[0]) for r in rows)
    print(f"{'metric':<{w}}  {'value':>16}  note")
    for name, value, note in rows:
        print(f"{name:<{w}}  {value:>16}  {note}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
