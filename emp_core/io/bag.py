"""rosbag2 (MCAP) bag files: write, read, inspect and verify, without rclpy.

A bag is a rosbag2 *directory* holding ``metadata.yaml`` and one ``<name>.mcap`` file, written
with :mod:`rosbags` (message definitions from the ``Stores.ROS2_JAZZY`` type store, metadata
version 9 as written by Jazzy's rosbag2). ``ros2 bag info <dir>``, ``ros2 bag play <dir>`` and
Foxglove (open the ``.mcap`` file) read it. Readers also accept a bare ``.mcap`` file.

Messages are stored as serialized CDR bytes, exactly as received from the middleware (a
``raw=True`` subscription): never re-serialise them with ``rclpy.serialization`` (it pads
messages that have empty float64 arrays, e.g. a ``JointState`` without efforts).

Integrity: :class:`BagWriter` stores a CRC-32 of every MCAP chunk (the standard MCAP field,
which ``rosbags`` leaves at 0), so flipped bytes anywhere in the message data are detected on
reading. A reader raises :class:`BagError` -- with the bag path and what is wrong -- for a
missing, truncated or corrupted bag, for a chunk CRC mismatch, and when the number of messages
in the file disagrees with ``metadata.yaml``. Payload corruption in bags written by other tools
without chunk CRCs can only be caught by :func:`verify_bag` (which deserializes every message).

Timestamps are integer nanoseconds (the recorder's receive time, on its ROS clock).
"""

from __future__ import annotations

import binascii
import functools
import struct
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from emp_core.exceptions import EmpError

__all__ = [
    "BagError",
    "QosSpec",
    "BagTopic",
    "BagInfo",
    "BagMessage",
    "BagWriter",
    "BagReader",
    "read_bag_info",
    "verify_bag",
    "serialize_message",
    "deserialize_message",
    "is_known_msgtype",
]

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER = 0x02
_OP_CHUNK = 0x06
_RELIABILITY = ("reliable", "best_effort")
_DURABILITY = ("volatile", "transient_local")
_HISTORY = ("keep_last", "keep_all")


class BagError(EmpError):
    """A bag cannot be written or read: missing, truncated, corrupted, or inconsistent.

    The message names the bag path and the problem in one line, fit for a command line tool.
    """


@dataclass(frozen=True)
class QosSpec:
    """The QoS a publisher offered on a recorded topic (stored in ``metadata.yaml``).

    Parameters
    ----------
    reliability : {"reliable", "best_effort"}
    durability : {"volatile", "transient_local"}
    history : {"keep_last", "keep_all"}
    depth : int
        History depth (>= 0; 0 with ``keep_all``).
    """

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 10

    def __post_init__(self) -> None:
        if self.reliability not in _RELIABILITY:
            raise BagError(
                f"QoS reliability must be one of {_RELIABILITY}, got {self.reliability!r}"
            )
        if self.durability not in _DURABILITY:
            raise BagError(f"QoS durability must be one of {_DURABILITY}, got {self.durability!r}")
        if self.history not in _HISTORY:
            raise BagError(f"QoS history must be one of {_HISTORY}, got {self.history!r}")
        if not isinstance(self.depth, int) or self.depth < 0:
            raise BagError(f"QoS depth must be an integer >= 0, got {self.depth!r}")


@dataclass(frozen=True)
class BagTopic:
    """One topic of a bag.

    Parameters
    ----------
    name : str
        Absolute topic name, e.g. ``"/joint_states"``.
    msgtype : str
        ROS 2 type name, e.g. ``"sensor_msgs/msg/JointState"``.
    message_count : int
        Number of messages on the topic.
    offered_qos : tuple of QosSpec
        QoS offered by the recorded publishers (may be empty).
    """

    name: str
    msgtype: str
    message_count: int
    offered_qos: tuple[QosSpec, ...] = ()


