"""rosbag2 writing and reading: round trips, metadata for ros2 bag info, damaged bags, shipped bags."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import yaml
from conftest import REAL_DATA, ROOT
from rosbags.rosbag2 import Reader

from loadshare_ros.core import bag_writer, rosbag
from loadshare_ros.core.bag_info import QosSpec
from loadshare_ros.core.bag_writer import BagWriter, stamps_ns
from loadshare_ros.core.pcd import read_pcd
from loadshare_ros.core.pointcloud import Field, cloud_view, openni_buffer
from loadshare_ros.core.rosbag import (
    CLOUD_TOPIC,
    POINTCLOUD2,
    BagDamagedError,
    BagMetadataError,
    BagNotFoundError,
    BagReader,
    cloud_message,
    read_all,
)
from loadshare_ros.sim.pcd_to_bag import convert

JAZZY_POINTCLOUD2_HASH = "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5"
BAGS = ROOT / "bags"
SCENE_BAGS = ["box", "chair", "table_pose1", "table_pose2"]


def clouds(n: int, seed: int = 0, shape=(6, 8)) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        xyz = rng.normal(size=shape + (3,)).astype(np.float32)
        xyz[0, 0] = np.nan
        out.append(xyz)
    return out


def write(path, frames, storage="mcap", compress=True, rate=30.0):
    stamps = stamps_ns(len(frames), rate, 1_000_000_000)
    with BagWriter(path, storage, compress) as bag:
        bag.add_topic(CLOUD_TOPIC, POINTCLOUD2)
        for stamp, xyz in zip(stamps, frames):
            bag.write(CLOUD_TOPIC, int(stamp), cloud_message(openni_buffer(xyz), int(stamp)))
    return stamps


def view_of(msg, require=("x", "y", "z")) -> np.ndarray:
    fields = [Field(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    return cloud_view(
        fields, msg.point_step, msg.row_step, msg.height, msg.width, msg.is_bigendian, msg.data, require
    )


def points_of(data: bytes) -> tuple[np.ndarray, int]:
    msg = rosbag.decode(data, POINTCLOUD2)
    view = view_of(msg)
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    return np.stack([view[c] for c in "xyz"], -1), stamp


@pytest.mark.parametrize(
    "storage,compress", [("mcap", True), ("mcap", False), ("sqlite3", True), ("sqlite3", False)]
)
def test_round_trip(tmp_path, storage, compress):
    frames = clouds(5)
    stamps = write(tmp_path / "bag", frames, storage, compress)
    info, msgs = read_all(tmp_path / "bag")
    assert info.storage == storage and info.version == 9 and info.message_count == 5
    assert [m[1] for m in msgs] == list(stamps)
    assert np.diff(stamps).tolist() == [33333333, 33333334, 33333333, 33333333]
    for (topic, stamp, data), xyz in zip(msgs, frames):
        got, header_stamp = points_of(data)
        assert topic == CLOUD_TOPIC and header_stamp == stamp
        np.testing.assert_array_equal(got, xyz)  # NaN where NaN, every value bit-exact
        msg = rosbag.decode(data, POINTCLOUD2)
        assert (msg.point_step, msg.height, msg.width, msg.is_dense) == (16, 6, 8, False)
        assert msg.header.frame_id == "camera_depth_optical_frame"


def test_metadata_has_what_ros2_bag_info_needs(tmp_path):
    write(tmp_path / "bag", clouds(3))
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == 3 and meta["relative_file_paths"] == ["bag.mcap"]
    (topic,) = meta["topics_with_message_count"]
    assert topic["message_count"] == 3
    tm = topic["topic_metadata"]
    assert tm["type"] == POINTCLOUD2 and tm["serialization_format"] == "cdr"
    assert tm["type_description_hash"] == JAZZY_POINTCLOUD2_HASH
    (qos,) = tm["offered_qos_profiles"]
    assert (qos["reliability"], qos["durability"], qos["history"], qos["depth"]) == (
        "best_effort",
        "volatile",
        "keep_last",
        5,
    )
    assert meta["duration"]["nanoseconds"] == 66666667


def test_recorded_qos_read_back(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        latched = QosSpec("reliable", "transient_local", "keep_last", 1)
        bag.add_topic("/latched", "std_msgs/msg/String", latched)
        bag.write(
            "/latched",
            5,
            bytes(
                rosbag.typestore().serialize_cdr(
                    rosbag.typestore().types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"
                )
            ),
        )
    reader = BagReader(tmp_path / "bag")
    assert reader.info.topic("/latched").qos == (QosSpec("reliable", "transient_local", "keep_last", 1),)


def test_existing_output_is_not_overwritten(tmp_path):
    (tmp_path / "bag").mkdir()
    with pytest.raises(rosbag.BagError, match="exists already"):
        BagWriter(tmp_path / "bag")


def test_missing_and_non_bag_paths(tmp_path):
    with pytest.raises(BagNotFoundError, match="no such file"):
        BagReader(tmp_path / "nothing")
    with pytest.raises(BagNotFoundError, match="without metadata.yaml"):
        BagReader(tmp_path)


@pytest.mark.parametrize(
    "text",
    [
        "rosbag2_bagfile_information: [unclosed",
        "just: a map\n",
        "\x00\x01garbage",
        "rosbag2_bagfile_information:\n  version: 9\n  relative_file_paths: [x.mcap]\n",
    ],
)
def test_corrupt_metadata(tmp_path, text):
    write(tmp_path / "bag", clouds(2))
    (tmp_path / "bag" / "metadata.yaml").write_text(text)
    with pytest.raises(BagMetadataError):
        BagReader(tmp_path / "bag")


def test_truncated_mcap_plays_the_readable_chunks(tmp_path, monkeypatch):
    monkeypatch.setattr(bag_writer, "CHUNK_BYTES", 1500)  # a chunk per two of these small clouds
    frames = clouds(10, shape=(6, 8))
    stamps = write(tmp_path / "bag", frames)
    mcap = tmp_path / "bag" / "bag.mcap"
    raw = mcap.read_bytes()
    mcap.write_bytes(raw[: len(raw) // 2])
    reader = BagReader(tmp_path / "bag")
    msgs = list(reader.messages())
    assert 2 <= len(msgs) < 10
    assert [m[1] for m in msgs] == list(stamps[: len(msgs)])
    for (_, _, data), xyz in zip(msgs, frames):
        np.testing.assert_array_equal(points_of(data)[0], xyz)
    assert reader.damaged
    text = "\n".join(reader.skipped)
    assert "truncated" in text and f"{10 - len(msgs)} of 10 messages lost" in text


def test_corrupt_chunk_is_skipped_and_the_rest_played(tmp_path, monkeypatch):
    monkeypatch.setattr(bag_writer, "CHUNK_BYTES", 1500)
    stamps = write(tmp_path / "bag", clouds(10, shape=(6, 8)))
    mcap = tmp_path / "bag" / "bag.mcap"
    raw = bytearray(mcap.read_bytes())
    mid = len(raw) // 3  # inside the compressed records of an early chunk
    raw[mid : mid + 16] = bytes(16)
    mcap.write_bytes(bytes(raw))
    reader = BagReader(tmp_path / "bag")
    msgs = list(reader.messages())
    assert 5 <= len(msgs) < 10
    assert [s for _, s, _ in msgs] == sorted(s for _, s, _ in msgs)
    assert set(s for _, s, _ in msgs) < set(stamps.tolist())
    assert reader.damaged and any("corrupt chunk" in s for s in reader.skipped)
    assert any("messages lost" in s for s in reader.skipped)


def test_damaged_sqlite(tmp_path):
    write(tmp_path / "bag", clouds(3), storage="sqlite3")
    db = tmp_path / "bag" / "bag.db3"
    db.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(BagDamagedError):
        read_all(tmp_path / "bag")


def test_bare_mcap_file(tmp_path):
    write(tmp_path / "bag", clouds(3))
    shutil.copy(tmp_path / "bag" / "bag.mcap", tmp_path / "copy.mcap")
    info, msgs = read_all(tmp_path / "copy.mcap")
    assert info.message_count == 3 and len(msgs) == 3


@pytest.mark.parametrize("name", SCENE_BAGS)
def test_shipped_scene_bags(name):
    bag = BAGS / name
    with Reader(bag) as reader:  # rosbags itself opens it
        (conn,) = reader.connections
        assert conn.topic == CLOUD_TOPIC and conn.msgtype == POINTCLOUD2
        assert conn.digest == JAZZY_POINTCLOUD2_HASH
        assert conn.ext.offered_qos_profiles[0].reliability.name == "BEST_EFFORT"
        count = reader.message_count
        first = next(reader.messages())
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    truth = json.loads((BAGS / f"{name}.ground_truth.json").read_text())
    frames = truth["frames"]
    assert count == frames["count"] == 30
    assert frames["alone"][1] - frames["alone"][0] + 1 >= 10
    assert frames["hold"][1] - frames["hold"][0] + 1 >= 10
    msg = rosbag.decode(first[2], POINTCLOUD2)
    assert (msg.height, msg.width, msg.point_step, msg.row_step, msg.is_dense) == (480, 640, 16, 10240, False)
    assert [(f.name, f.offset, f.datatype) for f in msg.fields] == [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)]
    assert first[1] == frames["first_stamp_ns"]


def test_shipped_bags_fit_the_budget():
    size = sum(f.stat().st_size for f in BAGS.rglob("*") if f.is_file())
    assert size < 40e6


@pytest.mark.skipif(not REAL_DATA.is_dir(), reason="no real data")
def test_real_bag_is_lossless():
    info, msgs = read_all(BAGS / "real_pcl")
    clouds_ = [m for m in msgs if m[0] == CLOUD_TOPIC]
    infos = [m for m in msgs if m[0].endswith("camera_info")]
    sources = json.loads(info.custom_data["loadshare_ros.pcd_sources"])
    assert len(clouds_) == len(infos) == len(sources) == len(list(REAL_DATA.glob("*.pcd")))
    for (_, _, data), src in zip(clouds_, sources):
        pcd = read_pcd(REAL_DATA / src["file"])
        msg = rosbag.decode(data, POINTCLOUD2)
        assert [f.name for f in msg.fields] == list(pcd.fields)
        view = view_of(msg, require=())
        assert view.shape == (480, 640)
        for name in pcd.fields:
            np.testing.assert_array_equal(view[name], pcd.data[name])
    k = rosbag.decode(infos[0][2], "sensor_msgs/msg/CameraInfo")
    assert k.k[0] == pytest.approx(525.0, abs=0.01) and k.header.frame_id == "camera_depth_optical_frame"


def test_convert_keeps_intrinsics_and_viewpoint(tmp_path):
    src = REAL_DATA / "mosd_test5.pcd"
    if not src.exists():
        pytest.skip("no real data")
    (item,) = convert(tmp_path / "bag", [src])
    assert item["fields"] == ["label", "x", "y", "z", "rgba"]
    assert item["intrinsics"]["fx"] == pytest.approx(525.0, abs=0.01)
    assert item["intrinsics"]["cx"] == pytest.approx(319.5, abs=0.01)
    assert item["intrinsics"]["rms"] < 0.01
    assert len(item["viewpoint"]) == 7


def test_player_section_of_the_params_file_equals_the_defaults():
    from loadshare_ros.core.params import param_specs
    from loadshare_ros.core.rosbag import BagPlayerConfig

    data = yaml.safe_load((ROOT / "config" / "loadshare.yaml").read_text())
    section = data["/**/bag_player"]["ros__parameters"]
    specs = param_specs(BagPlayerConfig)
    assert set(section) == {s.name for s in specs}
    for spec in specs:
        value = section[spec.name]
        assert value == spec.default and type(value) is type(spec.default), spec.name
    with pytest.raises(ValueError, match="rate must be >= 0.01"):
        BagPlayerConfig(rate=0.0)


def test_restamped_sets_only_the_header_stamp():
    from loadshare_ros.core.pointcloud import xyz_buffer
    from loadshare_ros.core.rosbag import POINTCLOUD2, cloud_message, decode, restamped

    data = cloud_message(xyz_buffer(np.zeros((4, 3), np.float32)), 1_700_000_000_123_456_789)
    out = restamped(data, 1_800_000_000_000_000_007)
    stamp = decode(out, POINTCLOUD2).header.stamp
    assert (stamp.sec, stamp.nanosec) == (1_800_000_000, 7)
    assert out[:4] == data[:4] and out[12:] == data[12:]
    with pytest.raises(rosbag.BagError, match="cannot restamp"):
        restamped(b"\x00\x01\x00\x00", 0)
