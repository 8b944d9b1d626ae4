"""Bags: rosbag2 MCAP I/O (emp_core.io.bag), and emp-record / emp-play with real processes.

ROS-free part: write/read round trip (bytes, counts, QoS, metadata.yaml), input checks,
truncated and corrupted bags raise BagError, the CLIs fail in one line.
ROS part (one recording shared by the module): a test client publishes raw messages, the
recorder (types discovered from the graph) writes them; the player replays the bag into the
test client at rate 1 (counts, identical bytes, max lag) and rate 4 (duration, topic subset).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.typesys import Stores, get_typestore

from emp_core.io.bag import (
    BagError,
    BagReader,
    BagWriter,
    QosSpec,
    deserialize_message,
    read_bag_info,
    serialize_message,
    verify_bag,
)
from emp_ros.testing import REPO_ROOT, NodeProcess, TestClient, unique_domain_id, wait_until

TS = get_typestore(Stores.ROS2_JAZZY)
JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
STRING = "std_msgs/msg/String"
N_JOINT_STATES = 1000  # at 500 Hz: 2 s
N_POSES = 50  # at 25 Hz, the object moving along x
JOINT_PERIOD_S = 0.002
# Replay timing tolerances. Quiet machine: max lag 4-8 ms. With other jobs on the 2 cores a
# process is sometimes descheduled for tens of ms (seen: max 79 ms, p99 68 ms), so the max is
# bounded loosely and the median tightly.
MAX_LAG_S = 0.25
MEDIAN_LAG_S = 0.010
SPEED_RTOL = 0.10  # playback speed (bag time per wall time), robust estimate, vs --rate


def stamp(t_s: float):
    sec = int(t_s)
    return TS.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t_s - sec) * 1e9)))


def joint_state_bytes(i: int) -> bytes:
    """A 7-joint state without efforts (the case rclpy's serialize_message pads)."""
    msg = TS.types[JOINT_STATE](
        header=TS.types["std_msgs/msg/Header"](stamp=stamp(i * JOINT_PERIOD_S), frame_id=""),
        name=[f"fr3_joint{k}" for k in range(1, 8)],
        position=np.linspace(-1.0, 1.0, 7) + 1e-3 * i,
        velocity=np.full(7, 0.01 * i),
        effort=np.zeros(0),
    )
    return serialize_message(msg, JOINT_STATE)


def pose_bytes(i: int) -> bytes:
    msg = TS.types[POSE_STAMPED](
        header=TS.types["std_msgs/msg/Header"](stamp=stamp(i * 0.04), frame_id="fr3_link0"),
        pose=TS.types["geometry_msgs/msg/Pose"](
            position=TS.types["geometry_msgs/msg/Point"](x=0.5 + 0.002 * i, y=0.1, z=0.2),
            orientation=TS.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    return serialize_message(msg, POSE_STAMPED)


def string_bytes(text: str) -> bytes:
    return serialize_message(TS.types[STRING](data=text), STRING)


def pad4(blob: bytes) -> bytes:
    """What Fast DDS delivers for a published CDR buffer: zero-padded to a multiple of 4 bytes."""
    return blob + b"\x00" * (-len(blob) % 4)


def make_bag(path: Path) -> dict[str, list[bytes]]:
    """A synthetic bag: 1000 joint states at 1 kHz stamps and 50 poses; returns what it holds."""
    t0 = 1_700_000_000_000_000_000
    data = {"/joint_states": [joint_state_bytes(i) for i in range(N_JOINT_STATES)],
            "/objects/box/pose": [pose_bytes(i) for i in range(N_POSES)]}
    with BagWriter(path) as bag:
        bag.add_topic("/joint_states", JOINT_STATE, [QosSpec("best_effort", depth=5)])
        bag.add_topic("/objects/box/pose", POSE_STAMPED,
                      [QosSpec("reliable", "transient_local", depth=1)])
        for i, blob in enumerate(data["/joint_states"]):
            bag.write("/joint_states", t0 + i * 1_000_000, blob)
            if i % 20 == 0:
                bag.write("/objects/box/pose", t0 + i * 1_000_000 + 1,
                          data["/objects/box/pose"][i // 20])
    return data


# ------------------------------------------------------------------ ROS-free
def test_round_trip_keeps_bytes_counts_qos_and_writes_rosbag2_metadata(tmp_path):
    path = tmp_path / "bag"
    data = make_bag(path)
    info = read_bag_info(path)
    assert info.message_count == N_JOINT_STATES + N_POSES
    assert [(t.name, t.msgtype, t.message_count) for t in info.topics] == [
        ("/joint_states", JOINT_STATE, N_JOINT_STATES),
        ("/objects/box/pose", POSE_STAMPED, N_POSES)]
    assert info.topic("/joint_states").offered_qos == (QosSpec("best_effort", depth=5),)
    assert info.topic("/objects/box/pose").offered_qos[0].durability == "transient_local"
    assert info.duration_s == pytest.approx((N_JOINT_STATES - 1) * 1e-3, abs=1e-9)
    with BagReader(path) as reader:
        got: dict[str, list[bytes]] = {}
        stamps = []
        for msg in reader.messages():
            got.setdefault(msg.topic, []).append(msg.data)
            stamps.append(msg.timestamp_ns)
    assert got == data
    assert stamps == sorted(stamps)
    # The payload decodes, and the empty effort array stays empty (no padding).
    decoded = deserialize_message(got["/joint_states"][3], JOINT_STATE)
    assert decoded.effort.shape == (0,) and decoded.position[0] == pytest.approx(-1.0 + 3e-3)
    # metadata.yaml as Jazzy's rosbag2 writes it (`ros2 bag info` reads this).
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["bag.mcap"] and (path / "bag.mcap").is_file()
    assert meta["message_count"] == N_JOINT_STATES + N_POSES
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    assert counts == {"/joint_states": N_JOINT_STATES, "/objects/box/pose": N_POSES}
    assert all(t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
               for t in meta["topics_with_message_count"])
    assert verify_bag(path) == info
    # A bare .mcap opens too (what Foxglove is given).
    assert read_bag_info(path / "bag.mcap").message_count == info.message_count


def test_topic_filter_and_unknown_topic(tmp_path):
    make_bag(tmp_path / "bag")
    with BagReader(tmp_path / "bag") as reader:
        assert sum(1 for _ in reader.messages(["/objects/box/pose"])) == N_POSES
        with pytest.raises(BagError, match=r"no topic\(s\) \['/nope'\]"):
            list(reader.messages(["/nope"]))


def test_writer_input_checks(tmp_path):
    with pytest.raises(BagError, match=r"exists already"):
        BagWriter(tmp_path)
    with BagWriter(tmp_path / "bag") as bag:
        with pytest.raises(BagError, match=r"unknown message type 'my_msgs/msg/Nope'"):
            bag.add_topic("/x", "my_msgs/msg/Nope")
        with pytest.raises(BagError, match=r"absolute name"):
            bag.add_topic("x", STRING)
        bag.add_topic("/x", STRING)
        with pytest.raises(BagError, match=r"was added already"):
            bag.add_topic("/x", STRING)
        with pytest.raises(BagError, match=r"'/y' was not added"):
            bag.write("/y", 0, b"")
        with pytest.raises(BagError, match=r"timestamp must be an integer"):
            bag.write("/x", 1.5, string_bytes("a"))
        bag.write("/x", 5, string_bytes("a"))
    with pytest.raises(BagError, match=r"bag is closed"):
        bag.write("/x", 6, string_bytes("b"))
    with pytest.raises(BagError, match=r"QoS reliability"):
        QosSpec("sometimes")
    assert read_bag_info(tmp_path / "bag").message_count == 1


@pytest.mark.parametrize("keep", [0.5, 0.97, 20])
def test_truncated_bag_raises_bag_error(tmp_path, keep):
    path = tmp_path / "bag"
    make_bag(path)
    mcap = path / "bag.mcap"
    blob = mcap.read_bytes()
    mcap.write_bytes(blob[: int(len(blob) * keep) if keep < 1 else keep])
    with pytest.raises(BagError, match=r"bag: corrupted or truncated bag \(.+\)"):
        verify_bag(path)


def test_corrupted_message_data_is_caught_by_the_chunk_crc(tmp_path):
    path = tmp_path / "bag"
    data = make_bag(path)
    mcap = path / "bag.mcap"
    blob = bytearray(mcap.read_bytes())
    # Flip one byte inside a stored joint state (not in any header or index).
    target = data["/joint_states"][500]
    at = blob.find(target) + len(target) - 9
    assert at > 0
    blob[at] ^= 0x5A
    mcap.write_bytes(bytes(blob))
    assert read_bag_info(path).message_count == N_JOINT_STATES + N_POSES  # the summary is intact
    with pytest.raises(BagError, match=r"corrupted or truncated bag \(Chunk checksum mismatch\)"):
        verify_bag(path)


def test_missing_or_inconsistent_metadata_raises_bag_error(tmp_path):
    make_bag(tmp_path / "a")
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    shutil.copytree(tmp_path / "a", tmp_path / "c")
    (tmp_path / "a" / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=r"a: not a complete rosbag2 bag \(no metadata.yaml"):
        read_bag_info(tmp_path / "a")
    (tmp_path / "b" / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: [")
    with pytest.raises(BagError, match=r"b: corrupted or truncated bag \(Could not load YAML"):
        read_bag_info(tmp_path / "b")
    meta_path = tmp_path / "c" / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"]["topics_with_message_count"][0]["message_count"] = 1200
    meta_path.write_text(yaml.safe_dump(meta))
    with pytest.raises(BagError, match=r"holds 1000 messages but the metadata says 1200"):
        verify_bag(tmp_path / "c")
    with pytest.raises(BagError, match=r"no such bag"):
        read_bag_info(tmp_path / "absent")


def test_verify_catches_bytes_that_do_not_decode(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        bag.add_topic("/joint_states", JOINT_STATE)
        bag.write("/joint_states", 1, joint_state_bytes(0))
        bag.write("/joint_states", 2, joint_state_bytes(1)[:30])  # cut short, CRC still fine
    verify_bag(tmp_path / "bag", deserialize=False)
    with pytest.raises(BagError, match=r"corrupted message on /joint_states at t=2 ns"):
        verify_bag(tmp_path / "bag")


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          timeout=60, cwd=REPO_ROOT)


def test_cli_tools_fail_in_one_line_on_bad_bags_and_arguments(tmp_path):
    path = tmp_path / "bag"
    make_bag(path)
    mcap = path / "bag.mcap"
    mcap.write_bytes(mcap.read_bytes()[:5000])
    proc = run_cli("emp_ros.play", str(path))
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        f"emp-play: error: {path}: corrupted or truncated bag (File end magic is invalid)"]
    proc = run_cli("emp_ros.play", str(tmp_path / "absent"))
    assert proc.returncode == 1 and proc.stderr.strip() == (
        f"emp-play: error: {tmp_path / 'absent'}: no such bag")
    proc = run_cli("emp_ros.record", "-o", str(path), "/joint_states")
    assert proc.returncode == 2 and proc.stderr.strip() == (
        f"emp-record: error: {path} exists already: bags are never overwritten")
    proc = run_cli("emp_ros.record", "-o", str(tmp_path / "new"), "joint_states")
    assert proc.returncode == 2 and "must be absolute" in proc.stderr
    assert not (tmp_path / "new").exists()


def test_record_topic_selection_rules(tmp_path):
    from emp_ros.record import RecordOptions

    chosen = RecordOptions(tmp_path / "a", topics=["/ee_pose", "/joint_states", "/ee_pose"])
    assert chosen.topics == ("/ee_pose", "/joint_states")
    assert chosen.wants("/ee_pose") and not chosen.wants("/ee_twist")
    every = RecordOptions(tmp_path / "a", all_topics=True, exclude=r"^/camera/")
    assert every.wants("/ee_twist") and every.wants("/sim/objects/book/pose")
    assert not every.wants("/camera/color/image_raw")
    assert not every.wants("/rosout") and not every.wants("/parameter_events")
    with pytest.raises(BagError, match=r"give topics to record, or --all"):
        RecordOptions(tmp_path / "a")
    with pytest.raises(BagError, match=r"not both"):
        RecordOptions(tmp_path / "a", topics=["/x"], all_topics=True)
    with pytest.raises(BagError, match=r"--exclude is not a valid regular expression"):
        RecordOptions(tmp_path / "a", all_topics=True, exclude="(")
    with pytest.raises(BagError, match=r"--duration must be > 0"):
        RecordOptions(tmp_path / "a", topics=["/x"], duration=0.0)


def test_message_class_import_from_type_names():
    from emp_ros.record import import_message_class

    assert import_message_class(JOINT_STATE).__name__ == "JointState"
    with pytest.raises(BagError, match=r"not a message type name"):
        import_message_class("sensor_msgs/JointState")
    with pytest.raises(BagError, match=r"cannot import message type nope_msgs/msg/X"):
        import_message_class("nope_msgs/msg/X")


@pytest.mark.parametrize("tool", ["emp-launch", "emp-record", "emp-play"])
def test_console_scripts_are_installed(tool):
    script = Path(sys.executable).parent / tool
    if not script.exists():
        pytest.skip(f"{tool} not installed in this environment (pip install -e .)")
    proc = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.startswith(f"usage: {tool}")


# ------------------------------------------------------------------ real nodes
def raw_qos(reliable: bool = True, latched: bool = False, depth: int = 1000):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class RawSink:
    """Raw subscriptions of a TestClient: bytes and monotonic arrival times per topic."""

    def __init__(self, client: TestClient, topics: dict[str, type]) -> None:
        self.data: dict[str, list[bytes]] = {t: [] for t in topics}
        self.times: dict[str, list[float]] = {t: [] for t in topics}
        self.lock = threading.Lock()
        self.subs = [client.node.create_subscription(cls, topic, self._cb(topic), raw_qos(),
                                                     raw=True)
                     for topic, cls in topics.items()]

    def _cb(self, topic: str):
        def on_data(blob: bytes) -> None:
            now = time.monotonic()
            with self.lock:
                self.data[topic].append(bytes(blob))
                self.times[topic].append(now)
        return on_data

    def count(self) -> int:
        with self.lock:
            return sum(len(v) for v in self.data.values())


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Record a 2 s run published by a test client; returns (bag path, published, recorder log)."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    bag = tmp_path_factory.mktemp("rec") / "run"
    dom = unique_domain_id()
    published = {"/joint_states": [joint_state_bytes(i) for i in range(N_JOINT_STATES)],
                 "/objects/box/pose": [pose_bytes(i) for i in range(N_POSES)],
                 "/scene": [string_bytes("table, box")]}
    with TestClient(dom, "bag_publisher") as client:
        pubs = {
            "/joint_states": client.node.create_publisher(JointState, "/joint_states", raw_qos()),
            "/objects/box/pose": client.node.create_publisher(PoseStamped, "/objects/box/pose",
                                                              raw_qos()),
            "/scene": client.node.create_publisher(String, "/scene",
                                                   raw_qos(latched=True, depth=1)),
            "/chatter": client.node.create_publisher(String, "/chatter", raw_qos()),
        }
        pubs["/scene"].publish(published["/scene"][0])  # latched, before the recorder exists
        recorder = NodeProcess(
            "emp_ros.record", domain_id=dom,
            args=["-o", str(bag), "/joint_states", "/objects/box/pose", "/scene", "/never"])
        with recorder:
            for topic in ("/joint_states", "/objects/box/pose", "/scene"):
                assert wait_until(lambda t=topic: pubs[t].get_subscription_count() >= 1, 20.0), \
                    recorder.log_tail()
            start = time.monotonic()
            for i, blob in enumerate(published["/joint_states"]):
                due = start + i * JOINT_PERIOD_S
                while (delay := due - time.monotonic()) > 0:
                    time.sleep(delay)
                pubs["/joint_states"].publish(blob)
                if i % 20 == 0:
                    pubs["/objects/box/pose"].publish(published["/objects/box/pose"][i // 20])
                    pubs["/chatter"].publish(string_bytes(f"not recorded {i}"))
            for pub in pubs.values():
                from rclpy.duration import Duration

                assert pub.wait_for_all_acked(Duration(seconds=5.0))
        assert recorder.returncode == 0, recorder.log_text()
    return bag, published, recorder.log_text()


@pytest.mark.ros
def test_recorder_discovers_types_records_chosen_topics_byte_identical(recorded):
    bag, published, log = recorded
    info = verify_bag(bag)
    assert {t.name: (t.msgtype, t.message_count) for t in info.topics} == {
        "/joint_states": (JOINT_STATE, N_JOINT_STATES),
        "/objects/box/pose": (POSE_STAMPED, N_POSES),
        "/scene": (STRING, 1),
    }  # /chatter not chosen, /never never appeared
    with BagReader(bag) as reader:
        got: dict[str, list[bytes]] = {}
        for msg in reader.messages():
            got.setdefault(msg.topic, []).append(msg.data)
    # Stored bytes are what the middleware delivered: the published buffers, zero-padded to a
    # multiple of 4 bytes by Fast DDS ("table, box" is 19 bytes sent, 20 received).
    assert got == {t: [pad4(b) for b in v] for t, v in published.items()}
    assert got["/scene"][0] != published["/scene"][0]
    assert deserialize_message(got["/scene"][0], STRING).data == "table, box"
    assert info.topic("/scene").offered_qos[0].durability == "transient_local"
    assert info.topic("/joint_states").offered_qos[0].reliability == "reliable"
    assert "topic /never never appeared" in log
    assert f"wrote {N_JOINT_STATES + N_POSES + 1} messages" in log
    # Receive stamps follow the 500 Hz publishing: at least its 2.0 s, plus scheduling noise.
    assert 0.95 * (N_JOINT_STATES - 1) * JOINT_PERIOD_S < info.duration_s < 3.5
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == N_JOINT_STATES + N_POSES + 1


def bag_contents(bag: Path) -> dict[str, list[bytes]]:
    with BagReader(bag) as reader:
        out: dict[str, list[bytes]] = {}
        for msg in reader.messages():
            out.setdefault(msg.topic, []).append(msg.data)
    return out


def play_into_client(bag: Path, rate: float, topics: list[str] | None = None):
    """Play ``bag`` with emp-play into a fresh test client; returns (sink, player log)."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    dom = unique_domain_id()
    with TestClient(dom, "bag_listener") as client:
        sink = RawSink(client, {"/joint_states": JointState, "/objects/box/pose": PoseStamped,
                                "/scene": String})
        args = [str(bag), "--rate", str(rate), "--wait-for-subscribers", "1",
                "--wait-timeout", "20"]
        if topics:
            args += ["--topics", *topics]
        with NodeProcess("emp_ros.play", domain_id=dom, args=args) as player:
            assert wait_until(lambda: not player.running(), 60.0), player.log_tail()
        assert player.returncode == 0, player.log_text()
        return sink, player.log_text()


def playback_speed(times: list[float], stamps_ns: list[int], k: int = 100) -> float:
    """Bag seconds played per wall second: median of (d stamp / d arrival) over pairs i, i+k.

    Robust to a short stall of the receiving process (it skews only the pairs spanning it).
    """
    t = np.asarray(times)
    s = np.asarray(stamps_ns, dtype=np.float64) * 1e-9
    return float(np.median((s[k:] - s[:-k]) / (t[k:] - t[:-k])))


def lags_s(times: list[float], stamps_ns: list[int], rate: float) -> np.ndarray:
    """Arrival time minus scheduled time, relative to the earliest message [s]."""
    offsets = np.asarray(times) - np.asarray(stamps_ns, dtype=np.float64) * 1e-9 / rate
    return offsets - offsets.min()


@pytest.mark.ros
def test_player_replays_every_message_on_original_timing(recorded):
    bag, published, _ = recorded
    with BagReader(bag) as reader:
        stamps = {}
        for msg in reader.messages():
            stamps.setdefault(msg.topic, []).append(msg.timestamp_ns)
    sink, log = play_into_client(bag, rate=1.0)
    stored = bag_contents(bag)
    assert {t: len(v) for t, v in sink.data.items()} == {t: len(v) for t, v in published.items()}
    assert sink.data == stored  # byte-identical payloads
    all_times = sum((sink.times[t] for t in published), [])
    all_stamps = sum((stamps[t] for t in published), [])
    lag = lags_s(all_times, all_stamps, 1.0)
    print(f"replay rate 1.0: {len(all_times)} messages, max lag {lag.max() * 1e3:.1f} ms, "
          f"p99 {np.percentile(lag, 99) * 1e3:.1f} ms, median {np.median(lag) * 1e3:.2f} ms; "
          f"player: {log.strip().splitlines()[-1]}")
    assert lag.max() < MAX_LAG_S
    assert np.median(lag) < MEDIAN_LAG_S
    speed = playback_speed(sink.times["/joint_states"], stamps["/joint_states"])
    assert speed == pytest.approx(1.0, rel=0.02)
    assert f"published {N_JOINT_STATES + N_POSES + 1} messages" in log


@pytest.mark.ros
def test_player_rate_factor_and_topic_selection(recorded):
    bag, published, _ = recorded
    rate = 4.0
    sink, _ = play_into_client(bag, rate=rate, topics=["/joint_states"])
    assert sink.data["/joint_states"] == bag_contents(bag)["/joint_states"]
    assert sink.data["/objects/box/pose"] == [] and sink.data["/scene"] == []
    span = sink.times["/joint_states"][-1] - sink.times["/joint_states"][0]
    with BagReader(bag) as reader:
        stamps = [m.timestamp_ns for m in reader.messages(["/joint_states"])]
    expected = (stamps[-1] - stamps[0]) * 1e-9 / rate
    speed = playback_speed(sink.times["/joint_states"], stamps)
    print(f"replay rate {rate}: {len(sink.times['/joint_states'])} messages in {span:.3f} s "
          f"(expected {expected:.3f} s), measured speed {speed:.3f}")
    assert speed == pytest.approx(rate, rel=SPEED_RTOL)
