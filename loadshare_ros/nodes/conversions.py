"""Message <-> numpy conversions shared by every node (the core never sees a message)."""

from __future__ import annotations

import array
import math
import struct
from typing import NamedTuple

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import (
    Point,
    Pose,
    PoseArray,
    Quaternion,
    Transform,
    TransformStamped,
    Vector3,
    Wrench,
)
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension

from loadshare_ros.core.frames import pose_matrix
from loadshare_ros.core.pointcloud import (
    CloudBuffer,
    CloudLayoutError,
    Field,
    cloud_view,
    openni_buffer,
    xyz_buffer,
    xyz_view,
)


def point_to_array(p: Point) -> np.ndarray:
    """(3,) array of a geometry_msgs Point (or Vector3)."""
    return np.array([p.x, p.y, p.z], dtype=float)


def pose_to_arrays(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), quaternion (4,) x y z w) of a Pose."""
    o = pose.orientation
    return point_to_array(pose.position), np.array([o.x, o.y, o.z, o.w], dtype=float)


def pose_from_arrays(position: np.ndarray, quat: np.ndarray) -> Pose:
    pose = Pose()
    pose.position = Point(x=float(position[0]), y=float(position[1]), z=float(position[2]))
    pose.orientation = Quaternion(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]), w=float(quat[3]))
    return pose


def transform_to_matrix(t: Transform, name: str = "a transform") -> np.ndarray:
    """(4, 4) matrix of a Transform. Raises ValueError (naming ``name``) when not finite or the
    quaternion is zero."""
    v, q = t.translation, t.rotation
    return pose_matrix((v.x, v.y, v.z, q.x, q.y, q.z, q.w), name)


def transform_from_pose(header: Header, child: str, pose) -> TransformStamped:
    """``child``'s pose (x y z qx qy qz qw) in ``header.frame_id`` as a TransformStamped."""
    values = [float(v) for v in pose]
    t = TransformStamped(header=header, child_frame_id=child)
    t.transform.translation = Vector3(x=values[0], y=values[1], z=values[2])
    norm = math.sqrt(sum(v * v for v in values[3:]))
    t.transform.rotation = Quaternion(**{k: v / norm for k, v in zip("xyzw", values[3:])})
    return t


def pose_array_to_arrays(msg: PoseArray) -> tuple[np.ndarray, np.ndarray]:
    """(positions (N, 3), quaternions (N, 4)) of a PoseArray."""
    if not msg.poses:
        return np.zeros((0, 3)), np.zeros((0, 4))
    data = np.array(
        [
            [
                p.position.x,
                p.position.y,
                p.position.z,
                p.orientation.x,
                p.orientation.y,
                p.orientation.z,
                p.orientation.w,
            ]
            for p in msg.poses
        ]
    )
    return data[:, :3], data[:, 3:]


def pose_array_from_arrays(header, positions: np.ndarray, quats: np.ndarray) -> PoseArray:
    msg = PoseArray(header=header)
    msg.poses = [pose_from_arrays(p, q) for p, q in zip(positions, quats)]
    return msg


def wrench_from_arrays(force: np.ndarray, torque: np.ndarray) -> Wrench:
    return Wrench(
        force=Vector3(x=float(force[0]), y=float(force[1]), z=float(force[2])),
        torque=Vector3(x=float(torque[0]), y=float(torque[1]), z=float(torque[2])),
    )


def float_array(values: np.ndarray, labels: tuple[str, ...] = ()) -> Float64MultiArray:
    """A Float64MultiArray of a 1-D or 2-D array; ``labels`` name its dimensions."""
    values = np.asarray(values, dtype=float)
    msg = Float64MultiArray()
    stride = values.size
    for i, size in enumerate(values.shape):
        label = labels[i] if i < len(labels) else f"dim{i}"
        msg.layout.dim.append(MultiArrayDimension(label=label, size=size, stride=stride))
        stride = stride // size if size else 0
    msg.data = values.ravel().tolist()
    return msg


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def cdr_stamp_ns(data: bytes) -> int:
    """The header stamp [ns] of a serialized message whose first field is a std_msgs/Header
    (little-endian CDR: the 4-byte encapsulation, then sec and nanosec), read without
    deserializing it."""
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nanosec


