"""More than one host (issue 14): the closed loop with its nodes on two emulated machines.

Two network namespaces joined by a veth pair act as two computers (``tests/netns.py``):

* host A, the "robot PC": the simulator and the impedance controller, plus a probe that
  streams the target's pose (the camera side) and judges the run;
* host B, the "policy PC": the EMP policy node, plus a probe that sends pings.

Every process there uses DDS over UDP only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: no
shared-memory transport at all, so nothing can bypass the link through ``/dev/shm``, which the
namespaces share), and the link blocks multicast (``igmp_max_memberships = 0`` in both
namespaces), so the nodes find each other through ``ROS_STATIC_PEERS`` (unicast discovery
announcements to the listed addresses) and nothing else. The run is judged as the
single-host end-to-end test judges it (``tests/test_end_to_end.py``: the simulator's
ground-truth TCP reaches the keypose to 5 mm / 3 deg, the twist stream never stalls, no
adaptation fails, the nodes exit cleanly), the twist latency across the link is measured,
and the veth counters and the processes' memory maps show that the traffic went over UDP
through the link.

The probes are this file run as a program (``python -m test_multi_host probe-a|ping-tx|ping-rx``
with ``tests/`` on ``PYTHONPATH``); ``docs/multi_host.md`` says how to run the nodes on real
machines and what was measured here.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

import netns  # noqa: E402

from emp_ros.testing import REPO_ROOT, NodeProcess, unique_domain_id, wait_until  # noqa: E402

pytestmark = pytest.mark.ros  # starts node processes (in network namespaces)

# the single-host end-to-end test's tolerances (tests/test_end_to_end.py)
POS_TOL = 5e-3
ANG_TOL = np.deg2rad(3.0)
PING_TOPIC = "/multi_host/ping"
TWIST_PERIOD_S = 1.0 / 200.0  # the policy's control rate


# ------------------------------------------------------------------------------ harness
@pytest.fixture
def no_multicast_hosts():
    reason = netns.unavailable_reason()
    if reason is not None:
        pytest.skip(f"multi-host test needs network namespaces: {reason}")
    with netns.HostPair(tag="n", multicast=False) as hosts:
        yield hosts


def dds_env(hosts: netns.HostPair, static_peers: bool = True) -> dict[str, str]:
    """DDS settings of every process on the emulated hosts: UDP only, discovery by peers."""
    env = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    if static_peers:
        env["ROS_STATIC_PEERS"] = hosts.static_peers()  # the same list on every host
    return env


def host_node(
    hosts: netns.HostPair,
    host: int,
    module: str,
    dom: int,
    log_dir: Path,
    *,
    static_peers: bool = True,
    **kwargs,
) -> NodeProcess:
    """A :class:`NodeProcess` run inside host ``host`` (``ip netns exec``) with :func:`dds_env`."""
    name = kwargs.pop("log_name", module.rsplit(".", 1)[-1])
    env = {**dds_env(hosts, static_peers), **kwargs.pop("env", {})}
    proc = NodeProcess(module, domain_id=dom, env=env, log_path=log_dir / f"{name}.log", **kwargs)
    proc.cmd = hosts.exec_prefix(host) + proc.cmd
    if not static_peers:
        proc.env.pop("ROS_STATIC_PEERS", None)
    # a Fast DDS profile from the caller's environment would change transports / discovery
    for key in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
                "RMW_FASTRTPS_USE_QOS_FROM_XML", "ROS_LOCALHOST_ONLY"):  # fmt: skip
        proc.env.pop(key, None)
    return proc


def shm_mappings(pid: int) -> list[str]:
    """Fast DDS shared-memory segments (``/dev/shm/fastrtps_*``) mapped by process ``pid``."""
    try:
        lines = Path(f"/proc/{pid}/maps").read_text().splitlines()
    except (FileNotFoundError, ProcessLookupError):
        return []
    return sorted({ln.split()[-1] for ln in lines if "/dev/shm/fastrtps_" in ln})


def _stop_all(procs) -> None:
    for p in reversed(procs):
        p.stop()


# ------------------------------------------------------------------------------ discovery
def test_discovery_across_the_link_and_its_latency(tmp_path):
    """Which discovery works across the link: multicast (a plain LAN), and, where multicast
    is blocked, ROS_STATIC_PEERS (with the default SUBNET range, and with LOCALHOST) --
    without peers nothing is found at all. On the static-peers
    link, the one-way latency of a TwistStamped at 200 Hz from B to a receiver on A (across the
    link) and to one on B (same host, also UDP), without the closed loop's load."""
    reason = netns.unavailable_reason()
    if reason is not None:
        pytest.skip(f"multi-host test needs network namespaces: {reason}")
    cases = {  # name: (multicast on the link, static peers, ROS_AUTOMATIC_DISCOVERY_RANGE)
        "multicast_lan": (True, False, "SUBNET"),
        "no_multicast_static_peers": (False, True, "SUBNET"),
        # the rmw's own recipe for "no multicast at all": unicast to localhost and the peers,
        # Fast DDS told to try 32 participants per address (SHM + UDPv4 transports of its own)
        "no_multicast_localhost_static_peers": (False, True, "LOCALHOST"),
        "no_multicast_no_peers": (False, False, "SUBNET"),
    }
    pairs, procs, listeners, pings = [], [], {}, []
    stop = tmp_path / "stop_pings"
    ping_cfg = tmp_path / "ping.json"
    ping_cfg.write_text(json.dumps({"stop": str(stop), "use_sim_time": False}))
    probe_env = {"PYTHONPATH": f"{REPO_ROOT / 'tests'}:{REPO_ROOT}"}
    try:
        for i, (name, (multicast, peers, scope)) in enumerate(cases.items()):
            hosts = netns.HostPair(tag=f"d{i}", multicast=multicast).create()
            pairs.append(hosts)
            dom = unique_domain_id()
            log_dir = tmp_path / name
            log_dir.mkdir()
            env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": scope}
            talker = host_node(hosts, 0, "tests.nodes.talker", dom, log_dir, env=env,
                               static_peers=peers, params={"rate_hz": 20.0})  # fmt: skip
            listener = host_node(hosts, 1, "tests.nodes.listener", dom, log_dir, env=env,
                                 static_peers=peers)  # fmt: skip
            procs += [talker.start(), listener.start()]
            listeners[name] = listener
            if name == "no_multicast_static_peers":
                for host, role in ((0, "ping-rx"), (1, "ping-rx"), (1, "ping-tx")):
                    out = tmp_path / f"{role}_{'ab'[host]}.json"
                    proc = host_node(hosts, host, "test_multi_host", dom, log_dir,
                                     env=probe_env, args=[role, str(ping_cfg), str(out)],
                                     log_name=out.stem)  # fmt: skip
                    pings.append((host, role, out, proc))
                    procs.append(proc.start())
        t0 = time.monotonic()
        for name in cases:
            if name == "no_multicast_no_peers":
                continue
            lst = listeners[name]
            assert lst.wait_for_log("heard: hello", timeout=30.0), (name, lst.log_tail())
        # the peer-less pair on the multicast-free link ran at least as long as the others
        # needed, plus 6 s, and never heard anything
        elapsed = time.monotonic() - t0
        time.sleep(6.0)
        for p in procs:
            p.assert_running()
        silent = listeners["no_multicast_no_peers"]
        assert "heard:" not in silent.log_text(), silent.log_tail()
        stop.touch()
        assert wait_until(lambda: not any(p.running() for *_, p in pings), 20.0)
    finally:
        stop.touch()
        _stop_all(procs)
        for hosts in pairs:
            hosts.delete()
    lat: dict[str, dict] = {}
    for host, role, out, p in pings:
        assert p.returncode == 0 and out.exists(), p.log_tail()
        if role == "ping-rx":
            rows = json.loads(out.read_text())["pings"]
            # from the 100th ping on (0.5 s after the first): the first ones meet a fresh match
            lat["ab"[host]] = _percentiles([t - ts for seq, ts, t in rows if seq >= 100])
    assert lat["a"]["n"] > 200 and lat["b"]["n"] > 200, lat
    assert lat["a"]["p50_ms"] < 20.0, lat
    print(
        f"\n[multi-host discovery] multicast LAN, static peers (SUBNET, LOCALHOST): heard within "
        f"{elapsed:.1f} s; multicast blocked and no peers: nothing in {elapsed + 6:.1f} s\n"
        f"[multi-host link] one-way TwistStamped B->A (across the link): {_fmt(lat['a'])}\n"
        f"[multi-host link] one-way TwistStamped B->B (same host, UDP):   {_fmt(lat['b'])}"
    )


