"""A planner's latched inputs: the latest message of each topic, and when a new one replans.

The planners' inputs are latched topics. cloud_filter republishes the support plane with every
frame and the detector the human grasp: those replace the kept message only once they moved
(``replans``). A support-plane stamp that jumps back (a looped bag, a restarted driver) starts
a new recording, and ``~/reset`` a new lift: what upstream nodes still send from before it is
stale (``LatchedInputs``).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.qos import QoSProfile

from loadshare_ros.core.errors import FrameError
from loadshare_ros.core.frames import quat_to_matrix
from loadshare_ros.nodes.common import LATCHED_QOS, PER_FRAME_QOS, StampClock
from loadshare_ros.nodes.conversions import point_to_array, pose_to_arrays, stamp_ns

# cloud_filter republishes the support plane with every cloud, its RANSAC noise included, and
# human_grasp_detector the human grasp (a moving mean of the last frames' estimates)
PLANE_MOVED_DISTANCE = 0.01  # [m]
PLANE_MOVED_ANGLE = math.radians(2.0)
GRASP_MOVED_DISTANCE = 0.01  # [m], a third of the detector's error bound


def plane_moved(kept: PoseStamped | None, new: PoseStamped) -> bool:
    """Whether a support_plane message moved beyond the tolerances from the one a planner kept
    (or there is none, the frame changed, either is not finite or not a rotation). A planner
    keeps the plane it planned with until one has moved: no replanning for noise, no drift by
    small steps, and its result depends only on the sequence of planes it received, not on when
    they came between its other inputs.
    """
    if kept is None or kept.header.frame_id != new.header.frame_id:
        return True
    (p0, q0), (p1, q1) = pose_to_arrays(kept.pose), pose_to_arrays(new.pose)
    try:
        n0, n1 = quat_to_matrix(q0)[:, 2], quat_to_matrix(q1)[:, 2]
    except FrameError:  # not a rotation (zero, NaN, overflowing): the planner reports it
        return True
    if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))):
        return True
    angle = math.acos(float(np.clip(n0 @ n1, -1.0, 1.0)))
    return angle > PLANE_MOVED_ANGLE or abs(float((p1 - p0) @ n1)) > PLANE_MOVED_DISTANCE


def point_moved(kept: PointStamped | None, new: PointStamped, distance: float = GRASP_MOVED_DISTANCE) -> bool:
    """Whether a point message (the human grasp) moved more than ``distance`` [m] from the one a
    planner kept (or there is none, the frame changed, either is not finite): as ``plane_moved``."""
    if kept is None or kept.header.frame_id != new.header.frame_id:
        return True
    p0, p1 = point_to_array(kept.point), point_to_array(new.point)
    finite = np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))
    return not finite or float(np.linalg.norm(p1 - p0)) > distance


# The topics republished with every frame, and whether a planner's new message on one moved from
# the one it kept
PER_FRAME_TOPICS = {"support_plane": plane_moved, "human_grasp": point_moved}


def replans(topic: str, kept, new) -> bool:
    """Whether a planner's new input message on ``topic`` replaces the one it ``kept`` (None: none
    yet) and replans: always, but for ``PER_FRAME_TOPICS`` only once they moved (``plane_moved``,
    ``point_moved``)."""
    moved = PER_FRAME_TOPICS.get(topic)
    return moved is None or moved(kept, new)


def planner_qos(topic: str) -> QoSProfile:
    """The QoS of a planner's subscription to one of its inputs: latched, and for the topics
    ``replans`` keeps the first of, a queue (``PER_FRAME_QOS``)."""
    return PER_FRAME_QOS if topic in PER_FRAME_TOPICS else LATCHED_QOS


def remember(history: dict, stamp: int, value, size: int) -> None:
    """Keep ``value`` under its ``stamp`` in ``history``, the last ``size`` stamps (the nodes pair
    a message with another topic's message of the same frame)."""
    history[stamp] = value
    while len(history) > size:
        del history[next(iter(history))]


NEW_RECORDING = "support_plane stamp jumped back (a looped bag, a restarted driver): forgot all inputs"


def older_than_latch(human_grasp, latched) -> bool:
    """Whether a human grasp is stamped before the object's latch (``latched``: object_cog or
    object_cloud): the detector reports a grasp only on frames after it latched the object, so
    such a grasp is from a lift before, still on its way through a busy graph."""
    return stamp_ns(human_grasp.header.stamp) < stamp_ns(latched.header.stamp)


class Offer(enum.Enum):
    """What ``LatchedInputs.offer`` did with a message."""

    REPLAN = "stored: plan again"
    KEPT = "a per-frame message that did not move: the kept one stays"
    STALE = "stamped before the last reset: an upstream output of the lift before"
    NEW_RECORDING = "a support-plane stamp jumped back: every input forgotten, this one stored"


class LatchedInputs:
    """The latest input message of each topic of one planner.

    Args:
        on_forget: called whenever the inputs are forgotten (a reset, a new recording), for the
            planner's own state derived from them.
    """

    def __init__(self, on_forget: Callable[[], None] = lambda: None) -> None:
        self.messages: dict[str, Any] = {}
        self._on_forget = on_forget
        self._clock = StampClock()  # of support_plane, the per-frame input of every planner
        self._reset_at: int | None = None  # the newest support-plane stamp when reset [ns]

    def get(self, topic: str) -> Any:
        return self.messages.get(topic)

    def __getitem__(self, topic: str) -> Any:
        return self.messages[topic]

    def __contains__(self, topic: str) -> bool:
        return topic in self.messages

    def offer(self, topic: str, msg, replace: Callable[[], bool] | None = None) -> Offer:
        """Keep ``msg`` as the input of ``topic`` if it replans (``replans``, or ``replace()``,
        called for every message that is not stale, says so); stale and unmoved messages are not
        kept."""
        stamp = stamp_ns(msg.header.stamp)
        jumped = topic == "support_plane" and self._clock.jumped_back(stamp) > 0.0
        if jumped:
            self.forget()
        elif self._reset_at is not None and stamp <= self._reset_at:
            return Offer.STALE
        wanted = replace() if replace is not None else False
        if not (jumped or wanted or replans(topic, self.messages.get(topic), msg)):
            return Offer.KEPT
        self.messages[topic] = msg
        return Offer.NEW_RECORDING if jumped else Offer.REPLAN

    def stale_grasp(self, latch_topic: str) -> bool:
        """Whether the kept human grasp is older than the kept ``latch_topic`` message (object_cog,
        object_cloud): a grasp of the lift before, which the next one replaces however close."""
        kept, latch = self.messages.get("human_grasp"), self.messages.get(latch_topic)
        return kept is not None and latch is not None and older_than_latch(kept, latch)

    def forget(self) -> None:
        """Forget every input (a new recording)."""
        self.messages.clear()
        self._reset_at = None
        self._on_forget()

    def reset(self) -> None:
        """Forget every input for a new lift. Until a new recording, messages stamped at or before
        the newest support plane so far are stale: what the upstream nodes, still working on the
        lift before, publish after it."""
        newest = self._clock.newest
        self.forget()
        self._reset_at = newest