def stamp_from_ns(ns: int) -> Time:
    """Integer nanoseconds as builtin_interfaces/Time (``stamp_ns``'s inverse)."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def cloud_fields(msg: PointCloud2 | RawCloud) -> tuple[Field, ...]:
    """The fields of a PointCloud2 as plain ``Field`` values."""
    return tuple(Field(f.name, f.offset, f.datatype, f.count) for f in msg.fields)


def cloud_to_array(msg: PointCloud2 | RawCloud, require: tuple[str, ...] = ("x", "y", "z")) -> np.ndarray:
    """Zero-copy (height, width) structured view of a PointCloud2's data, any layout.

    Raises:
        CloudLayoutError: the layout does not describe the data (see core.pointcloud).
    """
    return cloud_view(
        cloud_fields(msg),
        msg.point_step,
        msg.row_step,
        msg.height,
        msg.width,
        msg.is_bigendian,
        msg.data,
        require,
    )


class SerializedCloudError(CloudLayoutError):
    """Serialized PointCloud2 bytes that end early or do not start with a CDR header."""


class RawCloud(NamedTuple):
    """A PointCloud2 read from its serialized bytes: the message's attributes, ``data`` a view of
    the bytes (no copy). Reads like the message for ``cloud_to_array``."""

    header: Header
    height: int
    width: int
    fields: tuple[Field, ...]
    is_bigendian: bool
    point_step: int
    row_step: int
    data: memoryview
    is_dense: bool


def cloud_from_cdr(data: bytes) -> RawCloud:
    """The PointCloud2 of serialized bytes (a ``raw=True`` subscription's), without copying the
    point data: rclpy's deserialization copies the data into a new array, 3-5 ms for a VGA cloud.

    The CDR layout: a 4-byte encapsulation header (0x0001 little-endian, 0x0000 big-endian), then
    the fields in order, each primitive aligned to its size from the end of that header; strings
    and sequences are a uint32 length followed by their elements (strings NUL-terminated).

    Raises:
        SerializedCloudError: not a CDR buffer, or the bytes end before the message does.
    """
    view = memoryview(data).cast("B")
    if len(view) < 4 or view[0] != 0 or view[1] not in (0, 1):
        raise SerializedCloudError(f"not a CDR-encapsulated message (first bytes {bytes(view[:4])!r})")
    order = "<" if view[1] == 1 else ">"
    pos = 4

    def read(fmt: str, size: int):
        nonlocal pos
        pos += -(pos - 4) % size  # alignment counts from the end of the encapsulation header
        if pos + size > len(view):
            raise SerializedCloudError(
                f"serialized PointCloud2 ends at byte {len(view)}, inside a field at byte {pos}"
            )
        value = struct.unpack_from(order + fmt, view, pos)[0]
        pos += size
        return value

    def chunk(length: int) -> memoryview:
        nonlocal pos
        if pos + length > len(view):
            raise SerializedCloudError(
                f"serialized PointCloud2 ends at byte {len(view)}, inside {length} bytes at byte {pos}"
            )
        pos += length
        return view[pos - length : pos]

    def string() -> str:
        return bytes(chunk(read("I", 4))).rstrip(b"\0").decode(errors="replace")

    stamp = Time(sec=read("i", 4), nanosec=read("I", 4))
    header = Header(stamp=stamp, frame_id=string())
    height, width = read("I", 4), read("I", 4)
    fields = tuple(Field(string(), read("I", 4), read("B", 1), read("I", 4)) for _ in range(read("I", 4)))
    is_bigendian = bool(read("B", 1))
    point_step, row_step = read("I", 4), read("I", 4)
    points = chunk(read("I", 4))
    return RawCloud(
        header, height, width, fields, is_bigendian, point_step, row_step, points, bool(read("B", 1))
    )


def xyz_from_cdr(data: bytes) -> tuple[Header, np.ndarray]:
    """The header and (height, width, 3) float32 coordinates [m] of a serialized PointCloud2,
    without copying the points: a ``raw=True`` subscription's one call in.

    Raises:
        CloudLayoutError: not a whole CDR PointCloud2 (``SerializedCloudError``), or a layout
            that does not describe its data.
    """
    msg = cloud_from_cdr(data)
    return msg.header, cloud_to_xyz(msg)


def cloud_to_xyz(msg: PointCloud2 | RawCloud) -> np.ndarray:
    """(height, width, 3) float32 coordinates [m] of a PointCloud2 (zero-copy where possible).

    Raises:
        CloudLayoutError: see ``cloud_to_array``.
    """
    return xyz_view(cloud_to_array(msg))


def cloud_from_buffer(header, buf: CloudBuffer) -> PointCloud2:
    """A PointCloud2 message holding ``buf`` (one copy of the bytes)."""
    msg = PointCloud2(
        header=header,
        height=buf.height,
        width=buf.width,
        point_step=buf.point_step,
        row_step=buf.row_step,
        is_bigendian=buf.is_bigendian,
        is_dense=buf.is_dense,
    )
    msg.fields = [
        PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in buf.fields
    ]
    data = array.array("B")
    data.frombytes(buf.data)  # assigning an array.array skips rclpy's per-byte check
    msg.data = data
    return msg


def cloud_from_points(header, points: np.ndarray, layout: str = "xyz") -> PointCloud2:
    """A PointCloud2 of x y z float32 points [m]: (N, 3) unorganized or (H, W, 3) organized.

    Args:
        layout: ``xyz`` (point_step 12) or ``openni`` (x y z + 4 padding bytes, point_step 16,
            as the openni/depth_image_proc drivers publish).
    """
    if layout not in ("xyz", "openni"):
        raise ValueError(f"layout must be 'xyz' or 'openni', got {layout!r}")
    return cloud_from_buffer(header, xyz_buffer(points) if layout == "xyz" else openni_buffer(points))


def joint_trajectory_from_arrays(
    header, joint_names, times: np.ndarray, positions: np.ndarray, velocities: np.ndarray
):
    """A trajectory_msgs/JointTrajectory: times (T,) [s], positions and velocities (T, n)."""
    # imported here: only the arm executor needs these message types
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(header=header, joint_names=list(joint_names))
    for t, q, v in zip(times, positions, velocities):
        sec, nanosec = divmod(int(round(float(t) * 1e9)), 1_000_000_000)
        msg.points.append(
            JointTrajectoryPoint(
                positions=q.tolist(),
                velocities=v.tolist(),
                time_from_start=Duration(sec=sec, nanosec=nanosec),
            )
        )
    return msg
