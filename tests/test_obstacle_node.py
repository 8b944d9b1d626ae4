"""Policy node with obstacles over real DDS: modulated twists, status, closed loop in the sim.

1. Config sphere on the demonstrated path (and a tracked one on /obstacles/<name>/pose):
   the twists the node publishes at poses on / near the margin-inflated boundary never
   point into the obstacle (beyond the modulation's own ``(1 - 1/Gamma)`` fraction).
2. Closed loop (sim + controller + policy, emp-launch, lockstep, sim time) with a 0.18 m
   diameter sphere on the real book-placing path: the TCP (simulator ground truth) never
   enters the sphere and still reaches the keypose.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped  # noqa: E402

from emp_core.control.obstacles import SphereObstacle  # noqa: E402
from emp_core.geometry.rotations import quaternion_distance  # noqa: E402
from emp_core.tasks.learning import learn_task, load_any_demo  # noqa: E402
from emp_core.tasks.taskfile import save_task_file  # noqa: E402
from emp_ros.conversions import fill_pose_msg, pose_from_msg, twist_from_msg  # noqa: E402
from emp_ros.testing import (  # noqa: E402
    NodeProcess,
    TestClient,
    closed_loop_graph,
    launch_graph,
    stop_launched,
    unique_domain_id,
    wait_until,
)

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]

RADIUS = 0.09
MARGIN = 0.02


def _status(msg) -> dict[str, str]:
    for st in msg.status:
        if st.name == "emp_policy":
            return {kv.key: kv.value for kv in st.values}
    return {}


def _pose_msg(client, pose):
    m = PoseStamped()
    m.header.frame_id = "fr3_link0"
    m.header.stamp = client.node.get_clock().now().to_msg()
    fill_pose_msg(m.pose, pose)
    return m


def _on_path(demo, fraction):
    X = np.asarray(demo.positions)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))])
    return X[int(np.searchsorted(s, fraction * s[-1]))].copy()


def test_twists_never_point_into_the_obstacle(tmp_path):
    demo = load_any_demo("builtin:book_placing")
    seg = learn_task(demo, end_object="target")
    task_file = save_task_file(tmp_path / "book.npz", seg)
    center = _on_path(demo, 0.45)
    spec = [
        {"name": "ball", "center": center.tolist(), "radius": RADIUS},
        {"name": "moving", "radius": 0.05, "topic": True},
    ]
    dom = unique_domain_id()
    # on the command line the YAML value must be a quoted scalar (rcl parses -p values as YAML)
    params = {
        "task_file": str(task_file),
        "obstacles": "'" + json.dumps(spec) + "'",
        "obstacle_margin": MARGIN,
        "max_linear_speed": 10.0,
        "ee_pose_timeout_s": 5.0,
    }
    obs = SphereObstacle(center, RADIUS, MARGIN)
    rng = np.random.default_rng(0)
    with (
        NodeProcess("emp_ros.policy_node", domain_id=dom, params=params) as node,
        TestClient(dom) as client,
    ):
        assert client.wait_for_subscriber("/ee_pose", timeout=30.0), node.log_tail()
        assert client.wait_for_subscriber("/obstacles/moving/pose", timeout=30.0), node.log_tail()
        twists = client.subscribe("/emp/desired_twist", TwistStamped)
        status = client.subscribe("/emp/status", DiagnosticArray)
        q = np.asarray(demo.poses[len(demo.t) // 2])[3:]
        checked = 0
        worst = np.inf
        for gam in (1.0 + 1e-9, 1.02, 1.1):
            r = (RADIUS + MARGIN) * np.sqrt(gam)
            for _ in range(8):
                d = rng.standard_normal(3)
                d /= np.linalg.norm(d)
                x = center + r * d
                f = seg.policy.position.velocity(x)
                if f @ d >= 0.0:
                    continue  # the nominal flow leaves here: nothing to modulate
                pose = np.concatenate([x, q])
                got = None
                for _ in range(50):
                    client.publish("/ee_pose", _pose_msg(client, pose))
                    got = twists.wait_for(
                        lambda m, x=x: True, timeout=0.1, after_count=twists.count + 2
                    )
                    if got is not None:
                        break
                assert got is not None, node.log_tail()
                v, _ = twist_from_msg(got)
                n = obs.normal(x)
                # on the boundary the inward component vanishes; near it it is at most the
                # (1 - 1/Gamma) fraction of the nominal one
                bound = (1.0 - 1.0 / gam) * np.linalg.norm(f) + 1e-6
                assert v @ n >= -bound, (gam, v @ n, bound)
                worst = min(worst, float(v @ n) / max(np.linalg.norm(f), 1e-12))
                checked += 1
        assert checked >= 6
        st = status.wait_for(
            lambda m: _status(m).get("min_gamma", "") != "", timeout=10.0, after_count=status.count
        )
        assert st is not None
        s = _status(st)
        assert s["n_obstacles"] == "1"  # the tracked one has no pose yet
        g_ee = obs.gamma(x)
        assert float(s["min_gamma"]) == pytest.approx(g_ee, rel=1e-3)
        # the tracked obstacle appears with its first pose
        far = np.concatenate([center + [0.0, 0.0, 0.5], [0, 0, 0, 1]])
        ok = wait_until(
            lambda: (
                (client.publish("/obstacles/moving/pose", _pose_msg(client, far)) or True)
                and _status(status.last).get("n_obstacles") == "2"
            ),
            timeout=10.0,
            period=0.1,
        )
        assert ok, _status(status.last)
        print(f"\n[obstacle node] {checked} boundary poses, worst inward fraction {worst:.3g}")


def test_closed_loop_sphere_on_book_placing_path(datasets_dir, tmp_path):
    from emp_core.data.datasets import load_franka_h5
    from emp_core.data.preprocess import preprocess

    raw = load_franka_h5(datasets_dir / "se3_demos" / "book_placing.h5", demo="demo_001")
    demo = preprocess(raw)
    seg = learn_task(demo, end_object="target")
    task_file = save_task_file(tmp_path / "book.npz", seg)
    center = _on_path(demo, 0.45)
    goal = np.asarray(seg.policy.attractor_pose)
    spec = [{"name": "ball", "center": center.tolist(), "radius": RADIUS, "margin": 0.03}]
    graph = closed_loop_graph(
        "obstacle test: sim + controller + policy",
        task_file,
        sim={"q_init": [float(v) for v in raw.meta["q"][0]]},
        policy={"obstacles": json.dumps(spec)},
    )
    gpath = Path(tmp_path) / "graph.yaml"
    gpath.write_text(yaml.safe_dump(graph))
    dom = unique_domain_id()
    proc = launch_graph(gpath, dom, tmp_path / "launch.log")

    def tail() -> str:
        return (tmp_path / "launch.log").read_text(errors="replace")[-4000:]

    try:
        with TestClient(dom) as client:
            ee = client.subscribe("/sim/ee_pose", PoseStamped)
            status = client.subscribe("/emp/status", DiagnosticArray)

            def reached() -> bool:
                m = ee.last
                if m is None:
                    return False
                p = pose_from_msg(m)
                return np.linalg.norm(p[:3] - goal[:3]) < 5e-3 and quaternion_distance(
                    p[3:], goal[3:]
                ) < np.deg2rad(3.0)

            t0 = time.monotonic()
            assert wait_until(reached, timeout=180.0, period=0.1), tail()
            wall = time.monotonic() - t0
            X = np.array([pose_from_msg(m)[:3] for m in ee.snapshot()])
            d = np.linalg.norm(X - center, axis=1)
            demo_d = np.min(np.linalg.norm(np.asarray(demo.positions) - center, axis=1))
            print(
                f"\n[obstacle closed loop] demo path {demo_d * 100:.1f} cm from the centre; "
                f"min TCP distance {np.min(d) * 100:.1f} cm (radius {RADIUS * 100:.0f} cm), "
                f"reached in {wall:.1f} s wall"
            )
            assert demo_d < 0.02  # the sphere really is on the demonstrated path
            assert len(X) > 100
            assert np.min(d) > RADIUS, np.min(d)
            st = next((_status(m) for m in reversed(status.snapshot()) if _status(m)), {})
            assert st.get("n_obstacles") == "1", st
            assert float(st["min_gamma"]) > 1.0
    finally:
        stop_launched(proc)
    assert proc.returncode == 0, tail()
