"""emp_ros.common over real rclpy: StatusReporter's bytes and fallbacks, RawClockReader."""

from __future__ import annotations

import struct
import time

import pytest

pytest.importorskip("rclpy")

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from emp_core.io.diagnostics_cdr import DiagnosticRecord  # noqa: E402
from emp_ros.common import (  # noqa: E402
    DIAGNOSTICS_TOPIC,
    RawClockReader,
    StatusReporter,
    latched_qos,
)
from emp_ros.testing import unique_domain_id  # noqa: E402

pytestmark = pytest.mark.ros

VALUES = [("policy_version", "3"), ("text", "é € 😀"), ("empty", ""), ("odd", "abc")]


@pytest.fixture
def graph():
    """(node, listener node, executor) in a fresh context on their own domain."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    node = Node("emp_status_test", context=ctx)
    listener = Node("emp_status_listener", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(listener)
    try:
        yield node, listener, ex
    finally:
        ex.shutdown()
        node.destroy_node()
        listener.destroy_node()
        rclpy.shutdown(context=ctx)


def _report(graph, build) -> tuple[DiagnosticArray, DiagnosticArray]:
    """One report of ``build`` as received on the status topic and on /diagnostics."""
    node, listener, ex = graph
    got: dict[str, DiagnosticArray] = {}
    listener.create_subscription(
        DiagnosticArray, "emp/test_status", lambda m: got.setdefault("status", m), latched_qos(1)
    )
    listener.create_subscription(
        DiagnosticArray, DIAGNOSTICS_TOPIC, lambda m: got.setdefault("diag", m), 10
    )
    reporter = StatusReporter(node, "emp/test_status", 3600.0, build)  # published by hand
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not (
        reporter._status_pub.get_subscription_count() and reporter._diag_pub.get_subscription_count()
    ):
        ex.spin_once(timeout_sec=0.05)
    reporter.publish()
    while time.monotonic() < deadline and len(got) < 2:
        ex.spin_once(timeout_sec=0.05)
    assert len(got) == 2, "no status received"
    return got["status"], got["diag"]


def _message_status(level: int) -> DiagnosticStatus:
    s = DiagnosticStatus(level=bytes([level]), name="emp_test", message="ok é", hardware_id="hw")
    s.values = [KeyValue(key=k, value=v) for k, v in VALUES]
    return s


def test_records_and_messages_give_the_same_report(graph):
    a_status, a_diag = _report(
        graph, lambda: [DiagnosticRecord(1, "emp_test", "ok é", "hw", VALUES)]
    )
    b_status, b_diag = _report(graph, lambda: [_message_status(1)])
    for m in (a_status, a_diag, b_status, b_diag):
        assert len(m.status) == 1
        assert m.status[0] == _message_status(1)
        assert m.header.stamp.sec > 0  # stamped with the node clock (wall time here)


def test_a_failing_build_is_reported_as_error(graph):
    def build():
        raise RuntimeError("boom")

    status, diag = _report(graph, build)
    for m in (status, diag):
        (s,) = m.status
        assert s.level == DiagnosticStatus.ERROR
        assert s.name == "emp_status_test"
        assert s.message == "status report failed: RuntimeError: boom"


@pytest.mark.parametrize(
    "bad",
    [
        DiagnosticRecord(300, "emp_test", "", "", []),
        DiagnosticRecord(0, "emp_test", "", "", [("k", 1.5)]),
    ],
)
def test_a_status_no_message_can_carry_is_reported_as_error(graph, bad):
    status, _ = _report(graph, lambda: [bad])
    (s,) = status.status
    assert s.level == DiagnosticStatus.ERROR and s.name == "emp_status_test"
    assert s.message.startswith("status report failed:"), s.message


def _clock_bytes(sec: int, nanosec: int, head: bytes = b"\x00\x01\x00\x00") -> bytes:
    return head + struct.pack("<iI", sec, nanosec)


def test_raw_clock_reader_sets_the_node_clock_and_refuses_what_is_not_a_clock():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    node = Node(
        "emp_clock_test", context=ctx, parameter_overrides=[Parameter("use_sim_time", value=True)]
    )
    try:
        reader = RawClockReader(node)
        assert reader.view() is not None and reader.entry() is not None
        assert reader.on_raw(_clock_bytes(12, 345)) == 12_000_000_345
        assert node.get_clock().now().nanoseconds == 12_000_000_345
        assert reader.newest_ns == 12_000_000_345
        # a clock attached later starts at the time last set, as with rclpy's own callback
        assert node._time_source._last_time_set.nanoseconds == 12_000_000_345
        for bad in (
            _clock_bytes(13, 0, head=b"\x00\x00\x00\x00"),  # big-endian encapsulation
            _clock_bytes(13, 0)[:11],  # truncated
            _clock_bytes(-1, 0),  # before the epoch
            b"",
        ):
            assert reader.on_raw(bad) is None
        assert reader.undecodable == 4
        assert node.get_clock().now().nanoseconds == 12_000_000_345  # left as it was
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_raw_clock_reader_without_sim_time_has_no_view():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    node = Node("emp_clock_test_wall", context=ctx)
    try:
        reader = RawClockReader(node)
        assert reader.view() is None and reader.entry() is None
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
