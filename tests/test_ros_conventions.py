"""ROS 2 conventions of the nodes (issue 14, points 1-4 and 7), checked as a ROS user would:

1. every topic the nodes publish is RELIABLE (a reliable publisher serves default-QoS readers
   like RViz's and best-effort readers alike);
2. ``__ns:=/arm`` moves every topic of the sim, controller, policy and tracker (only the
   global ``/clock``, ``/diagnostics``, ``/tf*``, ``/rosout``, ``/parameter_events`` stay);
3. parameters carry descriptors (description, range, read-only); an update is applied or
   refused with a reason;
4. ``--help`` prints usage without starting a node;
7. ``robot_description`` (transient local) names the FR3 joints that ``joint_states`` uses.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from emp_ros.testing import NodeProcess, TestClient, unique_domain_id, wait_until

REPO = Path(__file__).resolve().parents[1]
NS = "/arm"
GLOBAL_TOPICS = {"/clock", "/diagnostics", "/rosout", "/parameter_events", "/tf", "/tf_static"}
NODES = {  # module -> node name
    "sim.sim_node": "sim",
    "emp_ros.controller_node": "controller",
    "emp_ros.policy_node": "emp_policy",
    "emp_ros.tracker_node": "emp_tracker",
}


@pytest.mark.parametrize("module", list(NODES))
def test_help_prints_usage_without_starting_a_node(module):
    run = subprocess.run(
        [sys.executable, "-m", module, "--help"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "usage:" in run.stdout and "--ros-args" in run.stdout
    assert "parameters" in run.stdout
    # parameters are listed with their descriptions
    assert run.stdout.count("\n  ") >= 10, run.stdout
    assert "[INFO]" not in run.stdout + run.stderr  # no node came up


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    from emp_core.tasks.learning import learn_task, load_any_demo
    from emp_core.tasks.taskfile import save_task_file

    seg = learn_task(load_any_demo("builtin:book_placing"), end_object="target")
    task_file = save_task_file(tmp_path_factory.mktemp("conventions") / "task.npz", seg)
    dom = unique_domain_id()
    params = {
        "sim.sim_node": {"scene": "book_placing", "camera_enabled": False, "lockstep_max_rtf": 1.0},
        "emp_ros.controller_node": {"use_sim_time": True},
        "emp_ros.policy_node": {
            "task_file": str(task_file),
            "use_sim_time": True,
            "adaptation_process": False,
            "control_priority": 0,
            "adaptation_priority": 0,
        },
        "emp_ros.tracker_node": {},
    }
    procs = [
        NodeProcess(m, domain_id=dom, params=params[m], remaps={"__ns": NS}) for m in NODES
    ]
    for p in procs:
        p.start()
    try:
        with TestClient(dom, use_sim_time=True) as client:
            yield client, procs
    finally:
        for p in procs:
            p.stop()


def _graph_topics(client) -> dict[str, list]:
    return dict(client.node.get_topic_names_and_types())


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_namespace_moves_every_topic_and_every_publisher_is_reliable(graph):
    from rclpy.qos import ReliabilityPolicy

    client, procs = graph
    expected = [
        f"{NS}/joint_states",
        f"{NS}/effort_controller/commands",
        f"{NS}/ee_pose",
        f"{NS}/emp/desired_twist",
        f"{NS}/emp/status",
        f"{NS}/objects/target/pose",  # the policy's object input
        f"{NS}/objects/book/pose",  # a tracker output (bundled tag config)
        f"{NS}/robot_description",
    ]

    def all_there() -> bool:
        topics = _graph_topics(client)
        return all(t in topics for t in expected) and client.node.count_publishers(
            f"{NS}/ee_pose"
        ) >= 1

    assert wait_until(all_there, timeout=90.0), (
        sorted(_graph_topics(client)),
        [p.log_tail() for p in procs],
    )
    ours = set(NODES.values())
    outside = []
    unreliable = []
    for topic in _graph_topics(client):
        for info in client.node.get_publishers_info_by_topic(topic):
            if info.node_name not in ours:
                continue
            if not topic.startswith(NS + "/") and topic not in GLOBAL_TOPICS:
                outside.append((info.node_name, topic))
            if info.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
                unreliable.append((info.node_name, topic))
        for info in client.node.get_subscriptions_info_by_topic(topic):
            if info.node_name in ours and not (
                topic.startswith(NS + "/") or topic in GLOBAL_TOPICS
            ):
                outside.append((info.node_name, topic))
    assert not outside, f"topics not moved by __ns:={NS}: {sorted(outside)}"
    assert not unreliable, f"best-effort publishers (default-QoS readers get nothing): {unreliable}"
    # a default-QoS (reliable, volatile) reader receives the TCP pose
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile

    got = client.subscribe(f"{NS}/ee_pose", PoseStamped, qos=QoSProfile(depth=10))
    assert got.wait_for_count(5, timeout=30.0), [p.log_tail() for p in procs]


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_parameters_have_descriptors_and_updates_are_applied_or_refused(graph):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client, procs = graph
    node = client.node
    pc = AsyncParameterClient(node, f"{NS}/emp_policy")
    assert pc.wait_for_services(timeout_sec=60.0), procs[2].log_tail()

    def call(future, timeout=20.0):
        assert wait_until(future.done, timeout=timeout), "parameter service timed out"
        return future.result()

    names = call(pc.list_parameters()).result.names
    policy_names = [n for n in names if n not in ("use_sim_time",) and not n.startswith("qos_")]
    descs = call(pc.describe_parameters(policy_names)).descriptors
    missing = [d.name for d in descs if not d.description]
    assert not missing, f"parameters without a description: {missing}"
    by_name = {d.name: d for d in descs}
    assert by_name["base_frame"].read_only and by_name["task_file"].read_only
    rng = by_name["max_linear_speed"].floating_point_range
    assert rng and rng[0].from_value > 0 and not by_name["max_linear_speed"].read_only

    # the other nodes' parameters are described too
    for other in ("sim", "controller", "emp_tracker"):
        oc = AsyncParameterClient(node, f"{NS}/{other}")
        assert oc.wait_for_services(timeout_sec=60.0), other
        onames = [
            n
            for n in call(oc.list_parameters()).result.names
            if n != "use_sim_time" and not n.startswith("qos_")
        ]
        odescs = call(oc.describe_parameters(onames)).descriptors
        assert len(odescs) >= 10, (other, onames)
        undescribed = [d.name for d in odescs if not d.description]
        assert not undescribed, (other, undescribed)
    res = call(pc.set_parameters([Parameter("base_frame", value="world")])).results[0]
    assert not res.successful and res.reason, res  # read-only: refused, with a reason
    res = call(pc.set_parameters([Parameter("max_linear_speed", value=1e6)])).results[0]
    assert not res.successful and "range" in res.reason.lower(), res
    res = call(pc.set_parameters([Parameter("status_rate_hz", value=20.0)])).results[0]
    assert res.successful, res
    # applied: the status now comes at ~20 Hz (wall clock), not the default 5 Hz
    import time

    from diagnostic_msgs.msg import DiagnosticArray

    status = client.subscribe(f"{NS}/emp/status", DiagnosticArray)
    assert status.wait_for_count(2, timeout=10.0)
    n0 = status.count
    t0 = time.monotonic()
    assert status.wait_for_count(n0 + 20, timeout=10.0)
    rate = 20 / (time.monotonic() - t0)
    assert rate > 8.0, rate  # > the old 5 Hz: the update took effect (not a speed goal)


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_robot_description_uses_the_fr3_names(graph):
    import re

    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    client, procs = graph
    qos = QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    got = client.subscribe(f"{NS}/robot_description", String, qos=qos)
    msg = got.wait_for(timeout=60.0)
    assert msg is not None, procs[0].log_tail()
    joints = re.findall(r'<joint name="([^"]+)"', msg.data)
    for i in range(1, 8):
        assert f"fr3_joint{i}" in joints, joints
    assert not re.search(r'(name|link)="panda_', msg.data)


@pytest.mark.ros
def test_tf_is_published_where_tf2_msgs_exists():
    pytest.importorskip(
        "tf2_msgs",
        reason="tf2_msgs is not among the ROS 2 PyPI wheels here; in a Jazzy install the sim "
        "publishes /tf (TCP, objects) and /tf_static (camera)",
    )
    from tf2_msgs.msg import TFMessage

    dom = unique_domain_id()
    with (
        NodeProcess(
            "sim.sim_node", domain_id=dom, params={"scene": "book_placing", "mode": "realtime"}
        ) as sim,
        TestClient(dom) as client,
    ):
        tf = client.subscribe("/tf", TFMessage)
        msg = tf.wait_for(timeout=60.0)
        assert msg is not None, sim.log_tail()
        children = {t.child_frame_id for t in msg.transforms}
        assert "fr3_hand_tcp" in children
