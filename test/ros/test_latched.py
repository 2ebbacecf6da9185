"""A planner's latched inputs: which messages replan, a new recording, stale outputs after a reset."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, PointStamped, PoseStamped
from std_msgs.msg import Header

from loadshare_ros.core.frames import frame_from_z, matrix_to_quat
from loadshare_ros.nodes.conversions import pose_from_arrays
from loadshare_ros.nodes.latched import (
    LatchedInputs,
    Offer,
    older_than_latch,
    plane_moved,
    point_moved,
    replans,
)


def _plane(height: float, tilt_deg: float = 0.0, frame: str = "cam") -> PoseStamped:
    t = np.radians(tilt_deg)
    quat = matrix_to_quat(frame_from_z(np.array([np.sin(t), 0.0, np.cos(t)])))
    return PoseStamped(header=Header(frame_id=frame), pose=pose_from_arrays([0.0, 0.0, height], quat))


def test_plane_moved_beyond_1_cm_or_2_degrees():
    kept = _plane(0.5)
    assert plane_moved(None, kept)
    assert not plane_moved(kept, _plane(0.509)) and plane_moved(kept, _plane(0.511))
    assert not plane_moved(kept, _plane(0.5, 1.9)) and plane_moved(kept, _plane(0.5, 2.1))
    assert plane_moved(kept, _plane(0.5, frame="other"))
    nan = _plane(0.5)
    nan.pose.orientation.w = float("nan")
    assert plane_moved(kept, nan) and plane_moved(nan, kept)
    huge = _plane(0.5)  # finite, but its norm overflows: not a rotation, and no exception
    huge.pose.orientation.x = huge.pose.orientation.w = 1e200
    assert plane_moved(kept, huge) and plane_moved(huge, kept)


def test_point_moved_beyond_1_cm():
    def point(x: float, frame: str = "cam") -> PointStamped:
        return PointStamped(header=Header(frame_id=frame), point=Point(x=x, y=0.2, z=1.0))

    assert point_moved(None, point(0.0))
    assert not point_moved(point(0.0), point(0.0099)) and point_moved(point(0.0), point(0.0101))
    assert point_moved(point(0.0), point(0.0, "other")) and point_moved(point(0.0), point(float("nan")))


def test_replans_on_every_message_but_the_per_frame_ones_until_they_moved():
    kept = _plane(0.5)
    assert not replans("support_plane", kept, _plane(0.505)) and replans("support_plane", kept, _plane(0.52))
    grasp = PointStamped(header=Header(frame_id="cam"), point=Point(x=0.1))
    assert not replans("human_grasp", grasp, grasp) and replans("human_grasp", None, grasp)
    assert replans("object_cog", grasp, grasp) and replans("ranked_grasps", None, grasp)


def _stamped(msg, sec: float):
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(sec), int(round((sec % 1) * 1e9))
    return msg


def _point(sec: float) -> PointStamped:
    return _stamped(PointStamped(header=Header(frame_id="cam")), sec)


def test_latched_inputs_keep_what_replans_and_start_over_on_a_new_recording():
    inputs = LatchedInputs("object_cog")
    assert inputs.offer("support_plane", _stamped(_plane(0.5), 10.0)) is Offer.REPLAN
    assert inputs.offer("support_plane", _stamped(_plane(0.505), 10.1)) is Offer.KEPT  # noise
    assert inputs["support_plane"].pose.position.z == 0.5
    assert inputs.offer("object_cog", _point(10.2)) is Offer.REPLAN and "object_cog" in inputs
    # the plane of the CoG's frame, unmoved, is taken all the same: the planner plans with it
    assert inputs.offer("support_plane", _stamped(_plane(0.505), 10.2)) is Offer.REPLAN
    assert inputs.offer("support_plane", _stamped(_plane(0.507), 10.3)) is Offer.KEPT
    # a looped bag: the plane's stamp 8 s back forgets everything, this plane is the first input
    assert inputs.offer("support_plane", _stamped(_plane(0.505), 2.0)) is Offer.NEW_RECORDING
    assert list(inputs.messages) == ["support_plane"] and inputs.plane() is inputs["support_plane"]


def test_the_plane_planned_with_is_the_one_of_the_latched_frame_whichever_came_first():
    # a planner that matched cloud_filter late keeps a later plane than one that matched early:
    # both plan with the plane of the object's frame, a replay repeats to the bit
    early, late = LatchedInputs("object_cloud"), LatchedInputs("object_cloud")
    frames = [_stamped(_plane(0.5 + 0.001 * k), 10.0 + k / 30) for k in range(10)]
    for k, plane in enumerate(frames):
        early.offer("support_plane", plane)
        if k >= 6:
            late.offer("support_plane", plane)
    assert early["support_plane"] is frames[0] and late["support_plane"] is frames[6]
    for inputs in (early, late):
        inputs.offer("object_cloud", _stamped(PointStamped(header=Header(frame_id="cam")), 10.0 + 7 / 30))
        assert inputs.plane() is frames[7]
    # the kept plane moved beyond the tolerance from the latched frame's: the kept one
    early.offer("support_plane", _stamped(_plane(0.52), 11.0))
    assert early.plane() is early["support_plane"] and early.plane().pose.position.z == 0.52
    # the latched frame's plane never came (matched after it): the kept one
    never = LatchedInputs("object_cloud")
    never.offer("support_plane", frames[9])
    never.offer("object_cloud", _stamped(PointStamped(header=Header(frame_id="cam")), 10.0 + 7 / 30))
    assert never.plane() is frames[9]
    # without a latch topic: the kept plane
    executor = LatchedInputs()
    for plane in frames:
        executor.offer("support_plane", plane)
    assert executor.plane() is frames[0]


def test_after_a_reset_what_upstream_still_sends_from_the_lift_before_is_stale():
    inputs = LatchedInputs()
    for k in range(30):  # a lift's frames
        inputs.offer("support_plane", _stamped(_plane(0.5), 100.0 + k / 30))
    latch = _point(100.3)
    inputs.offer("object_cog", latch)
    inputs.reset()
    assert not inputs.messages
    # the lift before's outputs, still on their way: not kept
    assert inputs.offer("object_cog", _point(100.3)) is Offer.STALE
    assert inputs.offer("support_plane", _stamped(_plane(0.5), 100.9)) is Offer.STALE
    assert not inputs.messages
    # the new lift's frames and outputs are newer than every frame before the reset
    assert inputs.offer("support_plane", _stamped(_plane(0.5), 101.0)) is Offer.REPLAN
    assert inputs.offer("object_cog", _point(101.2)) is Offer.REPLAN
    # a recording replayed from its start after the reset is a new recording, not stale
    inputs.reset()
    assert inputs.offer("support_plane", _stamped(_plane(0.5), 90.0)) is Offer.NEW_RECORDING
    assert inputs.offer("object_cog", _point(90.3)) is Offer.REPLAN


def test_a_human_grasp_older_than_the_latch_is_from_the_lift_before():
    assert older_than_latch(_point(100.2), _point(100.3))  # the lift before's grasp, late
    assert not older_than_latch(_point(100.9), _point(100.3))
    assert not older_than_latch(_point(100.3), _point(100.3))


def test_a_kept_grasp_older_than_the_latch_is_replaced_by_the_next_however_close():
    inputs = LatchedInputs("object_cog")
    inputs.offer("human_grasp", _point(100.2))  # the lift before's
    inputs.offer("object_cog", _point(100.3))
    assert inputs.stale_grasp()
    assert inputs.offer("human_grasp", _point(100.9)) is Offer.REPLAN  # unmoved, but replaces it
    assert not inputs.stale_grasp()
    assert inputs.offer("human_grasp", _point(101.0)) is Offer.KEPT  # unmoved: kept, as any grasp
    assert not LatchedInputs().stale_grasp()