@dataclass(frozen=True)
class BagInfo:
    """Summary of a bag.

    Parameters
    ----------
    path : Path
        The bag directory (or ``.mcap`` file).
    topics : tuple of BagTopic
        Sorted by topic name.
    message_count : int
        Total number of messages.
    start_ns, end_ns : int
        Timestamps [ns] of the first and last message (both 0 for an empty bag).
    """

    path: Path
    topics: tuple[BagTopic, ...]
    message_count: int
    start_ns: int
    end_ns: int

    @property
    def duration_s(self) -> float:
        """Time between the first and the last message [s]."""
        return (self.end_ns - self.start_ns) * 1e-9

    def topic(self, name: str) -> BagTopic:
        """The topic called ``name``; raises :class:`BagError` if the bag has none."""
        for item in self.topics:
            if item.name == name:
                return item
        raise BagError(f"{self.path}: no topic {name!r} (topics: {[t.name for t in self.topics]})")


@dataclass(frozen=True)
class BagMessage:
    """One stored message.

    Parameters
    ----------
    topic : str
    msgtype : str
    timestamp_ns : int
        Receive time [ns].
    data : bytes
        CDR-serialized message (with its 4-byte encapsulation header).
    """

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


@functools.cache
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def is_known_msgtype(msgtype: str) -> bool:
    """Whether the Jazzy type store knows ``msgtype`` (``"pkg/msg/Type"``): it can be stored."""
    return msgtype in _typestore().fielddefs


def _check_msgtype(msgtype: str) -> None:
    if not isinstance(msgtype, str) or not is_known_msgtype(msgtype):
        raise BagError(
            f"unknown message type {msgtype!r}: expected a ROS 2 Jazzy type such as "
            "'sensor_msgs/msg/JointState'"
        )


def serialize_message(msg: Any, msgtype: str) -> bytes:
    """Serialize a ``rosbags`` message object to CDR bytes (what a raw subscription receives)."""
    _check_msgtype(msgtype)
    return bytes(_typestore().serialize_cdr(msg, msgtype))


def deserialize_message(data: bytes, msgtype: str) -> Any:
    """Deserialize CDR bytes to a ``rosbags`` message object (fields as attributes, arrays numpy).

    Raises :class:`BagError` when the bytes do not decode as ``msgtype``.
    """
    _check_msgtype(msgtype)
    try:
        return _typestore().deserialize_cdr(bytes(data), msgtype)
    except Exception as exc:  # noqa: BLE001 - any decoding failure means bad bytes
        raise BagError(f"bytes do not decode as {msgtype}: {type(exc).__name__}: {exc}") from exc


def _qos_to_rosbags(spec: QosSpec) -> Any:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)
    return Qos(
        history=QosHistory[spec.history.upper()],
        depth=spec.depth,
        reliability=QosReliability[spec.reliability.upper()],
        durability=QosDurability[spec.durability.upper()],
        deadline=zero,
        lifespan=zero,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=zero,
        avoid_ros_namespace_conventions=False,
    )


def _qos_from_rosbags(qos: Any) -> QosSpec | None:
    """Convert a ``rosbags`` Qos; ``None`` for values we do not model (system default...)."""
    try:
        return QosSpec(
            reliability=qos.reliability.name.lower(),
            durability=qos.durability.name.lower(),
            history=qos.history.name.lower(),
            depth=int(qos.depth),
        )
    except BagError:
        return None


def _patch_chunk_crcs(mcap_path: Path) -> None:
    """Fill in the ``uncompressed_crc`` of every uncompressed chunk of an MCAP file.

    MCAP record: opcode (u8), body length (u64), body. Chunk body: message start and end time
    (u64, u64), uncompressed size (u64), uncompressed CRC-32 (u32), compression (u32 length +
    UTF-8), records length (u64), records. A CRC of 0 means "not computed".
    """
    with mcap_path.open("r+b") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        pos = len(_MCAP_MAGIC)
        while pos + 9 <= size - len(_MCAP_MAGIC):
            fh.seek(pos)
            op, length = struct.unpack("<BQ", fh.read(9))
            if op == _OP_FOOTER:
                break
            if op == _OP_CHUNK:
                body = pos + 9
                fh.seek(body + 24)
                (crc_stored,) = struct.unpack("<I", fh.read(4))
                (comp_len,) = struct.unpack("<I", fh.read(4))
                compression = fh.read(comp_len)
                (records_len,) = struct.unpack("<Q", fh.read(8))
                if crc_stored == 0 and compression == b"":
                    crc = 0
                    remaining = records_len
                    while remaining:
                        block = fh.read(min(remaining, 1 << 20))
                        if not block:
                            raise BagError(f"{mcap_path}: chunk runs past the end of the file")
                        crc = binascii.crc32(block, crc)
                        remaining -= len(block)
                    fh.seek(body + 24)
                    fh.write(struct.pack("<I", crc))
            pos += 9 + length