# ------------------------------------------------------------------------------ closed loop
@pytest.fixture(scope="module")
def book_task(tmp_path_factory):
    from emp_core.geometry.poses import compose_poses
    from emp_core.tasks.learning import learn_task, load_any_demo
    from emp_core.tasks.taskfile import save_task_file

    seg = learn_task(load_any_demo("builtin:book_placing"), end_object="target")
    path = save_task_file(tmp_path_factory.mktemp("multi_host") / "book_task.npz", seg)
    nominal = np.asarray(seg.task.nominal_object_poses["target"], dtype=float)
    goal = compose_poses(nominal, np.asarray(seg.task.end.keypose))
    return path, nominal, goal


def _percentiles(x) -> dict[str, float]:
    x = np.asarray(x, dtype=float) * 1e3
    return {
        "n": int(x.size),
        "p50_ms": float(np.percentile(x, 50)),
        "p90_ms": float(np.percentile(x, 90)),
        "p99_ms": float(np.percentile(x, 99)),
        "max_ms": float(np.max(x)),
    }


def _fmt(s: dict) -> str:
    return (
        f"p50 {s['p50_ms']:.2f} ms, p90 {s['p90_ms']:.2f}, p99 {s['p99_ms']:.2f}, "
        f"max {s['max_ms']:.2f} (n={s['n']})"
    )


