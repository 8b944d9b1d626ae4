"""emp_core.io.cdr: hand-rolled CDR codecs agree with rclpy's serialisation."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped, TwistStamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from emp_core.exceptions import InvalidInputError  # noqa: E402
from emp_core.io.cdr import (  # noqa: E402
    Float64ArrayEncoder,
    JointStateParser,
    PoseStampedEncoder,
    TwistStampedEncoder,
    parse_joint_state,
)

CASES = [
    ("", [f"fr3_joint{i}" for i in range(1, 8)], 7, 7, 7),
    ("fr3_link0", [f"fr3_joint{i}" for i in range(1, 8)], 7, 7, 0),
    ("abc", ["a", "bb", "ccc", "dddd", "eeeee"], 5, 0, 5),
    ("x", [], 0, 0, 0),
    ("", ["j1", "j2", "j3"], 3, 3, 3),
]


def _js(frame, names, n_p, n_v, n_e, rng, sec=12, nsec=345_678_901):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    m.header.frame_id = frame
    m.name = list(names)
    m.position = rng.normal(size=n_p).tolist()
    m.velocity = rng.normal(size=n_v).tolist()
    m.effort = rng.normal(size=n_e).tolist()
    return m


@pytest.mark.parametrize("case", CASES)
def test_joint_state_parse_matches_rclpy(case):
    rng = np.random.default_rng(0)
    m = _js(*case, rng)
    raw = serialize_message(m)
    for parsed in (parse_joint_state(raw), JointStateParser().parse(raw)):
        assert (parsed.sec, parsed.nanosec) == (12, 345_678_901)
        assert parsed.names == tuple(m.name)
        np.testing.assert_array_equal(parsed.position, m.position)
        np.testing.assert_array_equal(parsed.velocity, m.velocity)
        np.testing.assert_array_equal(parsed.effort, m.effort)


def test_parser_fast_path_tracks_layout_changes():
    rng = np.random.default_rng(1)
    parser = JointStateParser()
    first = parser.parse(serialize_message(_js(*CASES[0], rng)))
    for k in range(20):  # same layout, new values: fast path, same names object
        m = _js(*CASES[0], rng, sec=k)
        p = parser.parse(serialize_message(m))
        assert p.names is first.names and p.sec == k
        np.testing.assert_array_equal(p.position, m.position)
    for case in CASES[1:] + CASES[:1]:  # every layout change is noticed
        m = _js(*case, rng)
        p = parser.parse(serialize_message(m))
        assert p.names == tuple(m.name)
        np.testing.assert_array_equal(p.velocity, m.velocity)
    renamed = _js("", [f"fr3_jointX{i}"[:10] for i in range(1, 8)], 7, 7, 7, rng)  # same lengths
    assert parser.parse(serialize_message(renamed)).names == tuple(renamed.name)


def test_parsed_arrays_are_copies():
    raw = bytearray(serialize_message(_js(*CASES[0], np.random.default_rng(2))))
    parser = JointStateParser()
    buf = bytes(raw)
    for p in (parser.parse(buf), parser.parse(buf)):  # the full parse, then the fast path
        arrays = (p.position, p.velocity, p.effort)
        assert all(a.flags.writeable and not np.shares_memory(a, np.frombuffer(buf, np.uint8))
                   for a in arrays)
        assert not any(np.shares_memory(a, b) for a in arrays for b in arrays if a is not b)
        before = p.velocity.copy()
        p.position[:] = 1e9  # writing one array changes neither the others nor the next parse
        np.testing.assert_array_equal(p.velocity, before)
        assert not np.any(parser.parse(buf).position == 1e9)


def test_truncated_messages_are_rejected():
    raw = serialize_message(_js(*CASES[0], np.random.default_rng(3)))
    for cut in (3, 10, 40, len(raw) - 8):
        with pytest.raises(InvalidInputError):
            parse_joint_state(raw[:cut])
    with pytest.raises(InvalidInputError, match="encapsulation"):
        parse_joint_state(b"\x00\x00" + raw[2:])


def test_encoders_round_trip_through_rclpy():
    rng = np.random.default_rng(4)
    enc = Float64ArrayEncoder(7, label="stamp")
    for _ in range(5):
        data = rng.normal(size=7)
        m = deserialize_message(enc.encode(data, 17, 999_999_999), Float64MultiArray)
        np.testing.assert_array_equal(m.data, data)
        assert [(d.label, d.size, d.stride) for d in m.layout.dim] == [("stamp", 17, 999_999_999)]
        assert m.layout.data_offset == 0
    ref = Float64MultiArray()
    ref.data = [0.0] * 7
    ref.layout.dim = m.layout.dim
    assert len(enc.encode(np.zeros(7), 1, 2)) == len(serialize_message(ref))
    for frame in ("fr3_link0", "", "abcd"):
        pose = rng.normal(size=7)
        pm = deserialize_message(PoseStampedEncoder(frame).encode(3, 4, pose), PoseStamped)
        p, o = pm.pose.position, pm.pose.orientation
        np.testing.assert_array_equal([p.x, p.y, p.z, o.x, o.y, o.z, o.w], pose)
        assert (pm.header.frame_id, pm.header.stamp.sec, pm.header.stamp.nanosec) == (frame, 3, 4)
        tw = rng.normal(size=6)
        tm = deserialize_message(TwistStampedEncoder(frame).encode(5, 6, tw), TwistStamped)
        lin, ang = tm.twist.linear, tm.twist.angular
        np.testing.assert_array_equal([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z], tw)
        assert tm.header.frame_id == frame


def test_encoder_does_not_alias_its_output():
    enc = Float64ArrayEncoder(7)
    a = enc.encode(np.ones(7), 1, 1)
    enc.encode(np.zeros(7), 2, 2)
    assert deserialize_message(a, Float64MultiArray).data.tolist() == [1.0] * 7


def test_state_offsets_and_the_cached_layout_stamp():
    """stamp_if_cached answers only for the cached layout (same length, frame id, names), and
    state_offsets then locate the positions and velocities in the message bytes."""
    rng = np.random.default_rng(5)
    parser = JointStateParser()
    assert parser.stamp_if_cached(serialize_message(_js(*CASES[0], rng))) is None  # none yet
    for case in CASES:
        m = _js(*case, rng)
        parser.parse(serialize_message(m))
        for k in range(3):
            m2 = _js(*case, rng, sec=100 + k, nsec=k)
            raw = serialize_message(m2)
            assert parser.stamp_if_cached(raw) == (100 + k, k)
            ip, n_p, iv, n_v = parser.state_offsets
            assert (n_p, n_v) == (len(m2.position), len(m2.velocity))
            np.testing.assert_array_equal(np.frombuffer(raw, "<f8", n_p, ip), m2.position)
            np.testing.assert_array_equal(np.frombuffer(raw, "<f8", n_v, iv), m2.velocity)
    same = _js(*CASES[-1], rng)
    other_names = _js("", ["k1", "k2", "k3"], 3, 3, 3, rng)  # same lengths, other names
    other_frame = _js("a", ["j1", "j2", "j3"], 3, 3, 3, rng)
    longer = _js("", ["j1", "j2", "j3"], 3, 3, 2, rng)
    assert parser.stamp_if_cached(serialize_message(same)) is not None
    for m in (other_names, other_frame, longer):
        assert parser.stamp_if_cached(serialize_message(m)) is None
    assert parser.stamp_if_cached(b"\x00\x00" + serialize_message(same)[2:]) is None


def test_encode_data_sends_what_was_written_into_the_buffer():
    enc = Float64ArrayEncoder(7, label="stamp")
    data = np.arange(7.0) - 3.5
    enc.buffer[enc.data_offset : enc.data_offset + 56] = data.tobytes()
    m = deserialize_message(enc.encode_data(9, 8), Float64MultiArray)
    np.testing.assert_array_equal(m.data, data)
    assert [(d.label, d.size, d.stride) for d in m.layout.dim] == [("stamp", 9, 8)]
    assert enc.encode_data(9, 8) == enc.encode(data, 9, 8)  # the same bytes as encode