class BagWriter:
    """Write a rosbag2 MCAP bag directory.

    Parameters
    ----------
    path : str or Path
        Bag directory to create. Must not exist (bags are never overwritten).

    Use as a context manager, or call :meth:`close` yourself: the MCAP summary, the chunk CRCs
    and ``metadata.yaml`` are written on close; a bag that was never closed is unreadable. On an
    exception inside the ``with`` block the partial bag is still closed (and so readable).

    Examples
    --------
    >>> with BagWriter("out_bag") as bag:                     # doctest: +SKIP
    ...     bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    ...     bag.write("/joint_states", stamp_ns, raw_bytes)
    """

    def __init__(self, path: str | Path) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already: bags are never overwritten")
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, Any] = {}
        self._counts: dict[str, int] = {}
        self._closed = False
        try:
            self._writer.open()
        except Exception as exc:  # noqa: BLE001 - permissions, disk...
            raise BagError(f"cannot create bag {self.path}: {exc}") from exc

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(self._counts.values())

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic (a copy)."""
        return dict(self._counts)

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[QosSpec] = ()) -> None:
        """Declare a topic before writing to it.

        Parameters
        ----------
        topic : str
            Absolute topic name (starts with ``/``).
        msgtype : str
            ``"pkg/msg/Type"`` known to the Jazzy type store.
        offered_qos : sequence of QosSpec
            QoS of the recorded publishers (``ros2 bag play`` uses it).
        """
        if self._closed:
            raise BagError(f"{self.path}: bag is closed")
        if not isinstance(topic, str) or not topic.startswith("/"):
            raise BagError(f"topic must be an absolute name starting with '/', got {topic!r}")
        if topic in self._connections:
            raise BagError(f"{self.path}: topic {topic!r} was added already")
        _check_msgtype(msgtype)
        qos = [_qos_to_rosbags(q) for q in offered_qos]
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=_typestore(), offered_qos_profiles=qos
        )
        self._counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | bytearray | memoryview) -> None:
        """Append one serialized message.

        Parameters
        ----------
        topic : str
            A topic declared with :meth:`add_topic`.
        timestamp_ns : int
            Receive time [ns], >= 0.
        data : bytes-like
            CDR-serialized message, stored unchanged.
        """
        if self._closed:
            raise BagError(f"{self.path}: bag is closed")
        connection = self._connections.get(topic)
        if connection is None:
            raise BagError(f"{self.path}: topic {topic!r} was not added (call add_topic first)")
        if not isinstance(timestamp_ns, int) or timestamp_ns < 0:
            raise BagError(f"timestamp must be an integer number of ns >= 0, got {timestamp_ns!r}")
        self._writer.write(connection, timestamp_ns, bytes(data))
        self._counts[topic] += 1

    def close(self) -> BagInfo:
        """Finish the bag (summary, CRCs, ``metadata.yaml``) and return its summary. Idempotent."""
        if not self._closed:
            self._closed = True
            try:
                self._writer.close()
                for mcap in self.path.glob("*.mcap"):
                    _patch_chunk_crcs(mcap)
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001
                raise BagError(f"cannot finish bag {self.path}: {exc}") from exc
        return read_bag_info(self.path)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _bag_error(path: Path, exc: BaseException) -> BagError:
    if isinstance(exc, BagError):
        return exc
    if isinstance(exc, FileNotFoundError):
        if path.is_dir():
            return BagError(
                f"{path}: not a complete rosbag2 bag (no metadata.yaml: the recording was not "
                "closed cleanly, or this is not a bag directory)"
            )
        return BagError(f"{path}: no such bag")
    detail = str(exc).strip().rstrip(".") or type(exc).__name__
    return BagError(f"{path}: corrupted or truncated bag ({detail})")


class BagReader:
    """Read a rosbag2 bag directory (or a bare ``.mcap`` file).

    Parameters
    ----------
    path : str or Path

    Raises
    ------
    BagError
        The bag is missing, truncated, corrupted, or not a rosbag2 bag.

    Use as a context manager. :meth:`messages` streams messages in timestamp order; reading
    to the end also checks the per-topic counts against the bag's metadata.
    """

    def __init__(self, path: str | Path) -> None:
        from rosbags.rosbag2 import Reader

        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        try:
            self._reader = Reader(self.path)
            self._reader.open()
            self.info = self._make_info()
        except Exception as exc:  # noqa: BLE001 - rosbags raises many types on bad files
            raise _bag_error(self.path, exc) from exc

    def _make_info(self) -> BagInfo:
        topics = []
        for name, info in sorted(self._reader.topics.items()):
            if info.msgtype is None:
                raise BagError(f"{self.path}: topic {name!r} has several message types")
            qos: list[QosSpec] = []
            for conn in info.connections:
                for item in getattr(conn.ext, "offered_qos_profiles", []):
                    spec = _qos_from_rosbags(item)
                    if spec is not None:
                        qos.append(spec)
            topics.append(BagTopic(name, info.msgtype, int(info.msgcount), tuple(qos)))
        count = int(self._reader.message_count)
        start = int(self._reader.start_time) if count else 0
        end = int(self._reader.end_time) - 1 if count else 0
        return BagInfo(self.path, tuple(topics), count, start, end)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Stream messages in timestamp order.

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics (all by default). Unknown names raise :class:`BagError`.

        Raises
        ------
        BagError
            On a corrupted chunk (CRC mismatch, bad record), or, once the stream is exhausted,
            when a topic holds fewer or more messages than the metadata says (truncated bag).
        """
        wanted = None if topics is None else set(topics)
        known = {t.name for t in self.info.topics}
        if wanted is not None and (unknown := sorted(wanted - known)):
            raise BagError(f"{self.path}: no topic(s) {unknown} (topics: {sorted(known)})")
        connections = [
            c for c in self._reader.connections if wanted is None or c.topic in wanted
        ]
        if not connections:
            return
        expected = {t.name: t.message_count for t in self.info.topics}
        seen = dict.fromkeys((c.topic for c in connections), 0)
        try:
            for conn, stamp, data in self._reader.messages(connections=connections):
                seen[conn.topic] += 1
                yield BagMessage(conn.topic, conn.msgtype, int(stamp), bytes(data))
        except Exception as exc:  # noqa: BLE001
            raise _bag_error(self.path, exc) from exc
        for name, count in seen.items():
            if count != expected[name]:
                raise BagError(
                    f"{self.path}: topic {name} holds {count} messages but the metadata says "
                    f"{expected[name]} (truncated or inconsistent bag)"
                )

    def close(self) -> None:
        """Close the file. Idempotent."""
        if getattr(self, "_reader", None) is not None and self._reader.is_open:
            self._reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def read_bag_info(path: str | Path) -> BagInfo:
    """Summary of a bag (topics, types, counts, time span) from its metadata; raises BagError."""
    with BagReader(path) as reader:
        return reader.info


def verify_bag(path: str | Path, *, deserialize: bool = True) -> BagInfo:
    """Read every message of a bag and check it; return the summary.

    Checks chunk CRCs, per-topic counts against the metadata, non-decreasing timestamps per
    topic, and (``deserialize=True``) that every message decodes as its type.

    Raises
    ------
    BagError
        Naming the bag and the first problem found.
    """
    with BagReader(path) as reader:
        last: dict[str, int] = {}
        for msg in reader.messages():
            if msg.timestamp_ns < last.get(msg.topic, 0):
                raise BagError(f"{reader.path}: timestamps go backwards on {msg.topic}")
            last[msg.topic] = msg.timestamp_ns
            if deserialize:
                try:
                    deserialize_message(msg.data, msg.msgtype)
                except BagError as exc:
                    raise BagError(
                        f"{reader.path}: corrupted message on {msg.topic} at "
                        f"t={msg.timestamp_ns} ns ({exc})"
                    ) from exc
        return reader.info