def _unique_arrivals(rows) -> dict[tuple[int, int], float]:
    """{header stamp: arrival time} over twists whose stamp occurs once."""
    seen: dict[tuple[int, int], list[float]] = {}
    for sec, nsec, t in rows:
        seen.setdefault((int(sec), int(nsec)), []).append(float(t))
    return {k: v[0] for k, v in seen.items() if len(v) == 1}


# Closed loop of several processes on 2 shared cores: its timing can miss under CPU
# contention, so one rerun is allowed (pytest-rerunfailures; the same assertions), as for the
# single-host closed-loop tests.
@pytest.mark.flaky(reruns=1)
@pytest.mark.timeout(240)
def test_closed_loop_across_two_hosts_over_udp(no_multicast_hosts, book_task, tmp_path):
    hosts = no_multicast_hosts
    task_file, nominal, goal = book_task
    dom = unique_domain_id()
    logs = tmp_path / "logs"
    logs.mkdir()
    cfg = tmp_path / "probe.json"
    out_a, out_b, stop_b = tmp_path / "probe_a.json", tmp_path / "ping_tx.json", tmp_path / "stop"
    cfg.write_text(
        json.dumps(
            {
                "nominal": nominal.tolist(),
                "goal": goal.tolist(),
                "pos_tol": POS_TOL,
                "ang_tol": ANG_TOL,
                "reach_timeout_s": 120.0,
                "stop": str(stop_b),
                "use_sim_time": True,
            }
        )
    )
    probe_env = {"PYTHONPATH": f"{REPO_ROOT / 'tests'}:{REPO_ROOT}"}
    # the single-host end-to-end graph (tests/test_end_to_end.py), split over two hosts. At most
    # 4 DDS participants (processes) per host: a static peer without a port reaches participants
    # 0-3 of that address (Fast DDS maxInitialPeersRange; docs/multi_host.md). A: 3, B: 2.
    sim = host_node(
        hosts, 0, "sim.sim_node", dom, logs,
        params={"scene": "empty", "mode": "lockstep", "step_hz": 1000.0,
                "camera_enabled": False, "lockstep_max_rtf": 1.0, "control_decimation": 2},
    )  # fmt: skip
    controller = host_node(
        hosts, 0, "emp_ros.controller_node", dom, logs,
        params={"use_sim_time": True, "publish_divider": 2, "control_period": 0.002},
    )  # fmt: skip
    policy = host_node(
        hosts, 1, "emp_ros.policy_node", dom, logs,
        params={"task_file": str(task_file), "use_sim_time": True,
                "object_topic_prefix": "/objects", "assume_nominal_objects": False},
    )  # fmt: skip
    probe_a = host_node(hosts, 0, "test_multi_host", dom, logs,
                        args=["probe-a", str(cfg), str(out_a)], env=probe_env,
                        log_name="probe_a")  # fmt: skip
    probe_b = host_node(hosts, 1, "test_multi_host", dom, logs,
                        args=["ping-tx", str(cfg), str(out_b)], env=probe_env,
                        log_name="ping_tx")  # fmt: skip
    nodes = [sim, controller, policy, probe_b, probe_a]

    def logs_tail() -> str:
        return "\n".join(f"--- {p.log_path.name}\n{p.log_tail(15)}" for p in nodes)

    before = [hosts.counters(0), hosts.counters(1)]
    t_start = time.monotonic()
    started = []
    try:
        for p in nodes:
            started.append(p.start())
        # probe A ends the run: keypose reached (or its timeout)
        assert wait_until(lambda: not probe_a.running(), 200.0, 0.2), logs_tail()
        wall_s = time.monotonic() - t_start
        shm = {p.log_path.stem: shm_mappings(p.pid) for p in nodes if p.running()}
        stop_b.touch()
        assert wait_until(lambda: not probe_b.running(), 20.0), logs_tail()
        for p in nodes:
            if p not in (probe_a, probe_b):
                p.assert_running()
    finally:
        stop_b.touch()
        _stop_all(started)
    after = [hosts.counters(0), hosts.counters(1)]
    assert probe_a.returncode == 0 and out_a.exists(), logs_tail()
    assert probe_b.returncode == 0 and out_b.exists(), logs_tail()
    a = json.loads(out_a.read_text())
    b = json.loads(out_b.read_text())

    # --- the same result as on one host
    assert a["reached"], (a["pos_err"], np.degrees(a["ang_err"]), a.get("error"), logs_tail())
    st = a["policy_status"]
    assert st.get("adaptation_failures") == "0", st
    assert int(st.get("poses_accepted", 0)) > 0, st  # poses stamped on A's sim clock accepted
    assert int(st.get("rejected_by_reason_future", 0)) == 0, st
    stamps = np.array([sec + 1e-9 * nsec for sec, nsec, _ in a["twists"]])
    gaps = np.diff(stamps)
    assert gaps.size > 100, gaps.size
    assert np.max(gaps) <= 10.0 * TWIST_PERIOD_S + 1e-4, np.sort(gaps)[-5:]  # never stalls
    for p in (sim, controller, policy):
        assert p.returncode == 0 and not p.killed, (p.module, p.returncode, p.log_tail())

    # --- over UDP through the link: no process mapped Fast DDS shared memory, and the twists
    # A received crossed the veth (each TwistStamped is >= 70 bytes of CDR on the wire)
    assert shm and not any(shm.values()), shm
    sent_b = after[1]["tx_bytes"] - before[1]["tx_bytes"]
    sent_a = after[0]["tx_bytes"] - before[0]["tx_bytes"]
    n_twists = len(a["twists"])
    assert sent_b >= 70 * n_twists, (sent_b, n_twists)

    # --- twist latency across the link
    ping = _percentiles([t_arr - t_sent for _, t_sent, t_arr in a["pings"]])
    arr_a, arr_b = _unique_arrivals(a["newest_twists"]), _unique_arrivals(b["newest_twists"])
    common = sorted(set(arr_a) & set(arr_b))
    extra = _percentiles([arr_a[k] - arr_b[k] for k in common])
    assert ping["n"] > 100 and extra["n"] > 100, (ping, extra)
    # a functional bound with a wide margin (2 shared cores, other jobs): half the controller's
    # twist watchdog (0.1 s); the numbers are printed and documented in docs/multi_host.md
    assert ping["p50_ms"] < 50.0, ping
    ctl = a["controller_status"]
    print(
        f"\n[multi-host] keypose reached in {a['sim_s_to_reach']:.2f} s sim time "
        f"({a['wall_s_to_reach']:.1f} s wall): {a['pos_err'] * 1e3:.2f} mm, "
        f"{np.degrees(a['ang_err']):.2f} deg; whole run {wall_s:.1f} s wall\n"
        f"[multi-host] one-way B->A TwistStamped (ping, publish -> callback): {_fmt(ping)}; "
        f"{ping['n']} of {b['pings_sent']} taken newest-first\n"
        f"[multi-host] policy twists, arrival on A minus arrival on B: {_fmt(extra)}\n"
        f"[multi-host] max twist stamp gap {1e3 * np.max(gaps):.2f} ms sim time; "
        f"link traffic A->B {sent_a / 1e6:.2f} MB, B->A {sent_b / 1e6:.2f} MB; "
        f"policy: {st.get('poses_accepted')} poses accepted, "
        f"max control gap {st.get('max_control_gap_ms')} ms; controller watchdog trips "
        f"{ctl.get('watchdog_trips')}"
    )


