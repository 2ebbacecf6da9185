"""The arm base's pose in the cloud frame: the ``base_pose`` parameter, or ``/tf_static``.

A cell with a TF tree (robot_state_publisher for the arm, a calibration for the camera mount)
already knows where the base stands; ``base_frame`` names the base's frame in it and the nodes
that need the base (cloud_filter with ``crop.frame: base``, arm_executor) look it up from the
cloud's frame instead of reading ``base_pose``. Only static transforms are read: the camera and
the base do not move during a lift.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

from loadshare_ros.core.errors import FrameError
from loadshare_ros.core.frames import TransformTree, pose_tuple
from loadshare_ros.nodes.common import ERROR, LoadshareNode
from loadshare_ros.nodes.conversions import transform_to_matrix

# tf2_ros's static listener: every publisher's latched message, each holding many transforms
TF_STATIC_QOS = QoSProfile(
    depth=100,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
TF_STATIC_TOPIC = "/tf_static"


class StaticTransforms:
    """The ``/tf_static`` tree as one node hears it.

    Args:
        node: the node that subscribes (bad transforms become its ERROR diagnostics).
        on_change: called after every TFMessage, once its transforms are stored.
    """

    def __init__(self, node: LoadshareNode, on_change: Callable[[], None] = lambda: None) -> None:
        self._node, self._on_change = node, on_change
        self.tree = TransformTree()
        node.create_subscription(TFMessage, TF_STATIC_TOPIC, self._on_tf, TF_STATIC_QOS)

    def _on_tf(self, msg: TFMessage) -> None:
        for t in msg.transforms:
            parent, child = t.header.frame_id, t.child_frame_id
            try:
                self.tree.set(parent, child, transform_to_matrix(t.transform, f"{parent} -> {child}"))
            except FrameError as exc:
                self._node.diagnostics.count("bad_transforms")
                self._node.diagnostics.report(ERROR, f"{TF_STATIC_TOPIC}: ignored {exc}")
        self._on_change()

    def base_config(self, config: Any, frame: str) -> Any | None:
        """``config`` whose ``base_pose`` places the base in ``frame``: unchanged while
        ``base_frame`` is empty, else the looked-up pose (None until /tf_static connects them)."""
        if not config.base_frame:
            return config
        pose = self.tree.lookup(frame, config.base_frame)
        return None if pose is None else _with_base_pose(config, pose_tuple(pose))


def waiting_message(config: Any, frame: str) -> str:
    return (
        f"waiting for {TF_STATIC_TOPIC} to connect the cloud's frame '{frame}' to base_frame "
        f"'{config.base_frame}'"
    )


@functools.lru_cache(maxsize=8)
def _with_base_pose(config: Any, pose: tuple[float, ...]) -> Any:
    # cached: every cloud asks again, and the config's validation is not free
    return dataclasses.replace(config, base_pose=pose)
