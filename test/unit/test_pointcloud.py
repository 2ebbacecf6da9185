"""PointCloud2 <-> numpy: hand-built buffers (struct.pack), byte for byte, every layout error."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from loadshare_ros.core.pointcloud import (
    FLOAT32,
    FLOAT64,
    INT16,
    UINT16,
    UINT32,
    DataLengthError,
    DatatypeError,
    Field,
    FieldError,
    MissingFieldError,
    PointStepError,
    RowStepError,
    cloud_view,
    finite_mask,
    openni_buffer,
    xyz_buffer,
    xyz_view,
)

RNG = np.random.default_rng(3)


def _pack_points(fmt: str, values: list[tuple], point_step: int, per_row: int, row_step: int) -> bytes:
    """Rows of points packed by hand: each point is ``struct.pack(fmt)`` padded to point_step."""
    out = b""
    for r in range(0, len(values), per_row):
        row = b"".join(struct.pack(fmt, *v).ljust(point_step, b"\xee") for v in values[r : r + per_row])
        out += row.ljust(row_step, b"\xdd")
    return out


def test_shuffled_fields_padding_and_organized_rows():
    # point: z f32 @0, pad, rgb u32 @8, x f32 @12, label u16 @16, y f32 @20, pad -> point_step 28;
    # 3 rows x 4 columns, row_step 4 * 28 + 8 bytes of row padding.
    fields = [
        Field("z", 0, FLOAT32),
        Field("rgb", 8, UINT32),
        Field("x", 12, FLOAT32),
        Field("label", 16, UINT16),
        Field("y", 20, FLOAT32),
    ]
    pts = RNG.normal(size=(12, 3)).astype(np.float32)
    rgb = RNG.integers(0, 2**32, 12, dtype=np.uint64)
    values = [(p[2], int(c), p[0], i, p[1]) for i, (p, c) in enumerate(zip(pts, rgb))]
    data = _pack_points("<f4xIfH2xf", values, 28, 4, 120)
    view = cloud_view(fields, 28, 120, 3, 4, False, data)
    assert view.shape == (3, 4)
    np.testing.assert_array_equal(view["rgb"].ravel(), rgb.astype(np.uint32))
    np.testing.assert_array_equal(view["label"].ravel(), np.arange(12))
    xyz = xyz_view(view)
    assert xyz.shape == (3, 4, 3) and xyz.dtype == np.float32
    np.testing.assert_array_equal(xyz.reshape(-1, 3), pts)
    np.testing.assert_array_equal(xyz[1, 2], pts[6])  # (row, column), not (width, height)


def test_openni_layout_is_zero_copy():
    pts = RNG.normal(size=(6, 3)).astype(np.float32)
    data = bytearray(_pack_points("<fff", [tuple(p) for p in pts], 16, 3, 48))
    view = cloud_view(
        [Field("x", 0, FLOAT32), Field("y", 4, FLOAT32), Field("z", 8, FLOAT32)], 16, 48, 2, 3, False, data
    )
    xyz = xyz_view(view)
    assert np.shares_memory(xyz, np.frombuffer(data, np.uint8))
    data[16:20] = struct.pack("<f", 42.0)  # the view sees the buffer change: no copy was made
    assert xyz[0, 1, 0] == 42.0


def test_xyz_after_other_fields_is_zero_copy():
    fields = [
        Field("label", 0, UINT32),
        Field("x", 4, FLOAT32),
        Field("y", 8, FLOAT32),
        Field("z", 12, FLOAT32),
        Field("rgba", 16, UINT32),
    ]
    pts = RNG.normal(size=(5, 3)).astype(np.float32)
    data = _pack_points("<IfffI", [(7, *p, 9) for p in pts], 20, 5, 100)
    xyz = xyz_view(cloud_view(fields, 20, 100, 1, 5, False, data))
    assert np.shares_memory(xyz, np.frombuffer(data, np.uint8))
    np.testing.assert_array_equal(xyz[0], pts)


def test_big_endian_float64_with_count():
    fields = [
        Field("x", 0, FLOAT64),
        Field("y", 8, FLOAT64),
        Field("z", 16, FLOAT64),
        Field("normal", 24, INT16, 3),
    ]
    pts = RNG.normal(size=(4, 3))
    values = [(*p, i, -i, 2 * i) for i, p in enumerate(pts)]
    data = _pack_points(">dddhhh", values, 32, 4, 128)
    view = cloud_view(fields, 32, 128, 1, 4, True, data)
    np.testing.assert_array_equal(view["normal"][0, 3], [3, -3, 6])
    xyz = xyz_view(view)
    assert xyz.dtype == np.float32
    np.testing.assert_array_equal(xyz[0], pts.astype(np.float32))


def test_finite_mask_nan_inf_and_out_of_float32_range():
    fields = [Field("x", 0, FLOAT64), Field("y", 8, FLOAT64), Field("z", 16, FLOAT64)]
    values = [
        (1.0, 2.0, 3.0),
        (np.nan, 0.0, 1.0),
        (0.0, np.inf, 1.0),
        (1e30, 0.0, 1.0),
        (0.0, 0.0, 1e300),
        (0.0, -np.inf, np.nan),
    ]
    data = _pack_points("<ddd", values, 24, 6, 144)
    xyz = xyz_view(cloud_view(fields, 24, 144, 1, 6, False, data))
    # 1e30 is a float32 number (the crop box removes it); 1e300 overflows float32 to inf
    np.testing.assert_array_equal(finite_mask(xyz)[0], [True, False, False, True, False, False])


def test_zero_points():
    fields = [Field("x", 0, FLOAT32), Field("y", 4, FLOAT32), Field("z", 8, FLOAT32)]
    assert cloud_view(fields, 12, 0, 0, 0, False, b"").shape == (0, 0)
    assert xyz_view(cloud_view(fields, 12, 0, 1, 0, False, b"")).shape == (1, 0, 3)


XYZ = [Field("x", 0, FLOAT32), Field("y", 4, FLOAT32), Field("z", 8, FLOAT32)]


@pytest.mark.parametrize(
    "fields, point_step, row_step, height, width, size, error, match",
    [
        (XYZ, 12, 48, 2, 4, 95, DataLengthError, "95 bytes but row_step x height = 48 x 2"),
        (XYZ, 12, 48, 2, 4, 97, DataLengthError, "= 96"),
        (XYZ, 12, 40, 2, 4, 80, RowStepError, "row_step 40 < width x point_step"),
        (XYZ, 10, 40, 2, 4, 80, PointStepError, "'z' ends at byte 12"),
        (XYZ[:2], 12, 48, 2, 4, 96, MissingFieldError, "no field z"),
        ([], 12, 48, 2, 4, 96, MissingFieldError, "no field x, y, z"),
        ([Field("x", 0, 9), *XYZ[1:]], 12, 48, 2, 4, 96, DatatypeError, "unsupported datatype 9"),
        ([Field("x", 0, UINT32), *XYZ[1:]], 12, 48, 2, 4, 96, DatatypeError, "FLOAT32 or FLOAT64"),
        ([Field("x", 0, FLOAT32, 3), *XYZ[1:]], 12, 48, 2, 4, 96, DatatypeError, "got 3 x f4"),
        ([*XYZ, Field("x", 0, FLOAT32)], 12, 48, 2, 4, 96, FieldError, "appears twice"),
        ([*XYZ, Field("rgb", 12, UINT32, 0)], 16, 64, 2, 4, 128, FieldError, "count 0"),
        (XYZ, 2**32 - 1, 48, 2, 4, 96, FieldError, "point_step 4294967295 exceeds"),  # numpy's limit
    ],
)
def test_layout_errors(fields, point_step, row_step, height, width, size, error, match):
    with pytest.raises(error, match=match) as info:
        cloud_view(fields, point_step, row_step, height, width, False, bytes(size))
    assert isinstance(info.value, ValueError)


def test_outgoing_xyz_bytes():
    pts = RNG.normal(size=(5, 3)).astype(np.float32)
    buf = xyz_buffer(pts)
    assert buf.data == b"".join(struct.pack("<fff", *p) for p in pts)
    assert (buf.point_step, buf.row_step, buf.height, buf.width) == (12, 60, 1, 5)
    assert [tuple(f) for f in buf.fields] == [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1)]
    assert buf.is_dense
    back = xyz_view(
        cloud_view(buf.fields, buf.point_step, buf.row_step, buf.height, buf.width, False, buf.data)
    )
    np.testing.assert_array_equal(back[0], pts)


def test_outgoing_openni_organized_bytes():
    pts = RNG.normal(size=(2, 3, 3)).astype(np.float32)
    pts[1, 1] = np.nan
    buf = openni_buffer(pts)
    assert buf.data == b"".join(struct.pack("<fff4x", *p) for p in pts.reshape(-1, 3))
    assert (buf.point_step, buf.row_step, buf.height, buf.width, buf.is_dense) == (16, 48, 2, 3, False)


def test_outgoing_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        xyz_buffer(np.zeros((4, 2)))


def test_message_wrappers_byte_for_byte():
    pytest.importorskip("sensor_msgs")
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import Header

    from loadshare_ros.nodes.conversions import cloud_from_points, cloud_to_array, cloud_to_xyz

    header = Header(frame_id="camera_depth_optical_frame")
    header.stamp.sec, header.stamp.nanosec = 12, 345
    pts = RNG.normal(size=(4, 3)).astype(np.float32)
    msg = cloud_from_points(header, pts)
    assert bytes(msg.data) == b"".join(struct.pack("<fff", *p) for p in pts)
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 4, 12, 48)
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
        ("x", 0, PointField.FLOAT32, 1),
        ("y", 4, PointField.FLOAT32, 1),
        ("z", 8, PointField.FLOAT32, 1),
    ]
    assert msg.header.frame_id == "camera_depth_optical_frame" and msg.header.stamp.nanosec == 345
    np.testing.assert_array_equal(cloud_to_xyz(msg)[0], pts)

    openni = cloud_from_points(header, pts.reshape(2, 2, 3), layout="openni")
    assert (openni.height, openni.width, openni.point_step, openni.row_step) == (2, 2, 16, 32)
    assert bytes(openni.data) == b"".join(struct.pack("<fff4x", *p) for p in pts)

    # a hand-built message: label u32, then x y z, rgba; unorganized
    hand = PointCloud2(height=1, width=2, point_step=20, row_step=40, is_bigendian=False)
    hand.fields = [
        PointField(name=n, offset=o, datatype=t, count=1)
        for n, o, t in [("label", 0, 6), ("x", 4, 7), ("y", 8, 7), ("z", 12, 7), ("rgba", 16, 6)]
    ]
    hand.data = _pack_points("<IfffI", [(20, 1.0, 2.0, 3.0, 0xFF0000FF), (1, -1.0, 0.5, 2.5, 7)], 20, 2, 40)
    arr = cloud_to_array(hand)
    np.testing.assert_array_equal(arr["label"], [[20, 1]])
    np.testing.assert_array_equal(cloud_to_xyz(hand)[0], [[1, 2, 3], [-1, 0.5, 2.5]])
    with pytest.raises(ValueError, match="layout"):
        cloud_from_points(header, pts, layout="xyzrgb")