# ------------------------------------------------------------------------------ probes
def _node_status(collector, name: str) -> dict[str, str]:
    """Key/values of the newest /emp/status entry of node ``name``."""
    for msg in reversed(collector.snapshot()):
        for s in msg.status:
            if s.name == name:
                return {kv.key: kv.value for kv in s.values}
    return {}


def _newest(client, topic: str, msg_type: type):
    """A Collector of ``topic`` with the controller's twist QoS (best effort, keep-last 1)."""
    from emp_ros.common import sensor_qos
    from emp_ros.testing import Collector

    col = Collector()
    client.node.create_subscription(msg_type, topic, col._add, sensor_qos(1))  # node keeps it
    return col


def _with_times(collector) -> list[tuple]:
    """(message, arrival time) pairs of a Collector (both deques fill from the start)."""
    msgs = collector.snapshot()
    return list(zip(msgs, list(collector.times)[: len(msgs)], strict=True))


def _twist_rows(collector) -> list[tuple[int, int, float]]:
    """(stamp sec, stamp nanosec, arrival time) of each received twist."""
    return [(m.header.stamp.sec, m.header.stamp.nanosec, t) for m, t in _with_times(collector)]


def _ping_rows(collector) -> list[tuple[int, float, float]]:
    """(sequence, send time, arrival time) of each received ping."""
    return [(int(m.twist.angular.z), m.twist.linear.x, t) for m, t in _with_times(collector)]


