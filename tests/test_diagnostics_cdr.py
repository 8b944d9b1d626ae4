"""emp_core.io.diagnostics_cdr: the status report's bytes are rclpy's, byte for byte."""

from __future__ import annotations

import random
import struct

import pytest

from emp_core.exceptions import InvalidInputError
from emp_core.io.diagnostics_cdr import DiagnosticRecord, encode_diagnostic_array, utf8_text

pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

_ALPHABET = "ab_z09 :;,.-" + "é€ß" + "😀"  # 1-, 2-, 3- and 4-byte UTF-8 characters


def _text(rng: random.Random) -> str:
    return "".join(rng.choice(_ALPHABET) for _ in range(rng.randrange(0, 10)))


def _report(rng: random.Random):
    """(sec, nanosec, frame_id, records) of a random report."""
    records = []
    for _ in range(rng.randrange(0, 4)):
        values = [(_text(rng), _text(rng)) for _ in range(rng.randrange(0, 6))]
        level = rng.choice((0, 1, 2, 3, 255))
        records.append(DiagnosticRecord(level, _text(rng), _text(rng), _text(rng), values))
    sec = rng.choice((0, 1, 12345, -7, 2**31 - 1, -(2**31)))
    return sec, rng.randrange(0, 10**9), _text(rng), records


def _message(sec, nanosec, frame_id, records) -> DiagnosticArray:
    arr = DiagnosticArray()
    arr.header.stamp.sec, arr.header.stamp.nanosec = sec, nanosec
    arr.header.frame_id = frame_id
    arr.status = [
        DiagnosticStatus(
            level=bytes([r.level]), name=r.name, message=r.message, hardware_id=r.hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in r.values],
        )
        for r in records
    ]  # fmt: skip
    return arr


def _zero_padding(raw: bytes) -> bytes:
    """rclpy's buffer with its alignment padding (left uninitialised by rclpy) zeroed, found
    by walking the message by its own length fields (independent of the encoder)."""
    buf = bytearray(raw)
    pos = 12

    def string() -> None:
        nonlocal pos
        (n,) = struct.unpack_from("<I", buf, pos)
        pos += 4 + n

    def align() -> None:
        nonlocal pos
        while (pos - 4) % 4:
            buf[pos] = 0
            pos += 1

    string()  # frame_id
    align()
    (n_status,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    for _ in range(n_status):
        pos += 1  # level
        for _ in range(3):  # name, message, hardware_id
            align()
            string()
        align()
        (n_values,) = struct.unpack_from("<I", buf, pos)
        pos += 4
        for _ in range(2 * n_values):
            align()
            string()
    assert pos == len(buf)  # no padding after the last field
    return bytes(buf)


def test_bytes_equal_rclpy_over_many_reports():
    rng = random.Random(19)
    for _ in range(400):
        sec, nanosec, frame, records = _report(rng)
        ours = encode_diagnostic_array(sec, nanosec, frame, records)
        theirs = serialize_message(_message(sec, nanosec, frame, records))
        assert ours == _zero_padding(theirs)
        back = deserialize_message(ours, DiagnosticArray)
        assert back == _message(sec, nanosec, frame, records)


@pytest.mark.parametrize(
    "records",
    [
        [],  # no status
        [DiagnosticRecord(0, "", "", "", [])],  # empty strings, no values
        [DiagnosticRecord(2, "n", "m", "h", [("k", "")])],  # ends with an empty string
        [DiagnosticRecord(1, "abc", "abcd", "abcde", [("key", "abc")])],  # lengths 3, 4, 5
        [DiagnosticRecord(1, "x", "y", "z", []), DiagnosticRecord(0, "é", "€", "😀", [])],
    ],
)
def test_edge_layouts_equal_rclpy(records):
    for frame in ("", "a", "abc", "base"):
        ours = encode_diagnostic_array(3, 7, frame, records)
        assert ours == _zero_padding(serialize_message(_message(3, 7, frame, records)))


def test_text_cut_at_nul_as_rclpy_does():
    records = [DiagnosticRecord(0, "a\x00b", "m", "", [("k\x00x", "v")])]
    ours = encode_diagnostic_array(0, 0, "", records)
    assert ours == _zero_padding(serialize_message(_message(0, 0, "", records)))
    assert deserialize_message(ours, DiagnosticArray).status[0].name == "a"


def test_unencodable_text_is_replaced_not_raised():
    # rclpy raises on a lone surrogate; a report must still go out
    with pytest.raises(UnicodeEncodeError):
        serialize_message(_message(0, 0, "", [DiagnosticRecord(0, "\ud800", "", "", [])]))
    raw = encode_diagnostic_array(0, 0, "", [DiagnosticRecord(0, "a\ud800b", "", "", [])])
    assert deserialize_message(raw, DiagnosticArray).status[0].name == "a?b"
    assert utf8_text("x\ud800") == b"x?"


@pytest.mark.parametrize(
    "bad",
    [
        dict(level=256),
        dict(level=-1),
        dict(level=1.0),
        dict(name=3),
        dict(values=[("k", None)]),
    ],
)
def test_bad_fields_are_refused_with_a_clear_error(bad):
    fields = dict(level=0, name="n", message="m", hardware_id="h", values=[("k", "v")])
    fields.update(bad)
    with pytest.raises(InvalidInputError):
        encode_diagnostic_array(0, 0, "", [DiagnosticRecord(**fields)])


@pytest.mark.parametrize("stamp", [(2**31, 0), (0, -1), (0, 2**32)])
def test_stamp_out_of_range_is_refused(stamp):
    with pytest.raises(InvalidInputError):
        encode_diagnostic_array(*stamp, "", [])
