"""bag_player as a real process: every message in order to an rclpy subscriber on loopback, /clock,
start_offset, loop, remapping, and one exit code per kind of bad bag."""

from __future__ import annotations

import shutil
import time

import pytest
from conftest import ROOT, spin_until
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Writer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2

from loadshare_ros.core import bag_writer, rosbag
from loadshare_ros.core.bag_writer import BagWriter
from loadshare_ros.core.rosbag import CLOUD_TOPIC, read_all
from loadshare_ros.nodes.bag_player import EXIT_CODES

BOX = ROOT / "bags" / "box"
REAL = ROOT / "bags" / "real_pcl"
# Deep enough that nothing is dropped while the test spins: the recorded QoS is best effort.
RECEIVE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


class Received:
    def __init__(self, node, topic=CLOUD_TOPIC, qos=RECEIVE_QOS):
        self.msgs: list[bytes] = []
        node.create_subscription(PointCloud2, topic, self.msgs.append, qos, raw=True)


def wait_exit(proc, timeout=60.0) -> int:
    deadline = time.monotonic() + timeout
    while proc.proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    return proc.stop()


def play(start_node, ros_node, bag, *params):
    """Start the player on ``bag`` with ``name:=value`` parameters; a reliable subscriber (and the
    player's ``reliable``) when ``reliable:=true`` is among them, else the recorded best effort."""
    reliable = "reliable:=true" in params
    got = Received(
        ros_node,
        qos=QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE) if reliable else RECEIVE_QOS,
    )
    args = ["-p", f"bag:={bag}", "-p", "wait_subscribers:=1", *(a for p in params for a in ("-p", p))]
    return got, start_node("bag_player", *args)


SHIPPED = sorted(p for p in (ROOT / "bags").iterdir() if (p / "metadata.yaml").is_file())


@pytest.mark.parametrize("bag", SHIPPED, ids=[p.name for p in SHIPPED])
def test_delivers_every_message_in_order(start_node, ros_node, bag):
    """Every shipped bag: with ``reliable`` the player (and a reliable subscriber) lose nothing,
    whatever the load."""
    _, messages = read_all(bag)
    expected = [data for topic, _, data in messages if topic == CLOUD_TOPIC]
    got, proc = play(start_node, ros_node, bag, "reliable:=true")
    assert spin_until(ros_node, lambda: len(got.msgs) >= len(expected), 60), proc.output
    assert wait_exit(proc) == 0, proc.output
    assert got.msgs == expected  # same bytes, same order
    assert f"done: published {len(messages)} messages" in proc.output


