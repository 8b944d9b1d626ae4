"""Hand-rolled CDR codecs for the messages of the 1 kHz torque loop (ROS-free).

rclpy turns every message into Python objects field by field: on a 2-core machine that costs
~15-45 us for a JointState and ~10-20 us per published PoseStamped, more than the controller's
whole computation. The controller therefore subscribes to ``joint_states`` with ``raw=True`` and
publishes pre-serialised bytes (``Publisher.publish(bytes)``), using these codecs.

Format: the ROS 2 default wire format, XCDR1 little endian: a 4-byte encapsulation header
``00 01 00 00``, then the fields in declaration order, each primitive aligned to its size
relative to the end of that header; strings are ``uint32`` length (including the NUL) + bytes +
NUL; sequences are a ``uint32`` count + elements. ``tests/test_cdr.py`` checks every codec
against ``rclpy.serialization`` (byte for byte where rclpy's own buffers are not padded).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

__all__ = [
    "RawJointState",
    "parse_joint_state",
    "JointStateParser",
    "Float64ArrayEncoder",
    "PoseStampedEncoder",
    "TwistStampedEncoder",
    "PoseStampedParser",
    "TwistStampedParser",
    "parse_clock",
]

_HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


def _align(pos: int, n: int) -> int:
    """Next position aligned to ``n`` bytes relative to the end of the encapsulation header."""
    return pos + (-(pos - 4)) % n


def _string(s: str) -> bytes:
    b = s.encode() + b"\x00"
    return _U32.pack(len(b)) + b


@dataclass(frozen=True)
class RawJointState:
    """The fields of a sensor_msgs/JointState that the controller uses.

    Attributes
    ----------
    sec, nanosec : int
        ``header.stamp``.
    names : tuple of str
        Joint names. :class:`JointStateParser` returns the *same* tuple object while the names
        do not change, so ``names is previous_names`` is a valid cheap test.
    position, velocity, effort : ndarray, shape (n,)
        Copies (never views into the message buffer; :class:`JointStateParser`'s fast path
        gives three views of one fresh copy) [rad], [rad/s], [N m]; possibly empty.
    """

    sec: int
    nanosec: int
    names: tuple[str, ...]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]


def _scan(raw: bytes):
    """Full parse: (sec, nanosec, names, name spans, [(offset, count)] of the 3 arrays)."""
    if raw[:2] != _HEADER[:2]:
        raise InvalidInputError(f"unsupported CDR encapsulation {raw[:4].hex()}")
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    (n_frame,) = _U32.unpack_from(raw, 12)
    pos = _align(16 + n_frame, 4)
    (count,) = _U32.unpack_from(raw, pos)
    pos += 4
    names, spans = [], []
    for _ in range(count):
        pos = _align(pos, 4)
        (n,) = _U32.unpack_from(raw, pos)
        if n < 1 or pos + 4 + n > len(raw):
            raise InvalidInputError(f"bad string length {n} at byte {pos} of a JointState")
        names.append(bytes(raw[pos + 4 : pos + 3 + n]).decode())
        spans.append((pos, pos + 4 + n))  # length prefix .. NUL (padding excluded: not zeroed)
        pos += 4 + n
    arrays = []
    for _ in range(3):
        pos = _align(pos, 4)
        (n,) = _U32.unpack_from(raw, pos)
        pos += 4
        if n:
            pos = _align(pos, 8)
        if pos + 8 * n > len(raw):
            raise InvalidInputError(
                f"truncated JointState: {n} doubles at byte {pos} of {len(raw)}"
            )
        arrays.append((pos, n))
        pos += 8 * n
    return sec, nanosec, tuple(names), tuple(spans), tuple(arrays)


def _arrays(raw: bytes, layout) -> list[NDArray[np.float64]]:
    return [
        np.frombuffer(raw, dtype="<f8", count=n, offset=off).copy() if n else np.empty(0)
        for off, n in layout
    ]


def _one_block(layout) -> tuple | None:
    """(offset, count, 3 (start, stop) slices) reading the three arrays as one copy: all of
    them non-empty, 8-byte apart from the first (the counts between them, 4 bytes + padding,
    come along and are not used); None otherwise. One ``frombuffer`` and copy instead of
    three: ~3 us instead of ~10 us a message."""
    off0 = layout[0][0]
    if any(n == 0 or (off - off0) % 8 for off, n in layout):
        return None
    slices = tuple(((off - off0) // 8, (off - off0) // 8 + n) for off, n in layout)
    return (off0, slices[-1][1], *slices)


def parse_joint_state(raw: bytes) -> RawJointState:
    """Decode a CDR-serialised sensor_msgs/JointState.

    Raises
    ------
    InvalidInputError
        Not little-endian CDR, or truncated / inconsistent lengths.
    """
    try:
        sec, nanosec, names, _, layout = _scan(raw)
    except struct.error as exc:
        raise InvalidInputError(f"truncated JointState ({len(raw)} bytes): {exc}") from exc
    p, v, e = _arrays(raw, layout)
    return RawJointState(sec, nanosec, names, p, v, e)


class JointStateParser:
    """:func:`parse_joint_state` with a fast path for a stream whose layout does not change.

    The byte layout of a JointState depends only on the message length, the frame id length and
    the names. When those match the previous message (the name strings are compared on the raw
    bytes, padding excluded), the arrays are read at the cached offsets.
    """

    def __init__(self) -> None:
        self._len = -1
        self._n_frame = -1
        self._spans: tuple[tuple[int, int], ...] = ()
        self._key = b""
        self._names: tuple[str, ...] = ()
        self._layout: tuple[tuple[int, int], ...] = ()
        self._block: tuple | None = None
        self._names_range = (0, 0)
        self._names_raw = b""
        self._state_offsets = (0, 0, 0, 0)

    def parse(self, raw: bytes) -> RawJointState:
        """Decode one message (see :func:`parse_joint_state`)."""
        fast = self._fast(raw)
        if fast is not None:
            return RawJointState(fast[0], fast[1], self._names, fast[2], fast[3], fast[4])
        return self._full(raw)

    def parse_state(
        self, raw: bytes
    ) -> tuple[int, int, tuple[str, ...], NDArray[np.float64], NDArray[np.float64]]:
        """(sec, nanosec, names, position, velocity) of one message: :meth:`parse` without
        building a :class:`RawJointState` (the controller's tick). Raises as :meth:`parse`."""
        fast = self._fast(raw)
        if fast is None:
            js = self._full(raw)
            return js.sec, js.nanosec, js.names, js.position, js.velocity
        return fast[0], fast[1], self._names, fast[2], fast[3]

    @property
    def names(self) -> tuple[str, ...]:
        """The names of the cached layout (the tuple :meth:`parse` returns for it)."""
        return self._names

    @property
    def state_offsets(self) -> tuple[int, int, int, int]:
        """(byte offset, count) of the positions, then of the velocities, in the cached layout
        (little-endian doubles; (0, 0, 0, 0) before the first message)."""
        return self._state_offsets

    def stamp_if_cached(self, raw: bytes) -> tuple[int, int] | None:
        """(sec, nanosec) when ``raw`` has the cached layout -- the length, frame id and names
        of the last message :meth:`parse` decoded in full (:attr:`names`), so its arrays are
        at :attr:`state_offsets` --, else None (decode it with :meth:`parse`)."""
        return self._same_layout(raw)

    def _same_layout(self, raw: bytes):
        """(sec, nanosec) when ``raw`` has the cached layout, else None."""
        if len(raw) != self._len or raw[:2] != _HEADER[:2]:
            return None
        sec, nanosec = _STAMP.unpack_from(raw, 4)
        (n_frame,) = _U32.unpack_from(raw, 12)
        if n_frame != self._n_frame:
            return None
        # the names' whole byte range first (one comparison); the spans without the padding
        # between them (not zeroed by every writer) only when that differs
        a, b = self._names_range
        if raw[a:b] != self._names_raw:
            if b"".join([raw[a:b] for a, b in self._spans]) != self._key:
                return None
            self._names_raw = raw[a:b]
        return sec, nanosec

    def _fast(self, raw: bytes):
        """(sec, nanosec, p, v, e) when ``raw`` has the cached layout, else None."""
        stamp = self._same_layout(raw)
        if stamp is None:
            return None
        sec, nanosec = stamp
        block = self._block
        if block is None:
            p, v, e = _arrays(raw, self._layout)
        else:
            off, count, (a0, b0), (a1, b1), (a2, b2) = block
            x = np.frombuffer(raw, dtype="<f8", count=count, offset=off).copy()
            p, v, e = x[a0:b0], x[a1:b1], x[a2:b2]
        return sec, nanosec, p, v, e

    def _full(self, raw: bytes) -> RawJointState:
        """Full decode; caches the layout for :meth:`_fast`."""
        try:
            sec, nanosec, names, spans, layout = _scan(raw)
        except struct.error as exc:
            raise InvalidInputError(f"truncated JointState ({len(raw)} bytes): {exc}") from exc
        self._len = len(raw)
        (self._n_frame,) = _U32.unpack_from(raw, 12)
        self._spans = spans
        self._key = b"".join([raw[a:b] for a, b in spans])
        self._names_range = (spans[0][0], spans[-1][1]) if spans else (0, 0)
        self._names_raw = raw[self._names_range[0] : self._names_range[1]]
        self._names = names
        self._layout = layout
        self._block = _one_block(layout)
        self._state_offsets = (*layout[0], *layout[1])
        p, v, e = _arrays(raw, layout)
        return RawJointState(sec, nanosec, names, p, v, e)


class Float64ArrayEncoder:
    """std_msgs/Float64MultiArray with a one-dimension layout whose ``label`` tags it.

    ``encode(data, size, stride)`` fills ``layout.dim[0].size/stride`` (the lockstep answer tag
    ``label="stamp"``: size = sec, stride = nanosec) and ``data`` (n doubles).
    """

    def __init__(self, n: int, label: str = "stamp") -> None:
        head = bytearray(_HEADER)
        head += _U32.pack(1) + _string(label)
        head += b"\x00" * ((-(len(head) - 4)) % 4)
        self._dims_at = len(head)
        head += b"\x00" * 12  # size, stride, data_offset (0)
        head += b"\x00" * ((-(len(head) - 4)) % 4)
        head += _U32.pack(n)
        head += b"\x00" * ((-(len(head) - 4)) % 8)
        self._data_at = len(head)
        self._buf = bytearray(head + b"\x00" * (8 * n))
        self._n = n
        self._dims = struct.Struct("<II")
        self._doubles = struct.Struct(f"<{n}d")

    def encode(self, data: NDArray[np.float64], size: int, stride: int) -> bytes:
        """Serialised message (new bytes object) for ``data`` (n,) and the tag."""
        buf = self._buf
        self._dims.pack_into(buf, self._dims_at, size, stride)
        buf[self._data_at :] = data.astype("<f8", copy=False).tobytes()
        return bytes(buf)

    @property
    def buffer(self) -> bytearray:
        """The message buffer :meth:`encode_data` sends: its n doubles (little-endian) start at
        byte :attr:`data_offset` (a compiled step can write its result there)."""
        return self._buf

    @property
    def data_offset(self) -> int:
        """Byte offset of the data in :attr:`buffer`."""
        return self._data_at

    def encode_data(self, size: int, stride: int) -> bytes:
        """Serialised message (new bytes object) with the data now in :attr:`buffer` (as
        :meth:`encode` left it, or written there) and the tag."""
        buf = self._buf
        self._dims.pack_into(buf, self._dims_at, size, stride)
        return bytes(buf)


class _StampedEncoder:
    """Header (stamp, frame_id) + ``n`` doubles: PoseStamped (7) and TwistStamped (6)."""

    def __init__(self, frame_id: str, n: int) -> None:
        head = bytearray(_HEADER) + b"\x00" * 8 + _string(frame_id)
        head += b"\x00" * ((-(len(head) - 4)) % 8)
        self._data_at = len(head)
        self._buf = bytearray(head + b"\x00" * (8 * n))
        self.frame_id = frame_id

    def encode(self, sec: int, nanosec: int, values: NDArray[np.float64]) -> bytes:
        buf = self._buf
        _STAMP.pack_into(buf, 4, sec, nanosec)
        buf[self._data_at :] = values.astype("<f8", copy=False).tobytes()
        return bytes(buf)


class PoseStampedEncoder(_StampedEncoder):
    """geometry_msgs/PoseStamped: ``encode(sec, nanosec, pose)``.

    pose (7,) = (x, y, z, qx, qy, qz, qw) [m].
    """

    def __init__(self, frame_id: str) -> None:
        super().__init__(frame_id, 7)


class TwistStampedEncoder(_StampedEncoder):
    """geometry_msgs/TwistStamped: ``encode(sec, nanosec, twist)``.

    twist (6,) = (v [m/s], w [rad/s]).
    """

    def __init__(self, frame_id: str) -> None:
        super().__init__(frame_id, 6)


def parse_clock(raw: bytes) -> tuple[int, int]:
    """(sec, nanosec) of a CDR-serialised rosgraph_msgs/Clock (or any message that starts
    with a builtin_interfaces/Time).

    Raises
    ------
    InvalidInputError
        Not little-endian CDR, or truncated.
    """
    if raw[:2] != _HEADER[:2] or len(raw) < 12:
        raise InvalidInputError(f"not a little-endian CDR Clock ({len(raw)} bytes)")
    sec, nanosec = _STAMP.unpack_from(raw, 4)
    return sec, nanosec


class _StampedParser:
    """Header (stamp, frame_id) + ``n`` doubles: the decoder of PoseStamped and TwistStamped."""

    def __init__(self, n: int, what: str) -> None:
        self._n, self._what = n, what
        self._values = struct.Struct(f"<{n}d")
        self._frame_raw = b""
        self._frame = ""

    def parse(self, raw: bytes) -> tuple[int, int, str, NDArray[np.float64]]:
        """One message: (sec, nanosec, frame_id, values (n,)) -- a new array, unchecked.

        Raises
        ------
        InvalidInputError
            Not little-endian CDR, or truncated.
        """
        sec, nanosec, at = self._header(raw)
        return sec, nanosec, self._frame, np.frombuffer(raw, "<f8", self._n, at).copy()

    def parse_values(self, raw: bytes) -> tuple[int, int, str, tuple[float, ...]]:
        """:meth:`parse` with the values as a tuple of ``n`` floats (for a caller that reads
        them one by one: no array). Raises as :meth:`parse`."""
        sec, nanosec, at = self._header(raw)
        return sec, nanosec, self._frame, self._values.unpack_from(raw, at)

    def _header(self, raw: bytes) -> tuple[int, int, int]:
        """(sec, nanosec, offset of the values) of one message; keeps its frame id."""
        what, nv = self._what, self._n
        if raw[:2] != _HEADER[:2]:
            raise InvalidInputError(f"unsupported CDR encapsulation {bytes(raw[:4]).hex()}")
        try:
            sec, nanosec = _STAMP.unpack_from(raw, 4)
            (n,) = _U32.unpack_from(raw, 12)
        except struct.error as exc:
            raise InvalidInputError(f"truncated {what} ({len(raw)} bytes)") from exc
        at = _align(16 + n, 8)
        if n < 1 or at + 8 * nv > len(raw):
            raise InvalidInputError(f"truncated {what} ({len(raw)} bytes, frame id of {n})")
        frame_raw = raw[16 : 15 + n]
        if frame_raw != self._frame_raw:
            self._frame_raw = bytes(frame_raw)
            self._frame = self._frame_raw.decode(errors="replace")
        return sec, nanosec, at


class PoseStampedParser(_StampedParser):
    """geometry_msgs/PoseStamped: ``parse(raw) -> (sec, nanosec, frame_id, pose)``.

    pose (7,) = (x, y, z, qx, qy, qz, qw) [m]. The frame id is decoded once while its bytes
    do not change (the same ``str`` object is returned).
    """

    def __init__(self) -> None:
        super().__init__(7, "PoseStamped")


class TwistStampedParser(_StampedParser):
    """geometry_msgs/TwistStamped: ``parse(raw) -> (sec, nanosec, frame_id, twist)``.

    twist (6,) = (v [m/s], w [rad/s]), in the frame ``frame_id``.
    """

    def __init__(self) -> None:
        super().__init__(6, "TwistStamped")