def _probe_a(cfg: dict, out: Path) -> int:
    """On host A: stream the target pose on sim time, wait for the keypose, record arrivals."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, TwistStamped

    from emp_core.geometry.rotations import quaternion_distance
    from emp_ros.conversions import pose_from_msg, stamp_to_sec
    from emp_ros.testing import PoseStreamer, TestClient

    goal = np.asarray(cfg["goal"])
    result: dict = {"reached": False, "pos_err": float("inf"), "ang_err": float("inf")}
    streamer = None
    with TestClient(int(_domain()), name="probe_a", use_sim_time=True) as client:
        ee = client.subscribe("/sim/ee_pose", PoseStamped)
        # every twist (reliable, deep: the stream's gaps, as the single-host test checks them),
        # and the newest twist with the controller's QoS (best effort, keep-last 1), so that a
        # probe that falls behind measures the age of what it takes, not its own backlog
        twists = client.subscribe("/emp/desired_twist", TwistStamped)
        newest = _newest(client, "/emp/desired_twist", TwistStamped)
        pings = _newest(client, PING_TOPIC, TwistStamped)
        status = client.subscribe("/emp/status", DiagnosticArray)

        def error() -> tuple[float, float]:
            m = ee.last
            if m is None:
                return float("inf"), float("inf")
            p = pose_from_msg(m)
            return float(np.linalg.norm(p[:3] - goal[:3])), float(
                quaternion_distance(p[3:], goal[3:])
            )

        try:
            if not client.wait_for_subscriber("/objects/target/pose", timeout=60.0):
                raise RuntimeError("the policy on host B never subscribed to the target pose")
            # stamps on the graph's clock: wait for /clock before streaming
            if not wait_until(lambda: client.node.get_clock().now().nanoseconds > 0, 30.0):
                raise RuntimeError("no /clock on host A")
            if ee.wait_for(timeout=30.0) is None:
                raise RuntimeError("no /sim/ee_pose")
            t0_sim, t0_wall = stamp_to_sec(ee.last.header.stamp), time.monotonic()
            streamer = PoseStreamer(client, "/objects/target/pose", cfg["nominal"])
            result["reached"] = wait_until(
                lambda: error()[0] < cfg["pos_tol"] and error()[1] < cfg["ang_tol"],
                cfg["reach_timeout_s"],
                0.05,
            )
            result["pos_err"], result["ang_err"] = error()
            result["sim_s_to_reach"] = stamp_to_sec(ee.last.header.stamp) - t0_sim
            result["wall_s_to_reach"] = time.monotonic() - t0_wall
            n = status.count
            status.wait_for_count(n + 2, timeout=5.0)  # a status published after the end
        except Exception as exc:  # noqa: BLE001 - reported to the test through the result
            result["error"] = repr(exc)
        finally:
            if streamer is not None:
                streamer.stop()
                result["poses_sent"] = streamer.sent
        result["policy_status"] = _node_status(status, "emp_policy")
        result["controller_status"] = _node_status(status, "controller")
        result["twists"] = _twist_rows(twists)
        result["newest_twists"] = _twist_rows(newest)
        result["pings"] = _ping_rows(pings)
    out.write_text(json.dumps(result))
    return 0


def _wait_for_stop(stop: Path, max_s: float = 300.0) -> None:
    deadline = time.monotonic() + max_s
    try:
        while not stop.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass


def _ping_tx(cfg: dict, out: Path) -> int:
    """Ping at the twist rate (the send time travels in the message: all namespaces share the
    kernel's monotonic clock, so receivers get the one-way latency) and record when the
    policy's twists arrive here, until the stop file appears."""
    from geometry_msgs.msg import TwistStamped

    from emp_ros.common import command_qos
    from emp_ros.testing import TestClient

    # use_sim_time: in the closed loop this probe then carries the same /clock load as probe A,
    # so the difference of their twist arrival times is the link's
    use_sim_time = bool(cfg.get("use_sim_time", False))
    with TestClient(int(_domain()), name="ping_tx", use_sim_time=use_sim_time) as client:
        newest = _newest(client, "/emp/desired_twist", TwistStamped)
        pub = client.publisher(PING_TOPIC, TwistStamped, command_qos())  # the twist's QoS
        done = threading.Event()
        sent = [0]

        def ping() -> None:
            msg = TwistStamped()
            msg.header.frame_id = "fr3_link0"
            next_t = time.monotonic()
            while not done.is_set():
                msg.twist.angular.z = float(sent[0])
                msg.twist.linear.x = time.monotonic()
                pub.publish(msg)
                sent[0] += 1
                next_t += TWIST_PERIOD_S
                time.sleep(max(0.0, next_t - time.monotonic()))

        th = threading.Thread(target=ping, daemon=True)
        th.start()
        _wait_for_stop(Path(cfg["stop"]))
        done.set()
        th.join(2.0)
        result = {"pings_sent": sent[0], "newest_twists": _twist_rows(newest)}
    out.write_text(json.dumps(result))
    return 0


def _ping_rx(cfg: dict, out: Path) -> int:
    """Receive the pings until the stop file appears: (sequence, send time, arrival time)."""
    from geometry_msgs.msg import TwistStamped

    from emp_ros.testing import TestClient

    with TestClient(int(_domain()), name="ping_rx") as client:
        pings = _newest(client, PING_TOPIC, TwistStamped)
        _wait_for_stop(Path(cfg["stop"]))
        rows = _ping_rows(pings)
    out.write_text(json.dumps({"pings": rows}))
    return 0


def _domain() -> str:
    import os

    return os.environ["ROS_DOMAIN_ID"]


if __name__ == "__main__":
    # python -m test_multi_host probe-a|ping-tx|ping-rx <config.json> <out.json> [--ros-args ..]
    roles = {"probe-a": _probe_a, "ping-tx": _ping_tx, "ping-rx": _ping_rx}
    config = json.loads(Path(sys.argv[2]).read_text())
    sys.exit(roles[sys.argv[1]](config, Path(sys.argv[3])))
