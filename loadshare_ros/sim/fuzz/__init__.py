"""Malformed messages of the nodes' input types, for fuzzing them (ROS-free).

Messages are ``rosbags`` message objects of the Jazzy type store (``core.rosbag.typestore``),
published as their CDR bytes: a publisher sends bytes as they are, so a malformed message can be
anything from a wrong value to bytes no deserializer accepts.

A kind of malformation is a small function ``(msg, rng) -> bytes``: it takes a valid message
(left unchanged) and returns the CDR of a malformed variant, drawn with ``rng`` (the same rng
state gives the same bytes). ``KINDS`` holds them by name with the message types they apply to;
``kinds_for(msgtype)`` lists those of one type and ``mutate(kind, msg, rng)`` makes one.

The constructors (``header``, ``pose_stamped``, ``cloud``...) build the valid messages.
"""

from loadshare_ros.sim.fuzz import cloud_kinds as _cloud_kinds  # noqa: F401  (registers its kinds)
from loadshare_ros.sim.fuzz.kinds import KINDS, Kind, choice, kind, kinds_for, mutate
from loadshare_ros.sim.fuzz.messages import (
    INPUT_TYPES,
    JOINT_STATE,
    POINT_STAMPED,
    POINTCLOUD2,
    POSE_ARRAY,
    POSE_STAMPED,
    TF_MESSAGE,
    WRENCH_STAMPED,
    cloud,
    deserialize,
    header,
    joint_state,
    point_stamped,
    pose_array,
    pose_stamped,
    sample,
    serialize,
    tf_message,
    transform_stamped,
    wrench_stamped,
)

__all__ = [
    "INPUT_TYPES",
    "JOINT_STATE",
    "KINDS",
    "POINTCLOUD2",
    "POINT_STAMPED",
    "POSE_ARRAY",
    "POSE_STAMPED",
    "TF_MESSAGE",
    "WRENCH_STAMPED",
    "Kind",
    "choice",
    "cloud",
    "deserialize",
    "header",
    "joint_state",
    "kind",
    "kinds_for",
    "mutate",
    "point_stamped",
    "pose_array",
    "pose_stamped",
    "sample",
    "serialize",
    "tf_message",
    "transform_stamped",
    "wrench_stamped",
]
