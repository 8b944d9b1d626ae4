"""The node-test harness fails loudly: a client whose executor thread died says so."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("rclpy")

from std_msgs.msg import String  # noqa: E402

from emp_ros.testing import TestClient, unique_domain_id  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_waits_fail_with_the_cause_when_a_callback_kills_the_executor():
    """A test callback that raises ends the client's executor thread: waits on its collectors
    raise at once, naming the exception, instead of timing out and blaming the node."""
    dom = unique_domain_id()
    with TestClient(dom) as client:
        ticks = client.subscribe("/harness/ticks", String)

        def explode(_msg):
            raise ValueError("boom in a test callback")

        client.node.create_subscription(String, "/harness/bomb", explode, 10)
        bomb = client.publisher("/harness/bomb", String)
        t0 = time.monotonic()
        with pytest.raises(RuntimeError, match="ValueError: boom in a test callback"):
            while time.monotonic() - t0 < 15.0:  # until discovery delivers one message
                bomb.publish(String(data="x"))
                ticks.wait_for(timeout=0.1)
        with pytest.raises(RuntimeError, match="stopped taking messages"):
            ticks.wait_for_count(1, timeout=30.0)
