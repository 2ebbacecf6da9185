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


# support planes remembered by stamp, for the one of the object's frame: the detector latches the
# object some frames after the plane of its frame came
PLANE_HISTORY = 64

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

    A planner plans with the support plane of the frame its object was latched in (the
    ``latch_topic`` message's stamp, ``plane``). Which plane it kept first depends on when it
    matched cloud_filter and when it got a core; the latched frame's plane does not, so a replay
    repeats to the bit.

    Args:
        latch_topic: the planner's input latched with the object (object_cloud, object_cog);
            None for a planner that does not plan in the object's frame.
    """

    def __init__(self, latch_topic: str | None = None) -> None:
        self.messages: dict[str, Any] = {}
        self.latch_topic = latch_topic
        self._planes: dict[int, Any] = {}  # support planes by stamp, the last PLANE_HISTORY
        self._clock = StampClock()  # of support_plane, the per-frame input of every planner
        self._reset_at: int | None = None  # the newest support-plane stamp when reset [ns]

    def get(self, topic: str) -> Any:
        return self.messages.get(topic)

    def __getitem__(self, topic: str) -> Any:
        return self.messages[topic]

    def __contains__(self, topic: str) -> bool:
        return topic in self.messages

    def offer(self, topic: str, msg) -> Offer:
        """Keep ``msg`` as the input of ``topic`` if it replans (``replans``), if it is the support
        plane of the latched object's frame, or if it is a human grasp replacing one older than
        the latch (``stale_grasp``); stale and unmoved messages are not kept."""
        stamp = stamp_ns(msg.header.stamp)
        jumped = topic == "support_plane" and self._clock.jumped_back(stamp) > 0.0
        if jumped:
            self.forget()
        elif self._reset_at is not None and stamp <= self._reset_at:
            return Offer.STALE
        if topic == "support_plane" and self.latch_topic is not None and stamp not in self._planes:
            remember(self._planes, stamp, msg, PLANE_HISTORY)  # a frame's first plane
        if not (jumped or self._replaces(topic, stamp) or replans(topic, self.messages.get(topic), msg)):
            return Offer.KEPT
        self.messages[topic] = msg
        return Offer.NEW_RECORDING if jumped else Offer.REPLAN

    def _latch(self) -> Any:
        """The kept latched-object message (None without one, or without a ``latch_topic``)."""
        return self.messages.get(self.latch_topic) if self.latch_topic is not None else None

    def _replaces(self, topic: str, stamp: int) -> bool:
        """Whether a message that did not move replaces the kept one all the same."""
        if topic == "human_grasp":
            return self.stale_grasp()
        latch, kept = self._latch(), self.messages.get(topic)
        return (
            topic == "support_plane"
            and latch is not None
            and stamp_ns(latch.header.stamp) == stamp
            and (kept is None or stamp_ns(kept.header.stamp) != stamp)
        )

    def plane(self) -> Any:
        """The support plane to plan with: the one of the latched object's frame while the kept
        one has not moved from it, else the kept one (None before any)."""
        kept = self.messages.get("support_plane")
        latch = self._latch()
        paired = self._planes.get(stamp_ns(latch.header.stamp)) if latch is not None else None
        return paired if paired is not None and kept is not None and not plane_moved(paired, kept) else kept

    def stale_grasp(self) -> bool:
        """Whether the kept human grasp is older than the kept latched object (``latch_topic``): a
        grasp of the lift before, which the next one replaces however close."""
        kept = self.messages.get("human_grasp")
        latch = self._latch()
        return kept is not None and latch is not None and older_than_latch(kept, latch)

    def forget(self) -> None:
        """Forget every input (a new recording)."""
        self.messages.clear()
        self._planes.clear()
        self._reset_at = None

    def reset(self) -> None:
        """Forget every input for a new lift. Until a new recording, messages stamped at or before
        the newest support plane so far are stale: what the upstream nodes, still working on the
        lift before, publish after it."""
        newest = self._clock.newest
        self.forget()
        self._reset_at = newest
