"""Policy-node timing benchmark: does re-morphing at 30 Hz stall the 200 Hz twist stream?

Run from the repository root: ``python -m benchmarks.policy_timing [--duration 20]``; prints a
table and writes ``benchmarks/results/policy_timing.json`` (``--out`` to change)::

    {"moving": {"observer": {...}, "node": {...}, "adaptations_per_s": ..}, "static": {...},
     "moving_over_static": {...}, "cpu_cores": {...}, "loadavg": {...}, ...}

The graph is the end-to-end test's (``tests/test_end_to_end.py``): ``sim.sim_node`` (lockstep,
1 kHz physics paced at real time, control every 2nd step, ``/clock`` at the policy's control
rate), ``emp_ros.controller_node`` and ``emp_ros.policy_node`` (``use_sim_time``, default
control rate 200 Hz), started with ``emp-launch`` (:func:`emp_ros.testing.launch_graph`) on a
fresh ``ROS_DOMAIN_ID``, on a task
learned from the built-in book-placing demonstration (``--demo`` for another). This process
streams the target object's pose at 30 Hz (wall clock) and alternates two conditions in
blocks of ``--block`` seconds until each had ``--duration`` seconds (the first
``--settle`` seconds of a block are not counted):

* **moving** -- the object circles (3 cm radius, +-10 deg about z, 4 s period): every pose
  differs, so the node re-morphs at up to 30 Hz (the issue's situation);
* **static** -- the same stream holding one pose: nothing is adapted, only the control timer
  and the input callbacks run. The reference for this noisy 2-core machine: the
  moving/static ratios compare the two under the same load, in the same run;
* **flood** (with ``--flood-hz F``, e.g. 1000) -- the static stream plus a second stream of
  the same pose on the same topic at F Hz (a misconfigured tracker, a bag played too fast):
  the flood/static ratios of the real-time factor and the twist gaps say whether an input
  flood reaches the control path (the policy node reads pose topics at ``input_rate_hz``,
  newest wins).
  Generating 1000 messages per second costs this process ~0.1 core, which on 2 cores slows
  the lockstep loop by itself; so with ``--flood-hz`` the other conditions carry the same
  generator too, publishing on a topic nobody subscribes to (``/benchmark/decoy/pose``):
  the ratio isolates what RECEIVING the flood costs the graph.

What is measured per condition
------------------------------
* ``observer`` -- this process subscribes to ``/emp/desired_twist`` (raw, no deserialising):
  the twists' header stamps (simulated time: what the controller sees; the policy's timer
  runs on that clock) -- gaps p50 / p99 / max [ms] and the number of gaps > 2 control periods
  (10 ms) -- and their arrival times here (wall clock; they include this process's own
  scheduling delays, see its run-queue wait).
* ``node`` -- from ``/emp/status`` of the policy node: gaps between its control ticks on the
  timer's clock (``control_gap_ms_p50`` / ``_p99`` / ``_max_recent`` over its last 1000
  ticks, read at the end of each block, worst block; ``control_gaps_over_2_periods`` counted
  over the blocks); ``max_control_gap_ms_lifetime`` is the wall-clock maximum since start.
* ``adaptations_per_s`` -- successful adaptations (``policy_version``) per wall second;
  ``poses_per_s`` -- object poses streamed per second; ``coalesced_per_s`` -- poses the node
  dropped for a newer one (a burst: on a loaded machine this process's 30 Hz stream arrives
  bunched).
* ``cpu_cores`` -- cores used by each process of the graph (``/proc``; ``adapt_worker`` is the
  policy node's adaptation process) and by the rest of the machine (``others``);
  ``cpu_s_per_sim_s`` -- the same CPU seconds per simulated second (= cores at RTF 1; on a
  loaded machine the lockstep graph runs slower than real time and ``cpu_cores`` falls with
  it, this does not).
* ``cpu_relative_to_sim`` -- the controller's, the policy's and its worker's
  ``cpu_s_per_sim_s`` over the simulator's in the same condition. The simulator does the
  same work per simulated second in every run (1 kHz PyBullet steps, joint states, /clock),
  so it measures this VM's speed in the same seconds: the VM's speed drifts by 30-50 %
  between minutes (the simulator's own figure went 0.32 -> 0.48 between two quiet runs of
  the same code), which moves every absolute figure with it; these ratios do not move
  (controller / simulator 0.66-0.69 over the same runs). Comparing two versions of a node
  by this ratio holds only while the simulator's code is the same in both.
* ``run_queue_wait_ms_per_s`` -- per process, the time its threads were runnable but waiting
  for a CPU (``/proc/<pid>/task/*/schedstat``), per wall second; ``policy_main``: the
  policy node's spinning thread alone.
* ``rtf`` -- simulated seconds per wall second (twist stamps over their arrival times).

``--policy-param NAME=VALUE`` passes parameters to the policy node (``control_priority=0``:
the node without real-time scheduling); ``--policy-module`` runs another module as the
policy node (a copy of an older version, to compare); ``--sim-param NAME=VALUE`` passes
parameters to the simulator (``clock_hz=1000.0``: ``/clock`` with every state instead of at
the policy's control rate, the graph's default).

The machine is shared (2 cores): the load average at start and end is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import struct
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

__all__ = ["main", "run"]

# The node harness lives with the tests (the end-to-end test uses the same pieces).
from emp_ros.testing import (  # noqa: E402
    PoseStreamer,
    TestClient,
    closed_loop_graph,
    launch_graph,
    stop_launched,
    unique_domain_id,
    wait_until,
)

OBJECT_TOPIC = "/objects/target/pose"
DECOY_TOPIC = "/benchmark/decoy/pose"  # the flood generator's topic outside the flood condition
RADIUS_M, YAW_RAD, MOTION_PERIOD_S = 0.03, np.deg2rad(10.0), 4.0


def _graph(
    task_file: Path, policy_params: dict, policy_module: str, sim_params: dict | None = None
) -> dict:
    # /clock at the policy's control rate, as the closed-loop graphs publish it (its ticks
    # fall on /clock messages; --sim-param clock_hz=1000.0 for one message per state)
    clock_hz = float(policy_params.get("control_rate_hz", 200.0))
    return closed_loop_graph(
        "policy timing benchmark: sim + controller + policy",
        task_file,
        sim={
            "lockstep_max_rtf": 1.0,
            "control_decimation": 2,
            "clock_hz": clock_hz,
            **(sim_params or {}),
        },
        controller={"publish_divider": 2, "control_period": 0.002},
        policy={"assume_nominal_objects": False, **policy_params},
        policy_module=policy_module,
    )


def _circling(nominal: np.ndarray):
    """Monotonic time [s] -> object pose (7,): a circle in x/y and a yaw swing around ``nominal``."""
    from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec

    t0 = time.monotonic()

    def motion(t: float) -> np.ndarray:
        a = 2.0 * np.pi * (t - t0) / MOTION_PERIOD_S
        p = nominal.copy()
        p[:3] += RADIUS_M * np.array([np.sin(a), np.cos(a) - 1.0, 0.0])
        p[3:] = quat_multiply(quaternion_from_rotvec([0.0, 0.0, YAW_RAD * np.sin(a)]), nominal[3:])
        return p

    return motion


# ----------------------------------------------------------------------------- processes
def _children(root: int) -> dict[int, int]:
    """pid -> parent pid of every live process (for walking the launcher's tree)."""
    out = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    out[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    return out


def _graph_processes(launcher_pid: int) -> dict[str, int]:
    """Role -> pid of the launcher's node processes and the policy's adaptation worker."""
    parents = _children(launcher_pid)
    tree, frontier = set(), {launcher_pid}
    while frontier:
        tree |= frontier
        frontier = {p for p, pp in parents.items() if pp in frontier} - tree
    roles = {"launcher": launcher_pid}
    for pid in sorted(tree - {launcher_pid}):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        text = b" ".join(cmd).decode(errors="replace")
        if "multiprocessing" in text and "spawn" in text:
            roles["adapt_worker"] = pid
        elif "-m" in [c.decode(errors="replace") for c in cmd]:
            module = cmd[cmd.index(b"-m") + 1].decode()
            roles[module.rsplit(".", 1)[-1].replace("_node", "")] = pid
    return roles


def _cpu_ticks(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])
    except (OSError, IndexError, ValueError):
        return 0


def _run_delay_ns(pid: int, main_thread_only: bool = False) -> int:
    """Time [ns] the threads of ``pid`` spent runnable but waiting for a CPU (schedstat)."""
    total = 0
    try:
        tids = [str(pid)] if main_thread_only else os.listdir(f"/proc/{pid}/task")
    except OSError:
        return 0
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                total += int(f.read().split()[1])
        except (OSError, IndexError, ValueError):
            pass
    return total


def _machine_busy_ticks() -> int:
    with open("/proc/stat") as f:
        vals = [int(v) for v in f.readline().split()[1:]]
    return sum(vals[:8]) - vals[3] - vals[4]


class _CpuWindow:
    """CPU cores used per role (and by everything else) between :meth:`start` and :meth:`stop`."""

    def __init__(self, roles: dict[str, int]) -> None:
        self.roles = {**roles, "benchmark": os.getpid()}
        self.totals = {r: 0.0 for r in self.roles} | {"others": 0.0}
        self.waits = {r: 0.0 for r in self.roles} | {"policy_main": 0.0}
        self.wall = 0.0

    def start(self) -> None:
        self._t0 = time.monotonic()
        self._ticks0 = {r: _cpu_ticks(p) for r, p in self.roles.items()}
        self._wait0 = {r: _run_delay_ns(p) for r, p in self.roles.items()}
        self._main0 = _run_delay_ns(self.roles.get("policy", -1), main_thread_only=True)
        self._busy0 = _machine_busy_ticks()

    def stop(self) -> None:
        hz = os.sysconf("SC_CLK_TCK")
        ours = 0.0
        for r, p in self.roles.items():
            d = (_cpu_ticks(p) - self._ticks0[r]) / hz
            self.totals[r] += d
            ours += d
            self.waits[r] += (_run_delay_ns(p) - self._wait0[r]) * 1e-9
        main = _run_delay_ns(self.roles.get("policy", -1), main_thread_only=True)
        self.waits["policy_main"] += (main - self._main0) * 1e-9
        self.totals["others"] += max((_machine_busy_ticks() - self._busy0) / hz - ours, 0.0)
        self.wall += time.monotonic() - self._t0

    def cores(self) -> dict[str, float]:
        return {r: v / max(self.wall, 1e-9) for r, v in self.totals.items()}

    def run_queue_wait(self) -> dict[str, float]:
        """Per role: [ms] per wall second its threads were runnable but not running."""
        return {r: 1e3 * v / max(self.wall, 1e-9) for r, v in self.waits.items()}


# ----------------------------------------------------------------------------- statistics
def _status_values(msg) -> dict[str, str] | None:
    for st in msg.status:
        if st.name == "emp_policy":
            return {kv.key: kv.value for kv in st.values}
    return None


def _float(text: str | None) -> float:
    """A status value as a float; NaN when absent or empty (a node without that key)."""
    try:
        return float(text) if text else float("nan")
    except ValueError:
        return float("nan")


def _gap_stats(gaps_s: np.ndarray, period_s: float) -> dict:
    ms = np.asarray(gaps_s) * 1e3
    if ms.size == 0:
        return {"n": 0}
    return {
        "n": int(ms.size),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "over_2_periods": int(np.sum(ms > 2e3 * period_s)),
    }


def run(args: argparse.Namespace) -> dict:
    """Launch the graph, alternate the conditions, return the measured numbers."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped

    from emp_core.tasks.learning import learn_task, load_any_demo
    from emp_core.tasks.taskfile import save_task_file
    from emp_ros.common import command_qos

    policy_params, sim_params = {}, {}
    for kv in args.policy_param:
        k, v = kv.split("=", 1)
        policy_params[k] = yaml.safe_load(v)
    for kv in args.sim_param:
        k, v = kv.split("=", 1)
        sim_params[k] = yaml.safe_load(v)
    period = 1.0 / float(policy_params.get("control_rate_hz", 200.0))
    tmp = Path(tempfile.mkdtemp(prefix="policy_timing_"))
    seg = learn_task(load_any_demo(args.demo), end_object="target")
    task_file = save_task_file(tmp / "task.npz", seg)
    nominal = np.array(seg.task.nominal_object_poses["target"], dtype=float)
    graph = tmp / "graph.yaml"
    graph_dict = _graph(task_file, policy_params, args.policy_module, sim_params)
    graph.write_text(yaml.safe_dump(graph_dict))
    dom = unique_domain_id()
    log = tmp / "launch.log"
    proc = launch_graph(graph, dom, log)

    def tail() -> str:
        return f"{log}:\n" + log.read_text(errors="replace")[-3000:]

    arrivals: list[tuple[float, bytes]] = []
    recording = threading.Event()

    def on_twist(raw: bytes) -> None:
        if recording.is_set():
            arrivals.append((time.perf_counter(), raw[4:12]))

    streamer = None
    conditions = ("static", "moving", "flood") if args.flood_hz > 0 else ("static", "moving")
    out: dict = {
        "domain_id": dom,
        "policy_params": policy_params,
        "sim_params": sim_params,
        # every node's parameters as launched (the simulator's clock_hz among them)
        "graph_parameters": {n["name"]: n["parameters"][0] for n in graph_dict["nodes"]},
        "loadavg": {},
    }
    try:
        with TestClient(dom, name="policy_timing", use_sim_time=True) as client:
            status = client.subscribe("/emp/status", DiagnosticArray, maxlen=5000)
            client.node.create_subscription(
                TwistStamped, "/emp/desired_twist", on_twist, command_qos(100), raw=True
            )
            if not client.wait_for_subscriber(OBJECT_TOPIC, timeout=90.0):
                raise RuntimeError(f"policy node did not come up:\n{tail()}")
            streamer = PoseStreamer(client, OBJECT_TOPIC, nominal)

            def policy_status() -> dict[str, str] | None:
                for msg in reversed(status.snapshot()):
                    v = _status_values(msg)
                    if v is not None:
                        return v
                return None

            def first_adapted() -> bool:
                v = policy_status()
                return v is not None and int(v["policy_version"]) >= 1

            if not wait_until(first_adapted, timeout=90.0, period=0.1):
                raise RuntimeError(f"no first adaptation:\n{tail()}")
            time.sleep(args.warmup)
            roles = _graph_processes(proc.pid)
            out["processes"] = sorted(roles)
            out["loadavg"]["start"] = os.getloadavg()[0]
            per = {
                c: {
                    "twists": [],
                    "status": [],
                    "wall": 0.0,
                    "poses": 0,
                    "adaptations": 0,
                    "coalesced": 0,
                    "node_over": 0,
                    "cpu": _CpuWindow(roles),
                }
                for c in conditions
            }
            n_blocks = max(1, int(np.ceil(args.duration / (args.block - args.settle))))
            for _ in range(n_blocks):
                for cond in conditions:
                    acc = per[cond]
                    streamer.motion = None if cond != "moving" else _circling(nominal)
                    if cond != "moving":
                        streamer.pose = nominal.copy()
                    flood = (
                        PoseStreamer(
                            client,
                            OBJECT_TOPIC if cond == "flood" else DECOY_TOPIC,
                            nominal,
                            rate_hz=args.flood_hz,
                        )
                        if args.flood_hz > 0
                        else None
                    )
                    flood_sent0 = 0
                    time.sleep(args.settle)
                    s0 = policy_status()
                    sent0 = streamer.sent
                    del arrivals[:]
                    acc["cpu"].start()
                    t0 = time.monotonic()
                    recording.set()
                    time.sleep(args.block - args.settle)
                    recording.clear()
                    t1 = time.monotonic()
                    acc["cpu"].stop()
                    if flood is not None:
                        if cond == "flood":
                            acc["poses"] += flood.sent - flood_sent0
                        flood.stop()
                    # the newest status (5 Hz) lags by up to 0.2 s: wait for one more
                    n_st = status.count
                    status.wait_for_count(n_st + 1, timeout=2.0)
                    s1 = policy_status()
                    acc["wall"] += t1 - t0
                    acc["poses"] += streamer.sent - sent0
                    acc["adaptations"] += int(s1["policy_version"]) - int(s0["policy_version"])
                    acc["coalesced"] += int(s1["coalesced"]) - int(s0["coalesced"])
                    key = "control_gaps_over_2_periods"
                    if key in s0 and key in s1 and acc["node_over"] is not None:
                        acc["node_over"] += int(s1[key]) - int(s0[key])
                    else:  # a node without that key (an older version)
                        acc["node_over"] = None
                    acc["status"].append(s1)
                    acc["twists"].append(list(arrivals))
                    if proc.poll() is not None:
                        raise RuntimeError(f"the graph exited:\n{tail()}")
            out["loadavg"]["end"] = os.getloadavg()[0]
            for cond, acc in per.items():
                wall_gaps, sim_gaps, sim_span = [], [], 0.0
                for block in acc["twists"]:
                    if len(block) < 2:
                        continue
                    t = np.array([a for a, _ in block])
                    stamps = np.array(
                        [sec + 1e-9 * ns for sec, ns in (struct.unpack("<iI", b) for _, b in block)]
                    )
                    wall_gaps.append(np.diff(t))
                    sim_gaps.append(np.diff(stamps))
                    sim_span += stamps[-1] - stamps[0]
                wg = np.concatenate(wall_gaps) if wall_gaps else np.array([])
                sg = np.concatenate(sim_gaps) if sim_gaps else np.array([])
                node = {
                    k: max(_float(s.get(f"control_gap_ms_{k}")) for s in acc["status"])
                    for k in ("p50", "p99", "max_recent")
                }
                node["over_2_periods"] = acc["node_over"]
                node["control_scheduling"] = acc["status"][-1].get("control_scheduling", "")
                node["adaptation_scheduling"] = acc["status"][-1].get("adaptation_scheduling", "")
                node["max_control_gap_ms_lifetime"] = float(acc["status"][-1]["max_control_gap_ms"])
                node["adaptation_latency_ms_max"] = float(
                    acc["status"][-1]["max_adaptation_latency_ms"]
                )
                out[cond] = {
                    "wall_s": acc["wall"],
                    "observer": {
                        "wall": _gap_stats(wg, period),
                        "sim": _gap_stats(sg, period),
                    },
                    "node": node,
                    "adaptations_per_s": acc["adaptations"] / acc["wall"],
                    "coalesced_per_s": acc["coalesced"] / acc["wall"],
                    "poses_per_s": acc["poses"] / acc["wall"],
                    "rtf": sim_span / max(float(wg.sum()), 1e-9),
                    "cpu_cores": acc["cpu"].cores(),
                    # CPU seconds per simulated second: the lockstep graph's work per unit of
                    # simulated time, = cpu_cores at RTF 1 (robust to a loaded machine's
                    # slower lockstep, which lowers cpu_cores with the RTF)
                    "cpu_s_per_sim_s": {
                        r: c * float(wg.sum()) / max(sim_span, 1e-9)
                        for r, c in acc["cpu"].cores().items()
                    },
                    "run_queue_wait_ms_per_s": acc["cpu"].run_queue_wait(),
                }
                per_sim = out[cond]["cpu_s_per_sim_s"]
                # the same-run yardstick of this VM's speed (module docstring)
                out[cond]["cpu_relative_to_sim"] = {
                    r: c / per_sim["sim"]
                    for r, c in per_sim.items()
                    if r in ("controller", "policy", "adapt_worker") and per_sim.get("sim", 0) > 0
                }
            streamer.stop()
    finally:
        if streamer is not None:
            streamer.stop()
        stop_launched(proc)
    out["launcher_returncode"] = proc.returncode
    if proc.returncode == 0:
        shutil.rmtree(tmp, ignore_errors=True)  # else kept: task, graph and launch.log
    else:
        out["launch_log"] = str(log)
    out["period_ms"] = period * 1e3
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=20.0, help="[wall s] per condition")
    ap.add_argument("--block", type=float, default=5.5, help="[wall s] per block (one condition)")
    ap.add_argument("--settle", type=float, default=0.5, help="[wall s] not counted per block")
    ap.add_argument("--warmup", type=float, default=3.0, help="[wall s] after the first adaptation")
    ap.add_argument("--demo", default="builtin:book_placing", help="demo file or builtin:<kind>")
    ap.add_argument(
        "--policy-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="extra policy node parameter (YAML value), repeatable",
    )
    ap.add_argument(
        "--sim-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="extra simulator parameter (YAML value), repeatable",
    )
    ap.add_argument(
        "--policy-module", default="emp_ros.policy_node", help="module run as the policy node"
    )
    ap.add_argument(
        "--flood-hz",
        type=float,
        default=0.0,
        help="add a 'flood' condition: a second stream on the object topic at this rate [Hz]",
    )
    ap.add_argument("--out", default="benchmarks/results/policy_timing.json")
    args = ap.parse_args(argv)
    if args.block <= args.settle:
        ap.error("--block must be longer than --settle")
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
    res = run(args)
    res["settings"] = vars(args)
    res["machine"] = {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "node": platform.node(),
    }
    mv, st = res["moving"], res["static"]
    res["moving_over_static"] = {
        "observer_wall_p99": mv["observer"]["wall"]["p99_ms"] / st["observer"]["wall"]["p99_ms"],
        "observer_sim_p99": mv["observer"]["sim"]["p99_ms"] / st["observer"]["sim"]["p99_ms"],
        "node_p99": mv["node"]["p99"] / st["node"]["p99"],
    }
    if "flood" in res:
        fl = res["flood"]
        res["flood_over_static"] = {
            "rtf": fl["rtf"] / st["rtf"],
            "observer_sim_p99": fl["observer"]["sim"]["p99_ms"] / st["observer"]["sim"]["p99_ms"],
            "observer_sim_max": fl["observer"]["sim"]["max_ms"] / st["observer"]["sim"]["max_ms"],
            "observer_wall_p99": fl["observer"]["wall"]["p99_ms"]
            / st["observer"]["wall"]["p99_ms"],
            "policy_cores": fl["cpu_cores"].get("policy", float("nan"))
            / max(st["cpu_cores"].get("policy", float("nan")), 1e-9),
        }

    def gaps(g: dict) -> str:
        return f"{g['p50_ms']:.2f} / {g['p99_ms']:.2f} / {g['max_ms']:.1f} ({g['over_2_periods']})"

    def node(n: dict) -> str:
        over = "-" if n["over_2_periods"] is None else n["over_2_periods"]
        return f"{n['p50']:.2f} / {n['p99']:.2f} / {n['max_recent']:.1f} ({over})"

    def cpu(c: dict, digits: int = 2) -> str:
        short = {
            "sim": "sim",
            "controller": "ctrl",
            "policy": "policy",
            "policy_main": "(main thread)",
            "adapt_worker": "worker",
            "benchmark": "bench",
            "others": "others",
        }
        return " ".join(f"{v} {c[k]:.{digits}f}" for k, v in short.items() if k in c)

    rows = [
        ("twist arrival gaps, observer, wall [ms] p50/p99/max (> 2 periods)", gaps),
        ("twist stamp gaps (sim time) [ms] p50/p99/max (> 2 periods)", gaps),
        ("control tick gaps, /emp/status (sim time) [ms] p50/p99/max (> 2 p.)", node),
        ("adaptations / s (object poses sent / s; coalesced / s)", None),
        ("real-time factor (sim s / wall s)", None),
        ("CPU cores", cpu),
        ("CPU s per simulated s", cpu),
        ("run-queue wait [ms/s]", cpu),
        ("CPU relative to the simulator's (same run)", cpu),
    ]
    w = max(len(r[0]) for r in rows)
    conds = [mv, st] + ([res["flood"]] if "flood" in res else [])
    heads = ["moving (re-morphing)", "static (reference)"] + (
        [f"flood ({args.flood_hz:g} Hz)"] if "flood" in res else []
    )
    print(f"{'metric':<{w}}  " + "  ".join(f"{h:>36}" for h in heads))
    for (name, fmt), key in zip(
        rows,
        ("wall", "sim", "node", "adapt", "rtf", "cpu", "cpu_sim", "wait", "rel"),
        strict=True,
    ):
        vals = []
        for c in conds:
            if key in ("wall", "sim"):
                vals.append(fmt(c["observer"][key]))
            elif key == "node":
                vals.append(fmt(c["node"]))
            elif key == "adapt":
                vals.append(
                    f"{c['adaptations_per_s']:.1f} ({c['poses_per_s']:.1f}; "
                    f"{c['coalesced_per_s']:.1f})"
                )
            elif key == "rtf":
                vals.append(f"{c['rtf']:.3f}")
            elif key == "cpu":
                vals.append(fmt(c["cpu_cores"]))
            elif key == "cpu_sim":
                vals.append(fmt(c["cpu_s_per_sim_s"]))
            elif key == "rel":
                vals.append(fmt(c.get("cpu_relative_to_sim", {})))
            else:
                vals.append(fmt(c["run_queue_wait_ms_per_s"], digits=0))
        if key in ("cpu", "cpu_sim", "wait", "rel"):
            for label, v in zip(("moving", "static", "flood"), vals, strict=False):
                print(f"{name if label == 'moving' else '':<{w}}  {label}: {v}")
        else:
            print(f"{name:<{w}}  " + "  ".join(f"{v:>36}" for v in vals))
    la = res["loadavg"]
    print(
        f"policy node: {mv['node']['control_scheduling'] or '?'}, worker "
        f"{mv['node']['adaptation_scheduling'] or '?'}; "
        f"period {res['period_ms']:.1f} ms; {mv['wall_s']:.0f} s per condition; load average "
        f"(1 min) {la['start']:.2f} -> {la['end']:.2f} on {os.cpu_count()} cpus; moving/static "
        f"p99: observer wall {res['moving_over_static']['observer_wall_p99']:.2f}, node "
        f"{res['moving_over_static']['node_p99']:.2f}"
    )
    if "flood_over_static" in res:
        r = res["flood_over_static"]
        print(
            f"flood/static: RTF {r['rtf']:.3f}, twist stamp gap p99 {r['observer_sim_p99']:.2f} "
            f"/ max {r['observer_sim_max']:.2f}, arrival gap p99 {r['observer_wall_p99']:.2f}, "
            f"policy node CPU {r['policy_cores']:.2f}"
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")
    return 0 if res["launcher_returncode"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
