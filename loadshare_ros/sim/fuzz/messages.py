"""Valid messages of the nodes' input types, as ``rosbags`` message objects of the Jazzy type
store (``core.rosbag.typestore``), and their CDR bytes: what the fuzzer malforms and publishes."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from loadshare_ros.core.pointcloud import CloudBuffer
from loadshare_ros.core.rosbag import typestore

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
INPUT_TYPES = (POINTCLOUD2, POINT_STAMPED, POSE_STAMPED, POSE_ARRAY, WRENCH_STAMPED, JOINT_STATE, TF_MESSAGE)
WITH_QUATERNIONS = (POSE_STAMPED, POSE_ARRAY, TF_MESSAGE)
INT32_MAX = 2**31 - 1
UINT32_MAX = 2**32 - 1


def type_of(name: str):
    """The message class of a type name (``sensor_msgs/msg/PointCloud2``)."""
    return typestore().types[name]


# ---- constructors ------------------------------------------------------------------------------


def header(frame_id: str, stamp_ns: int):
    """A std_msgs/Header; ``stamp_ns`` [ns since the epoch]."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    stamp = type_of("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)
    return type_of("std_msgs/msg/Header")(stamp=stamp, frame_id=frame_id)


def _vector(v, name: str = "geometry_msgs/msg/Vector3"):
    return type_of(name)(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quaternion(q):
    return type_of("geometry_msgs/msg/Quaternion")(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def pose(position, quat):
    return type_of("geometry_msgs/msg/Pose")(
        position=_vector(position, "geometry_msgs/msg/Point"), orientation=_quaternion(quat)
    )


def point_stamped(hdr, xyz):
    return type_of(POINT_STAMPED)(header=hdr, point=_vector(xyz, "geometry_msgs/msg/Point"))


def pose_stamped(hdr, position, quat):
    return type_of(POSE_STAMPED)(header=hdr, pose=pose(position, quat))


def pose_array(hdr, positions, quats):
    return type_of(POSE_ARRAY)(header=hdr, poses=[pose(p, q) for p, q in zip(positions, quats)])


def wrench_stamped(hdr, force, torque):
    wrench = type_of("geometry_msgs/msg/Wrench")(force=_vector(force), torque=_vector(torque))
    return type_of(WRENCH_STAMPED)(header=hdr, wrench=wrench)


def joint_state(hdr, names: Sequence[str], positions):
    empty = np.zeros(0)
    return type_of(JOINT_STATE)(
        header=hdr,
        name=list(names),
        position=np.asarray(positions, dtype=float),
        velocity=empty,
        effort=empty,
    )


def transform_stamped(hdr, child: str, position, quat):
    tf = type_of("geometry_msgs/msg/Transform")(translation=_vector(position), rotation=_quaternion(quat))
    return type_of("geometry_msgs/msg/TransformStamped")(header=hdr, child_frame_id=child, transform=tf)


def tf_message(transforms: list):
    return type_of(TF_MESSAGE)(transforms=list(transforms))


def cloud(hdr, buf: CloudBuffer):
    """A sensor_msgs/PointCloud2 holding ``buf`` (``core.pointcloud``)."""
    pf = type_of("sensor_msgs/msg/PointField")
    fields = [pf(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in buf.fields]
    return type_of(POINTCLOUD2)(
        header=hdr,
        height=buf.height,
        width=buf.width,
        fields=fields,
        is_bigendian=buf.is_bigendian,
        point_step=buf.point_step,
        row_step=buf.row_step,
        data=np.frombuffer(buf.data, dtype=np.uint8),
        is_dense=buf.is_dense,
    )


def serialize(msg, little_endian: bool = True) -> bytes:
    """The CDR bytes of a message (what a publisher sends)."""
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__, little_endian=little_endian))


def deserialize(data: bytes, msgtype: str):
    return typestore().deserialize_cdr(data, msgtype)


def sample(msgtype: str, rng: np.random.Generator):
    """A small valid message of ``msgtype``, random values."""
    h = header("camera_depth_optical_frame", int(rng.integers(10**18, 2 * 10**18)))
    v = rng.normal(size=7)
    if msgtype == POINTCLOUD2:
        from loadshare_ros.core.pointcloud import xyz_buffer

        return cloud(h, xyz_buffer(rng.normal(size=(10, 3)).astype(np.float32)))
    if msgtype == POINT_STAMPED:
        return point_stamped(h, v[:3])
    if msgtype == POSE_STAMPED:
        return pose_stamped(h, v[:3], v[3:] / np.linalg.norm(v[3:]))
    if msgtype == POSE_ARRAY:
        return pose_array(h, [v[:3], v[:3]], [v[3:], v[3:]])
    if msgtype == WRENCH_STAMPED:
        return wrench_stamped(h, v[:3], v[3:6])
    if msgtype == JOINT_STATE:
        return joint_state(h, [f"panda_joint{i}" for i in range(1, 8)], v)
    if msgtype == TF_MESSAGE:
        return tf_message([transform_stamped(h, "child", v[:3], v[3:])])
    return type_of(msgtype)(data="not a " + msgtype)