def test_recorded_best_effort_qos_in_order(start_node, ros_node):
    """The recorded QoS (best effort) drops a frame rather than fall behind: order is kept."""
    _, expected = read_all(BOX)
    order = {data: i for i, (_, _, data) in enumerate(expected)}
    got, proc = play(start_node, ros_node, BOX)
    spin_until(ros_node, lambda: len(got.msgs) >= len(expected) or proc.proc.poll() is not None, 60)
    spin_until(ros_node, lambda: len(got.msgs) >= len(expected), 2)
    assert wait_exit(proc) == 0, proc.output
    seen = [order[m] for m in got.msgs]
    assert len(seen) >= 25 and seen == sorted(seen)
    endpoint = ros_node.get_publishers_info_by_topic(CLOUD_TOPIC)
    assert endpoint == [] or endpoint[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT


def test_start_offset_clock_and_remap(start_node, ros_node):
    _, expected = read_all(BOX)
    clock: list[Clock] = []
    ros_node.create_subscription(
        Clock, "/clock", clock.append, QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    )
    got = Received(ros_node, "/kinect/points", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    proc = start_node(
        "bag_player",
        "-p",
        f"bag:={BOX}",
        "-p",
        "wait_subscribers:=1",
        "-p",
        "reliable:=true",
        "-p",
        "start_offset:=0.5",
        "-p",
        "clock:=true",
        "-r",
        "/camera/depth/points:=/kinect/points",
    )
    spin_until(ros_node, lambda: proc.proc.poll() is not None, 60)
    spin_until(ros_node, lambda: False, 0.5)
    assert wait_exit(proc) == 0, proc.output
    # 0.5 s into a 30 Hz recording stamped from its first frame: frames 15..29
    assert got.msgs == [data for _, _, data in expected[15:]]
    stamps = [c.clock.sec * 1_000_000_000 + c.clock.nanosec for c in clock]
    assert len(stamps) >= 15 and stamps == sorted(stamps)
    assert expected[15][1] <= stamps[0] and stamps[-1] == expected[-1][1]


def test_rate_changes_during_playback(start_node, ros_node):
    got, proc = play(start_node, ros_node, BOX, "rate:=0.1", "reliable:=true")  # 10 s at 0.1x
    assert spin_until(ros_node, lambda: len(got.msgs) >= 1, 30), proc.output
    client = ros_node.create_client(SetParameters, "/loadshare/bag_player/set_parameters")
    assert client.wait_for_service(timeout_sec=10)
    start = time.monotonic()
    future = client.call_async(
        SetParameters.Request(
            parameters=[
                ParameterMsg(
                    name="rate", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=10.0)
                )
            ]
        )
    )
    assert spin_until(ros_node, future.done, 10) and future.result().results[0].successful
    assert spin_until(ros_node, lambda: len(got.msgs) >= 30, 20), len(got.msgs)
    assert time.monotonic() - start < 5.0  # at 0.1x the other 29 frames would take 9.7 s
    assert wait_exit(proc) == 0, proc.output


def test_loop_plays_again(start_node, ros_node):
    got, proc = play(start_node, ros_node, REAL, "loop:=true", "rate:=10.0", "reliable:=true")
    assert spin_until(ros_node, lambda: len(got.msgs) >= 14, 60), proc.output
    assert proc.proc.poll() is None  # still looping
    proc.stop()
    _, expected = read_all(REAL)
    clouds = [d for t, _, d in expected if t == CLOUD_TOPIC]
    assert got.msgs[:6] == clouds and got.msgs[6:12] == clouds


def run_player(start_node, bag) -> tuple[int, str]:
    proc = start_node("bag_player", "-p", f"bag:={bag}")
    code = wait_exit(proc)
    return code, proc.output


def test_missing_path(start_node, tmp_path):
    code, out = run_player(start_node, tmp_path / "nope")
    assert code == EXIT_CODES[rosbag.BagNotFoundError] == 2
    assert "no such file or directory" in out


def test_corrupt_metadata(start_node, tmp_path):
    shutil.copytree(REAL, tmp_path / "bag")
    (tmp_path / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: [")
    code, out = run_player(start_node, tmp_path / "bag")
    assert code == EXIT_CODES[rosbag.BagMetadataError] == 3
    assert "corrupt rosbag2 metadata" in out


def test_truncated_mcap_plays_what_is_readable(start_node, ros_node, tmp_path, monkeypatch):
    monkeypatch.setattr(bag_writer, "CHUNK_BYTES", 1 << 20)  # one VGA cloud per chunk
    frames = [data for _, _, data in read_all(BOX)[1][:6]]
    with BagWriter(tmp_path / "bag") as bag:
        bag.add_topic(CLOUD_TOPIC, rosbag.POINTCLOUD2)
        for i, data in enumerate(frames):
            bag.write(CLOUD_TOPIC, 1_000_000_000 + i * 33_333_333, data)
    mcap = tmp_path / "bag" / "bag.mcap"
    raw = mcap.read_bytes()
    mcap.write_bytes(raw[: int(len(raw) * 0.6)])
    # reliable: the count received must be the count published, whatever the machine's load
    got, proc = play(start_node, ros_node, tmp_path / "bag", "reliable:=true")
    spin_until(ros_node, lambda: proc.proc.poll() is not None, 60)
    spin_until(ros_node, lambda: False, 0.3)
    code = wait_exit(proc)
    assert code == EXIT_CODES[rosbag.BagDamagedError] == 4, proc.output
    assert 2 <= len(got.msgs) < 6 and got.msgs == frames[: len(got.msgs)]
    assert "truncated" in proc.output and "messages lost" in proc.output
    assert f"published {len(got.msgs)} readable messages" in proc.output


def string_bag(path):
    ts = rosbag.typestore()
    with Writer(path, version=9) as writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        writer.write(
            conn,
            1,
            bytes(ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="hello"), "std_msgs/msg/String")),
        )


def test_unknown_message_type(start_node, tmp_path):
    ts = rosbag.typestore()
    cloud = next(data for topic, _, data in read_all(REAL)[1] if topic == CLOUD_TOPIC)
    with Writer(tmp_path / "bag", version=9) as writer:
        conn = writer.add_connection(CLOUD_TOPIC, rosbag.POINTCLOUD2, typestore=ts)
        writer.write(conn, 1, cloud)
        gizmo = writer.add_connection(
            "/gizmo", "acme_msgs/msg/Gizmo", msgdef="int32 teeth", rihs01="RIHS01_" + "0" * 64
        )
        writer.write(gizmo, 2, b"\x00\x01\x00\x00\x05\x00\x00\x00")
    code, out = run_player(start_node, tmp_path / "bag")
    assert code == EXIT_CODES[rosbag.UnknownMessageTypeError] == 5
    assert "/gizmo has unknown message type 'acme_msgs/msg/Gizmo'" in out


def test_no_pointcloud_topic(start_node, tmp_path):
    string_bag(tmp_path / "bag")
    code, out = run_player(start_node, tmp_path / "bag")
    assert code == EXIT_CODES[rosbag.NoCloudTopicError] == 6
    assert "no sensor_msgs/msg/PointCloud2 topic" in out and "/chatter (std_msgs/msg/String)" in out


@pytest.mark.parametrize("param,value", [("rate", "0.0"), ("start_offset", "100.0")])
def test_invalid_parameters(start_node, param, value):
    proc = start_node("bag_player", "-p", f"bag:={BOX}", "-p", f"{param}:={value}")
    assert wait_exit(proc) == 1
    assert "invalid parameters" in proc.output


def test_restamp_gives_every_cloud_the_time_it_was_published(start_node, ros_node):
    """As a live driver: the header stamps are the publish times, in order; the rest of each
    message is the recorded bytes."""
    from loadshare_ros.core.rosbag import POINTCLOUD2, decode

    _, messages = read_all(BOX)
    expected = [data for topic, _, data in messages if topic == CLOUD_TOPIC]
    before = time.time_ns()
    got, proc = play(start_node, ros_node, BOX, "reliable:=true", "restamp:=true", "rate:=2.0")
    assert spin_until(ros_node, lambda: len(got.msgs) >= len(expected), 60), proc.output
    assert wait_exit(proc) == 0, proc.output
    stamps = [decode(m, POINTCLOUD2).header.stamp for m in got.msgs]
    ns = [s.sec * 1_000_000_000 + s.nanosec for s in stamps]
    assert before <= ns[0] and ns[-1] <= time.time_ns() and ns == sorted(ns)
    # spread over the playing, about the recording's 1 s at rate 2 (a player that starts late
    # catches up in a burst)
    assert ns[-1] - ns[0] >= 0.5 * (len(ns) - 1) / 30 / 2 * 1e9
    assert [m[12:] for m in got.msgs] == [m[12:] for m in expected]
