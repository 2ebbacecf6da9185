"""Message <-> numpy conversions shared by every node (the core never sees a message)."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion, Vector3, Wrench
from std_msgs.msg import Float64MultiArray, MultiArrayDimension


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
    pose.orientation = Quaternion(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]),
                                  w=float(quat[3]))
    return pose


def pose_array_to_arrays(msg: PoseArray) -> tuple[np.ndarray, np.ndarray]:
    """(positions (N, 3), quaternions (N, 4)) of a PoseArray."""
    if not msg.poses:
        return np.zeros((0, 3)), np.zeros((0, 4))
    data = np.array([[p.position.x, p.position.y, p.position.z, p.orientation.x,
                      p.orientation.y, p.orientation.z, p.orientation.w] for p in msg.poses])
    return data[:, :3], data[:, 3:]


def pose_array_from_arrays(header, positions: np.ndarray, quats: np.ndarray) -> PoseArray:
    msg = PoseArray(header=header)
    msg.poses = [pose_from_arrays(p, q) for p, q in zip(positions, quats)]
    return msg


def pose_stamped_to_arrays(msg: PoseStamped) -> tuple[np.ndarray, np.ndarray]:
    return pose_to_arrays(msg.pose)


def wrench_from_arrays(force: np.ndarray, torque: np.ndarray) -> Wrench:
    return Wrench(force=Vector3(x=float(force[0]), y=float(force[1]), z=float(force[2])),
                  torque=Vector3(x=float(torque[0]), y=float(torque[1]), z=float(torque[2])))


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
