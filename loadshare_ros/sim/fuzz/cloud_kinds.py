"""Kinds of malformed PointCloud2: layouts that do not describe their data (truncated bytes,
wrong datatypes, offsets, steps and sizes, missing fields, flipped endianness, random points)."""

from __future__ import annotations

import numpy as np

from loadshare_ros.core.pointcloud import FLOAT32, FLOAT64, cloud_dtype
from loadshare_ros.sim.fuzz.kinds import choice, cloud_fields, cloud_points, kind
from loadshare_ros.sim.fuzz.messages import POINTCLOUD2, UINT32_MAX, serialize


@kind(POINTCLOUD2)
def truncated_data(msg, rng):
    """The point data cut by a byte up to all of it (the layout unchanged)."""
    n = len(msg.data)
    msg.data = msg.data[: int(rng.integers(0, n))] if n else msg.data
    return serialize(msg)


@kind(POINTCLOUD2)
def wrong_datatype(msg, rng):
    """A field's datatype unknown (0, 9, 255), an integer type, or FLOAT64 over float32 bytes."""
    f = msg.fields[int(rng.integers(len(msg.fields)))]
    f.datatype = int(choice(rng, (0, 1, 2, 4, 5, 6, 9, 255, FLOAT64 if f.datatype == FLOAT32 else FLOAT32)))
    return serialize(msg)


@kind(POINTCLOUD2)
def wrong_offset(msg, rng):
    """A field's offset beyond the point, overlapping another, or the largest uint32."""
    f = msg.fields[int(rng.integers(len(msg.fields)))]
    f.offset = int(choice(rng, (msg.point_step, msg.point_step - 1, 2, 1, UINT32_MAX)))
    return serialize(msg)


@kind(POINTCLOUD2)
def wrong_steps(msg, rng):
    """point_step or row_step zero, one short, odd or huge (the data unchanged)."""
    attr = choice(rng, ("point_step", "row_step"))
    value = getattr(msg, attr)
    setattr(msg, attr, int(choice(rng, (0, 1, value - 1, value + 1, 3, UINT32_MAX))))
    return serialize(msg)


@kind(POINTCLOUD2)
def zero_size(msg, rng):
    """Height or width zero while the data holds points, or everything zero."""
    change = choice(rng, ("height", "width", "all"))
    if change == "height":
        msg.height = 0
    elif change == "width":
        msg.width = 0
    else:
        msg.height = msg.width = msg.point_step = msg.row_step = 0
    return serialize(msg)


def _repack(msg, points: np.ndarray, height: int, width: int, row_pad: int) -> None:
    row = points.reshape(height, width).view(np.uint8).reshape(height, -1)
    padded = np.zeros((height, row.shape[1] + row_pad), np.uint8)
    padded[:, : row.shape[1]] = row
    msg.height, msg.width, msg.row_step = height, width, padded.shape[1]
    msg.data = padded.reshape(-1)


@kind(POINTCLOUD2)
def odd_size(msg, rng):
    """Well-formed but odd: one point, a 7 x 13 image, rows padded by 3 bytes, unaligned points."""
    points = cloud_points(msg)
    if not len(points):
        return serialize(msg)
    shape = choice(rng, ("one", "7x13", "row_padding", "unaligned"))
    if shape == "one":
        _repack(msg, points[:1], 1, 1, 0)
    elif shape == "7x13":
        _repack(msg, cloud_points(msg, rng.integers(len(points), size=91)), 7, 13, 0)
    elif shape == "row_padding":
        width = max(1, min(len(points), msg.width))
        height = len(points) // width
        _repack(msg, points[: height * width], height, width, 3)
    else:  # one more byte per point: float32 fields no longer 4-byte aligned
        step = msg.point_step + 1
        data = np.zeros((len(points), step), np.uint8)
        data[:, : msg.point_step] = points.view(np.uint8).reshape(len(points), -1)
        msg.height, msg.width, msg.point_step, msg.row_step = 1, len(points), step, step * len(points)
        msg.data = data.reshape(-1)
    return serialize(msg)


@kind(POINTCLOUD2)
def missing_field(msg, rng):
    """One of the fields removed, or all of them."""
    if rng.random() < 0.2:
        msg.fields = []
    elif msg.fields:
        del msg.fields[int(rng.integers(len(msg.fields)))]
    return serialize(msg)


@kind(POINTCLOUD2)
def field_count(msg, rng):
    """A field's count zero, three or the largest uint32."""
    f = msg.fields[int(rng.integers(len(msg.fields)))]
    f.count = int(choice(rng, (0, 3, UINT32_MAX)))
    return serialize(msg)


@kind(POINTCLOUD2)
def endian_flipped(msg, rng):
    """is_bigendian flipped, the data left as it was (every value byte-swapped garbage)."""
    msg.is_bigendian = not msg.is_bigendian
    return serialize(msg)


@kind(POINTCLOUD2)
def big_endian_cloud(msg, rng):
    """A correct big-endian cloud: is_bigendian set and every field's bytes swapped."""
    points = cloud_points(msg)
    swapped = cloud_points(msg)
    dtype = cloud_dtype(cloud_fields(msg), msg.point_step, not msg.is_bigendian, require=())
    swapped = swapped.view(np.uint8).reshape(len(points), -1).view(dtype).reshape(-1)  # the padding kept
    for f in msg.fields:
        swapped[f.name] = points[f.name]
    msg.is_bigendian = not msg.is_bigendian
    msg.data = np.frombuffer(swapped.tobytes(), dtype=np.uint8)
    return serialize(msg)


@kind(POINTCLOUD2)
def random_points(msg, rng):
    """Well-formed, but the points random: a cube of noise, one spot, or a far plane."""
    points = cloud_points(msg)
    names = [f.name for f in msg.fields if f.datatype in (FLOAT32, FLOAT64)]
    shape = choice(rng, ("noise", "spot", "plane"))
    for i, name in enumerate(names):
        if shape == "noise":
            values = rng.uniform(-5.0, 5.0, len(points))
        elif shape == "spot":
            values = np.full(len(points), 0.5 + 0.1 * i)
        else:
            values = rng.uniform(-50.0, 50.0, len(points)) if i < 2 else np.full(len(points), 80.0)
        points[name] = values
    msg.data = np.frombuffer(points.tobytes(), dtype=np.uint8)
    return serialize(msg)
