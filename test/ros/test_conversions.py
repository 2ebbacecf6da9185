"""PointCloud2 from its serialized bytes (cloud_filter's raw subscription) against rclpy's own
deserialization, byte for byte, for every layout the converter reads; and broken buffers."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from loadshare_ros.core.pointcloud import FLOAT32, FLOAT64, UINT8, CloudBuffer, Field, xyz_buffer
from loadshare_ros.nodes.conversions import (
    SerializedCloudError,
    cloud_from_buffer,
    cloud_from_cdr,
    cloud_to_array,
    cloud_to_xyz,
    xyz_from_cdr,
)

RNG = np.random.default_rng(3)


def _layouts():
    """(fields, point_step, height, width, big-endian, row padding): xyz, the openni driver's
    padded layout with rgb, fields out of order, float64, big-endian data, padded rows, empty."""
    xyz = (Field("x", 0, FLOAT32), Field("y", 4, FLOAT32), Field("z", 8, FLOAT32))
    return [
        (xyz, 12, 1, 50, False, 0),
        ((*xyz, Field("rgb", 16, FLOAT32)), 32, 6, 8, False, 0),
        (
            (
                Field("z", 0, FLOAT32),
                Field("label", 4, UINT8),
                Field("x", 8, FLOAT32),
                Field("y", 12, FLOAT32),
            ),
            16,
            3,
            5,
            False,
            0,
        ),
        ((Field("x", 0, FLOAT64), Field("y", 8, FLOAT64), Field("z", 16, FLOAT64)), 24, 2, 7, False, 0),
        (xyz, 12, 4, 4, True, 0),
        (xyz, 16, 3, 5, False, 12),
        (xyz, 12, 1, 0, False, 0),
    ]


@pytest.mark.parametrize(
    "layout",
    _layouts(),
    ids=["xyz", "openni_rgb", "unordered", "float64", "big_endian", "row_padding", "empty"],
)
@pytest.mark.parametrize("frame", ["camera_depth_optical_frame", "", "abc"])  # string alignments
def test_cloud_from_cdr_equals_rclpy_deserialization(layout, frame):
    fields, point_step, height, width, big, pad = layout
    row_step = width * point_step + pad
    data = RNG.integers(0, 256, row_step * height, dtype=np.uint8).tobytes()
    header = Header(frame_id=frame)
    header.stamp.sec, header.stamp.nanosec = 1_700_000_123, 456_789
    msg = cloud_from_buffer(
        header,
        CloudBuffer(
            fields, point_step, row_step, height, width, data, is_bigendian=big, is_dense=width % 2 == 0
        ),
    )
    raw = cloud_from_cdr(serialize_message(msg))
    ref = deserialize_message(serialize_message(msg), PointCloud2)
    assert raw.header == ref.header
    assert (raw.height, raw.width, raw.point_step, raw.row_step, raw.is_bigendian, raw.is_dense) == (
        ref.height,
        ref.width,
        ref.point_step,
        ref.row_step,
        ref.is_bigendian,
        ref.is_dense,
    )
    assert raw.fields == tuple(Field(f.name, f.offset, f.datatype, f.count) for f in ref.fields)
    assert bytes(raw.data) == bytes(ref.data)
    if width:
        np.testing.assert_array_equal(cloud_to_xyz(raw), cloud_to_xyz(ref))
        ours, theirs = cloud_to_array(raw, ()), cloud_to_array(ref, ())
        for name in theirs.dtype.names:  # by bytes: random bytes hold NaNs
            assert ours[name].tobytes() == theirs[name].tobytes(), name


def test_xyz_from_cdr_shares_the_bytes():
    """cloud_filter's one call in: the header and the points, viewed in the serialized bytes."""
    points = RNG.normal(size=(480, 640, 3)).astype(np.float32)
    serialized = serialize_message(cloud_from_buffer(Header(frame_id="f"), xyz_buffer(points)))
    header, view = xyz_from_cdr(serialized)
    assert header.frame_id == "f"
    np.testing.assert_array_equal(view, points)
    assert np.shares_memory(np.frombuffer(serialized, np.uint8), view)  # no copy of the points


def test_big_endian_cdr_encapsulation():
    """Hand-built big-endian CDR (rclpy writes little-endian only) of a two-point cloud."""

    def aligned(buf: bytearray, size: int) -> None:
        buf.extend(b"\0" * (-(len(buf) - 4) % size))

    buf = bytearray(b"\x00\x00\x00\x00")
    buf += struct.pack(">iI", 7, 8) + struct.pack(">I", 2) + b"f\0"
    aligned(buf, 4)
    buf += struct.pack(">II", 1, 2) + struct.pack(">I", 3)
    for name, offset in (("x", 0), ("y", 4), ("z", 8)):
        buf += struct.pack(">I", 2) + name.encode() + b"\0"
        aligned(buf, 4)
        buf += struct.pack(">I", offset) + bytes([FLOAT32])
        aligned(buf, 4)
        buf += struct.pack(">I", 1)
    buf += b"\x01"  # is_bigendian: the point data too
    aligned(buf, 4)
    points = np.array([[1, 2, 3], [4, 5, 6]], ">f4")
    buf += struct.pack(">III", 12, 24, 24) + points.tobytes() + b"\x01"
    raw = cloud_from_cdr(bytes(buf))
    assert (raw.header.stamp.sec, raw.header.stamp.nanosec, raw.header.frame_id) == (7, 8, "f")
    assert raw.is_bigendian and raw.is_dense and raw.row_step == 24
    np.testing.assert_array_equal(cloud_to_xyz(raw).reshape(-1, 3), points.astype(np.float32))


def test_broken_buffers_raise_a_clear_error():
    serialized = serialize_message(
        cloud_from_buffer(Header(frame_id="f"), xyz_buffer(np.zeros((2, 3), np.float32)))
    )
    with pytest.raises(SerializedCloudError, match="not a CDR"):
        cloud_from_cdr(b"\x07\x07" + serialized[2:])
    with pytest.raises(SerializedCloudError, match="not a CDR"):
        cloud_from_cdr(b"\x00")
    for cut in (6, 20, 40, len(serialized) - 10, len(serialized) - 1):
        with pytest.raises(SerializedCloudError, match="ends at byte"):
            cloud_from_cdr(serialized[:cut])
