"""Hand-rolled CDR encoder of ``diagnostic_msgs/DiagnosticArray`` (ROS-free).

A node's status report (:class:`emp_ros.common.StatusReporter`) carries ~60 key/value
strings. Built as rclpy message objects (one ``KeyValue`` per value, each field set through a
type-checking property) and serialised by ``rclpy.serialization.serialize_message``, one
report cost the policy node ~1.8 ms of its control thread on a loaded 2-core machine, five
times a second. :func:`encode_diagnostic_array` writes the same bytes from plain Python
values: :class:`DiagnosticRecord` tuples.

Format (the ROS 2 default wire format, XCDR1 little endian; see :mod:`emp_core.io.cdr`)::

    00 01 00 00                              encapsulation (CDR_LE)
    int32 sec, uint32 nanosec, string frame_id          std_msgs/Header
    uint32 n, then n times:                             DiagnosticStatus[]
        octet level, string name, string message, string hardware_id,
        uint32 m, then m times: string key, string value     KeyValue[]

A string is a ``uint32`` length (UTF-8 bytes + 1) aligned to 4 bytes relative to the end of
the encapsulation header, its UTF-8 bytes and a NUL. Padding is written as zeros (rclpy leaves
it uninitialised) and nothing follows the last string's NUL, as in rclpy's buffers. Text is
cut at its first NUL character, as rclpy's C conversion does; text that is not encodable as
UTF-8 (lone surrogates, on which rclpy raises ``UnicodeEncodeError``) is written with the
offending characters replaced by ``?`` -- a report must still go out.
``tests/test_diagnostics_cdr.py`` checks the bytes against ``serialize_message``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable, Sequence
from typing import NamedTuple

from emp_core.exceptions import InvalidInputError

__all__ = ["DiagnosticRecord", "encode_diagnostic_array", "utf8_text"]

_HEAD = struct.Struct("<4siII")  # encapsulation, sec, nanosec, frame_id length
_U32 = struct.Struct("<I")
_ZEROS = (b"", b"\x00", b"\x00\x00", b"\x00\x00\x00")  # padding of 0..3 bytes
# a string's NUL and the zeros after it, by its length (text + NUL) % 4, when the next field
# is 4-aligned (a string, a count): every string but the last one of a status
_NUL_PAD = (b"\x00", b"\x00\x00\x00\x00", b"\x00\x00\x00", b"\x00\x00")
_CACHE_SIZE = 4096  # strings kept encoded (keys, names: the same in every report)


class DiagnosticRecord(NamedTuple):
    """One ``diagnostic_msgs/DiagnosticStatus`` as plain values.

    Attributes
    ----------
    level : int
        0 OK, 1 WARN, 2 ERROR, 3 STALE (the message's ``byte``; 0..255).
    name, message, hardware_id : str
    values : sequence of (str, str)
        The ``KeyValue`` pairs (key, value), in order.
    """

    level: int
    name: str
    message: str
    hardware_id: str
    values: Sequence[tuple[str, str]]


def utf8_text(s: str) -> bytes:
    """``s`` as the bytes of a CDR string's text (UTF-8, cut at the first NUL; characters that
    UTF-8 cannot encode replaced by ``?``)."""
    try:
        b = s.encode()
    except UnicodeEncodeError:
        b = s.encode(errors="replace")
    except AttributeError:
        raise InvalidInputError(f"expected a str, got {type(s).__name__}") from None
    if b"\x00" in b:
        b = b[: b.index(b"\x00")]
    return b


class _Careful(Exception):
    """A text the fast path does not write (not a str, a NUL, not UTF-8 encodable)."""


def _chunk(b: bytes) -> bytes:
    """A string of text ``b`` followed by a 4-aligned field: length, text, NUL, zeros."""
    n = len(b) + 1
    return _U32.pack(n) + b + _NUL_PAD[n % 4]


_encoded: dict[str, bytes] = {}


def _cached(s: str) -> bytes:
    """:func:`_chunk` of ``s``, kept for the next report (a status' keys and names repeat)."""
    c = _encoded.get(s)
    if c is None:
        if not isinstance(s, str):
            raise _Careful
        b = s.encode()  # UnicodeEncodeError: the careful path
        if b"\x00" in b:
            raise _Careful
        if len(_encoded) >= _CACHE_SIZE:
            _encoded.clear()
        c = _encoded[s] = _chunk(b)
    return c


def _parts(
    frame: bytes, statuses: list[DiagnosticRecord], text: Callable[[str], bytes] | None
) -> list[bytes]:
    """The message's pieces; ``text``: the careful conversion, None: the fast one (raises
    :class:`_Careful` or ``UnicodeEncodeError`` on what it does not write)."""
    chunk = _cached if text is None else (lambda s: _chunk(text(s)))
    parts = [_ZEROS[-(17 + len(frame)) % 4], _U32.pack(len(statuses))]
    append = parts.append
    end = 0  # (message length - 4) % 4 before a status' level octet
    for level, name, message, hardware_id, values in statuses:
        if not (isinstance(level, int) and 0 <= level <= 255):
            raise InvalidInputError(f"status level must be an int in 0..255, got {level!r}")
        append(bytes((level,)) + _ZEROS[-(end + 1) % 4])  # an octet: no alignment before it
        append(chunk(name))
        if text is None:
            if not (type(message) is str and type(hardware_id) is str):
                raise _Careful
            b, h = message.encode(), hardware_id.encode()
            if b"\x00" in b or b"\x00" in h:
                raise _Careful
            append(_chunk(b))
            append(_chunk(h))
        else:
            append(chunk(message))
            append(chunk(hardware_id))
        pairs = list(values)
        append(_U32.pack(len(pairs)))
        end = 0
        for key, value in pairs:
            append(chunk(key))
            if text is None:
                if type(value) is not str:
                    raise _Careful
                b = value.encode()
                if b"\x00" in b:
                    raise _Careful
            else:
                b = text(value)
            n = len(b) + 1
            append(_U32.pack(n) + b + _NUL_PAD[n % 4])
            end = n % 4
        if end:  # no zeros after the status' last string: an octet or the end follows
            parts[-1] = parts[-1][: end - 4]
    return parts


def encode_diagnostic_array(
    sec: int, nanosec: int, frame_id: str, statuses: Iterable[DiagnosticRecord]
) -> bytes:
    """The CDR bytes of a ``DiagnosticArray`` stamped ``sec`` / ``nanosec`` (int32 / uint32)
    in ``frame_id`` with ``statuses`` (:class:`DiagnosticRecord`; a status' fields in the
    message's order), as ``rclpy.serialization.serialize_message`` writes them.

    Raises
    ------
    InvalidInputError
        A level outside 0..255, a stamp outside int32 / uint32, a text that is not a ``str``.
    """
    statuses = list(statuses)
    frame = utf8_text(frame_id)
    try:
        head = _HEAD.pack(b"\x00\x01\x00\x00", sec, nanosec, len(frame) + 1)
    except struct.error as exc:
        raise InvalidInputError(f"stamp ({sec!r}, {nanosec!r}) out of range: {exc}") from None
    try:
        parts = _parts(frame, statuses, None)
    except (_Careful, UnicodeEncodeError):
        parts = _parts(frame, statuses, utf8_text)
    return head + frame + b"\x00" + b"".join(parts)
