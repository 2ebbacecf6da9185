"""PointCloud2 layouts as numpy arrays, without the message type.

A PointCloud2 is a byte buffer of ``height`` rows of ``row_step`` bytes, each row holding
``width`` points of ``point_step`` bytes; every field (name, offset, datatype, count) sits at
its offset inside a point. ``cloud_view`` turns any such layout (fields in any order, padding
inside points and at row ends, organized or not, either byte order) into a zero-copy structured
array of shape (height, width) — organized clouds are (rows, columns) as in an image.

The layout is validated first: each problem raises its own ``CloudLayoutError`` subclass with
the numbers that show what is wrong, so a node can report it and carry on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from loadshare_ros.core.errors import LoadshareError

# sensor_msgs/PointField datatype constants
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
DATATYPES = {
    INT8: "i1",
    UINT8: "u1",
    INT16: "i2",
    UINT16: "u2",
    INT32: "i4",
    UINT32: "u4",
    FLOAT32: "f4",
    FLOAT64: "f8",
}
COORDINATE_TYPES = (FLOAT32, FLOAT64)
# Coordinates beyond this [m] are no measurement (drivers mark invalid pixels with 1e30 or Inf).
MAX_COORDINATE = 1e3
MAX_POINT_STEP = 2**31 - 1  # [bytes] the largest item numpy describes (a C int)


class Field(NamedTuple):
    """One sensor_msgs/PointField: ``count`` values of ``datatype`` at byte ``offset``."""

    name: str
    offset: int
    datatype: int
    count: int = 1  # type: ignore[assignment]  # PointField's name, shadowing tuple.count


XYZ_FIELDS = (Field("x", 0, FLOAT32), Field("y", 4, FLOAT32), Field("z", 8, FLOAT32))


class CloudLayoutError(LoadshareError):
    """A PointCloud2 whose layout cannot be read; subclasses name the problem."""


class DataLengthError(CloudLayoutError):
    def __init__(self, length: int, row_step: int, height: int) -> None:
        self.length, self.row_step, self.height = length, row_step, height
        super().__init__(
            f"data holds {length} bytes but row_step x height = {row_step} x {height} = {row_step * height}"
        )


class RowStepError(CloudLayoutError):
    def __init__(self, row_step: int, width: int, point_step: int) -> None:
        self.row_step, self.width, self.point_step = row_step, width, point_step
        super().__init__(
            f"row_step {row_step} < width x point_step = {width} x {point_step} = {width * point_step}"
        )


class PointStepError(CloudLayoutError):
    def __init__(self, point_step: int, field: Field, end: int) -> None:
        self.point_step, self.field, self.end = point_step, field, end
        super().__init__(
            f"point_step {point_step} is smaller than the fields: {field.name!r} ends at byte {end}"
        )


class MissingFieldError(CloudLayoutError):
    def __init__(self, missing: Sequence[str], names: Sequence[str]) -> None:
        self.missing, self.names = tuple(missing), tuple(names)
        super().__init__(f"cloud has no field {', '.join(missing)} (fields: {', '.join(names) or 'none'})")


class DatatypeError(CloudLayoutError):
    def __init__(self, field: Field, reason: str) -> None:
        self.field = field
        super().__init__(f"field {field.name!r}: {reason}")


class FieldError(CloudLayoutError):
    """Duplicate field names, negative offsets or counts below 1, a point_step beyond
    ``MAX_POINT_STEP``."""


@dataclasses.dataclass(frozen=True)
class CloudBuffer:
    """An outgoing PointCloud2 as plain values (the node copies them into a message)."""

    fields: tuple[Field, ...]
    point_step: int
    row_step: int
    height: int
    width: int
    data: bytes
    is_bigendian: bool = False
    is_dense: bool = True


def cloud_dtype(
    fields: Sequence[Field],
    point_step: int,
    is_bigendian: bool = False,
    require: Sequence[str] = ("x", "y", "z"),
) -> np.dtype:
    """The structured dtype of one point (itemsize ``point_step``), after checking the layout.

    Args:
        fields: the message's fields, any order.
        point_step: bytes per point.
        is_bigendian: byte order of the data.
        require: field names that must be present (as float32 or float64 coordinates).
    Raises:
        FieldError, DatatypeError, PointStepError, MissingFieldError.
    """
    order = ">" if is_bigendian else "<"
    if point_step > MAX_POINT_STEP:
        raise FieldError(f"point_step {point_step} exceeds the largest point, {MAX_POINT_STEP} bytes")
    names, formats, offsets = [], [], []
    for f in fields:
        f = Field(*f)
        if f.name in names:
            raise FieldError(f"field {f.name!r} appears twice")
        if f.offset < 0 or f.count < 1:
            raise FieldError(f"field {f.name!r}: offset {f.offset} or count {f.count} out of range")
        code = DATATYPES.get(f.datatype)
        if code is None:
            raise DatatypeError(f, f"unsupported datatype {f.datatype} (PointField knows 1-8)")
        if f.name in require and (f.datatype not in COORDINATE_TYPES or f.count != 1):
            raise DatatypeError(f, f"coordinates must be one FLOAT32 or FLOAT64, got {f.count} x {code}")
        end = f.offset + np.dtype(code).itemsize * f.count
        if end > point_step:
            raise PointStepError(point_step, f, end)
        names.append(f.name)
        formats.append(np.dtype(order + code) if f.count == 1 else np.dtype((order + code, (f.count,))))
        offsets.append(f.offset)
    missing = [n for n in require if n not in names]
    if missing:
        raise MissingFieldError(missing, names)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})


def cloud_view(
    fields: Sequence[Field],
    point_step: int,
    row_step: int,
    height: int,
    width: int,
    is_bigendian: bool,
    data,
    require: Sequence[str] = ("x", "y", "z"),
) -> np.ndarray:
    """Zero-copy structured view of a PointCloud2 buffer.

    Args:
        fields, point_step, row_step, height, width, is_bigendian: the message's layout.
        data: the message's bytes (anything with the buffer protocol: array.array, bytes...).
        require: fields that must be present as coordinates.
    Returns:
        (height, width) structured array over ``data`` (read-only if ``data`` is).
    Raises:
        CloudLayoutError: the layout does not describe ``data`` (see ``cloud_dtype``), or
            ``len(data) != row_step * height``, or ``row_step < width * point_step``.
    """
    dtype = cloud_dtype(fields, point_step, is_bigendian, require)
    buf = np.frombuffer(data, dtype=np.uint8)
    if height < 0 or width < 0:
        raise FieldError(f"negative height {height} or width {width}")
    if buf.size != row_step * height:
        raise DataLengthError(buf.size, row_step, height)
    if height and row_step < width * point_step:
        raise RowStepError(row_step, width, point_step)
    if height * width == 0:
        return np.zeros((height, width), dtype=dtype)
    return np.ndarray((height, width), dtype=dtype, buffer=buf, strides=(row_step, point_step))


def xyz_view(cloud: np.ndarray) -> np.ndarray:
    """(..., 3) float32 coordinates [m] of a structured cloud (``cloud_view``'s result).

    Zero-copy when x, y, z are consecutive native float32 (the usual drivers' layout); a
    converted copy otherwise (float64 or big-endian). float64 values beyond the float32 range
    become +-inf, so ``finite_mask`` drops them.
    """
    fields = cloud.dtype.fields
    if fields is None:
        raise CloudLayoutError("the cloud has no named fields")
    (tx, ox), (ty, oy), (tz, oz) = (fields[n][:2] for n in "xyz")
    if tx == ty == tz == np.dtype(np.float32) and oy == ox + 4 and oz == ox + 8:
        x = cloud["x"]
        return np.lib.stride_tricks.as_strided(x, x.shape + (3,), x.strides + (4,), writeable=False)
    out = np.empty(cloud.shape + (3,), dtype=np.float32)
    with np.errstate(over="ignore"):
        for i, n in enumerate("xyz"):
            out[..., i] = cloud[n]
    return out


def finite_mask(xyz: np.ndarray) -> np.ndarray:
    """(...,) bool: all three coordinates finite (neither NaN nor +-inf)."""
    return np.isfinite(xyz).all(axis=-1)


def measured_mask(xyz: np.ndarray) -> np.ndarray:
    """(...,) bool: all three coordinates within ``MAX_COORDINATE`` (so neither NaN nor +-inf)."""
    with np.errstate(invalid="ignore"):
        return np.all(np.abs(xyz) <= MAX_COORDINATE, axis=-1)


def xyz_buffer(points: np.ndarray) -> CloudBuffer:
    """An x y z float32 cloud (point_step 12); (N, 3) unorganized or (H, W, 3) organized [m]."""
    return _pack(points, 3, XYZ_FIELDS)


def openni_buffer(points: np.ndarray) -> CloudBuffer:
    """The openni driver's layout: x y z float32 and 4 bytes of padding (point_step 16).

    Args:
        points: (N, 3) unorganized or (H, W, 3) organized coordinates [m]; NaN for no depth.
    """
    return _pack(points, 4, XYZ_FIELDS)


def table_buffer(columns: Sequence[str], values: np.ndarray) -> CloudBuffer:
    """A table as an unorganized cloud: one point per row, one FLOAT64 field per named column.

    Args:
        columns: the field names, in order (x y z first where the rows have a position, so that
            RViz draws them).
        values: (N, len(columns)) the rows.
    """
    values = np.asarray(values, dtype="<f8")
    if values.ndim != 2 or values.shape[1] != len(columns):
        raise ValueError(f"values must be (N, {len(columns)}), got {values.shape}")
    fields = tuple(Field(name, 8 * k, FLOAT64) for k, name in enumerate(columns))
    step = 8 * len(columns)
    data = np.ascontiguousarray(values).tobytes()
    return CloudBuffer(
        fields, step, step * len(values), 1, len(values), data, is_dense=bool(np.isfinite(values).all())
    )


def _pack(points: np.ndarray, stride: int, fields: tuple[Field, ...]) -> CloudBuffer:
    points = np.asarray(points)
    if points.ndim not in (2, 3) or points.shape[-1] != 3:
        raise ValueError(f"points must be (N, 3) or (H, W, 3), got {points.shape}")
    height, width = points.shape[:2] if points.ndim == 3 else (1, points.shape[0])
    packed = np.zeros((height, width, stride), dtype="<f4")
    packed[..., :3] = points.reshape(height, width, 3)
    dense = bool(np.isfinite(packed[..., :3]).all())
    return CloudBuffer(
        fields, 4 * stride, 4 * stride * width, height, width, packed.tobytes(), is_dense=dense
    )
