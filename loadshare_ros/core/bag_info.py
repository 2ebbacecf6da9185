"""What a rosbag2 recording holds about itself (``core.rosbag``): its topics with their types,
message counts, recorded offered QoS and RIHS01 type hashes, and its storage and time span."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class QosSpec:
    """An offered QoS profile as rosbag2 records it (the fields a player needs).

    Attributes:
        reliability: ``reliable`` or ``best_effort``.
        durability: ``volatile`` or ``transient_local``.
        history: ``keep_last`` or ``keep_all``.
        depth: history depth.
    """

    reliability: str = "best_effort"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 5


# What a depth driver offers (rclcpp::SensorDataQoS): best effort, volatile, keep last 5.
SENSOR_DATA_QOS = QosSpec()


@dataclasses.dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag.

    Attributes:
        name, msgtype: topic name and ROS 2 type (``pkg/msg/Name``).
        count: number of messages.
        qos: the offered QoS profiles recorded for it (may be empty).
        type_hash: RIHS01 type description hash ('' if the bag has none).
    """

    name: str
    msgtype: str
    count: int
    qos: tuple[QosSpec, ...]
    type_hash: str


@dataclasses.dataclass(frozen=True)
class BagInfo:
    """What ``ros2 bag info`` shows: storage, version, counts, topics, time span [ns]."""

    path: str
    storage: str
    version: int
    compression: str
    message_count: int
    start_ns: int
    duration_ns: int
    topics: tuple[TopicInfo, ...]
    custom_data: dict

    def topic(self, name: str) -> TopicInfo:
        return next(t for t in self.topics if t.name == name)
