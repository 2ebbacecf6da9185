"""ega_preplanner: candidate surface grasps on the rectangular faces of the object.

Inputs (reliable, transient local): object_cloud (PointCloud2, the object alone), support_plane
(PoseStamped) and, optionally, human_grasp (PointStamped). Outputs (latched, header of the
cloud): grasp_candidates (PoseArray, the docs/interface.md grasp convention), candidates (the
same grasps as a PointCloud2 table with the hand's opening, ``node_table.CANDIDATE_FIELDS``), ~/markers
(MarkerArray: face rectangles and candidate approach arrows) and /diagnostics with the counts of
faces and of rejections by reason. The planning is ``loadshare_ros.core.grasps``; every input
change replans, but the support plane and the human grasp (republished with every frame) only
when they moved 1 cm (2 deg) from the ones planned with. The plane planned with is the one of
object_cloud's frame (the same stamp) while the kept one has not moved from it, whichever planes
came first (``latched.LatchedInputs.plane``): a replay repeats to the bit. ``~/reset`` forgets
the inputs, as does a support plane stamped more than ``common.STAMP_JUMP`` before the newest
one (a looped bag).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from geometry_msgs.msg import Point, PointStamped, PoseArray, PoseStamped
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import ColorRGBA
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from loadshare_ros.core.errors import FrameError
from loadshare_ros.core.frames import quat_to_matrix
from loadshare_ros.core.grasps import GraspError, GraspPlan, PrePlannerConfig, plan_grasps
from loadshare_ros.core.pointcloud import CloudLayoutError, table_buffer
from loadshare_ros.node_table import CANDIDATE_FIELDS
from loadshare_ros.nodes.common import ERROR, LATCHED_QOS, OK, WARN, LoadshareNode, run
from loadshare_ros.nodes.conversions import (
    cloud_from_buffer,
    cloud_to_xyz,
    point_to_array,
    pose_array_from_arrays,
    pose_to_arrays,
)
from loadshare_ros.nodes.latched import NEW_RECORDING, LatchedInputs, Offer, older_than_latch, planner_qos

FACE_COLOUR = ColorRGBA(r=0.2, g=0.6, b=1.0, a=0.9)
GRASP_COLOUR = ColorRGBA(r=0.1, g=0.9, b=0.2, a=0.9)


class EgaPreplanner(LoadshareNode):
    def __init__(self) -> None:
        super().__init__("ega_preplanner", PrePlannerConfig)
        self._inputs = LatchedInputs("object_cloud")
        self._pub = self.create_publisher(PoseArray, "grasp_candidates", LATCHED_QOS)
        self._pub_table = self.create_publisher(PointCloud2, "candidates", LATCHED_QOS)
        self._pub_markers = self.create_publisher(MarkerArray, "~/markers", LATCHED_QOS)
        for topic, msg_type in (
            ("object_cloud", PointCloud2),
            ("support_plane", PoseStamped),
            ("human_grasp", PointStamped),
        ):
            self.create_subscription(msg_type, topic, self._setter(topic), planner_qos(topic))
        self.create_service(Trigger, "~/reset", self._reset)
        self.diagnostics.report(OK, "waiting for object_cloud and support_plane")

    def on_config(self, config: PrePlannerConfig) -> None:
        self.replan()

    def _reset(self, request, response):
        self._inputs.reset()
        self.diagnostics.report(OK, "reset: waiting for object_cloud and support_plane")
        response.success, response.message = True, "forgot the object cloud, support plane and human grasp"
        return response

    def _setter(self, topic: str):
        def callback(msg) -> None:
            offer = self._inputs.offer(topic, msg)
            if offer is Offer.NEW_RECORDING:
                self.diagnostics.report(WARN, NEW_RECORDING)
            elif offer is not Offer.REPLAN:
                self.diagnostics.count(f"inputs_{offer.name.lower()}")
                return
            self.replan()

        return callback

    def _plane(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The support plane's (point, normal) (``LatchedInputs.plane``); None without one or when
        it is no pose."""
        msg = self._inputs.plane()
        if msg is None:
            return None
        position, quat = pose_to_arrays(msg.pose)
        try:
            return position, quat_to_matrix(quat)[:, 2]
        except FrameError as exc:
            self.diagnostics.report(ERROR, f"support_plane ignored: {exc}")
            return None

    def replan(self) -> None:
        cloud, plane_msg = self._inputs.get("object_cloud"), self._inputs.plane()
        human_msg = self._inputs.get("human_grasp")
        if cloud is None:
            return
        if human_msg is not None and older_than_latch(human_msg, cloud):
            human_msg = None  # a grasp of the lift before: plan as before the human grasped
        start = time.perf_counter()
        header = cloud.header
        plane = self._plane()
        plane_frame = plane_msg.header.frame_id if plane_msg is not None else ""
        if plane is not None and plane_frame != header.frame_id:
            self._publish_nothing(
                header,
                f"support_plane is in {plane_frame!r}, object_cloud in "
                f"{header.frame_id!r}: no transform is applied",
            )
            return
        try:
            points = cloud_to_xyz(cloud).reshape(-1, 3)
            human = point_to_array(human_msg.point) if human_msg is not None else None
            plan = plan_grasps(points, plane, self.config, human)
        except (GraspError, CloudLayoutError) as exc:
            self._publish_nothing(header, str(exc))
            return
        self._publish(header, plan.positions, plan.quats, plan.opening)
        self._pub_markers.publish(plan_markers(header, plan))
        self._report(plan, 1000.0 * (time.perf_counter() - start), human is not None)

    def _publish(self, header, positions: np.ndarray, quats: np.ndarray, opening: np.ndarray) -> None:
        # the table first: qp_postplanner ranks on grasp_candidates and takes the openings from
        # the table of the same header
        table = np.column_stack([positions, quats, opening])
        self._pub_table.publish(cloud_from_buffer(header, table_buffer(CANDIDATE_FIELDS, table)))
        self._pub.publish(pose_array_from_arrays(header, positions, quats))

    def _publish_nothing(self, header, reason: str) -> None:
        self._publish(header, np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0))
        self._pub_markers.publish(MarkerArray(markers=[Marker(header=header, action=Marker.DELETEALL)]))
        self.diagnostics.report(ERROR, f"no grasp candidates: {reason}", candidates=0)

    def _report(self, plan: GraspPlan, elapsed_ms: float, human_known: bool) -> None:
        values = {
            "candidates": len(plan),
            "faces": len(plan.faces),
            "plan_ms": elapsed_ms,
            "human_grasp_known": human_known,
        }
        values.update({f"rejected_faces.{k}": v for k, v in plan.rejected_faces.items()})
        values.update({f"rejected_sides.{k}": v for k, v in plan.rejected_sides.items()})
        values.update({f"rejected_candidates.{k}": v for k, v in plan.rejected_candidates.items()})
        if len(plan):
            self.diagnostics.report(OK, f"{len(plan)} grasp candidates on {len(plan.faces)} faces", **values)
        elif not plan.faces:
            self.diagnostics.report(
                ERROR,
                "no grasp candidates: no planar rectangular face in the object cloud (see rejected_faces.*)",
                **values,
            )
        else:
            self.diagnostics.report(
                WARN,
                f"no grasp candidates on {len(plan.faces)} faces: the hand fits "
                "nowhere (see rejected_sides.*, rejected_candidates.*)",
                **values,
            )


def plan_markers(header, plan: GraspPlan) -> MarkerArray:
    """Face rectangles (LINE_STRIP, namespace ``faces``) and candidates (ARROW along the approach,
    ending at the grasp point, namespace ``grasps``), replacing the previous ones."""
    markers = [Marker(header=header, action=Marker.DELETEALL)]
    for i, face in enumerate(plan.faces):
        m = Marker(
            header=header, ns="faces", id=i, type=Marker.LINE_STRIP, action=Marker.ADD, color=FACE_COLOUR
        )
        m.scale.x = 0.005
        m.pose.orientation.w = 1.0
        corners = face.corners()
        m.points = [Point(x=float(c[0]), y=float(c[1]), z=float(c[2])) for c in (*corners, corners[0])]
        markers.append(m)
    for i, (p, r) in enumerate(zip(plan.positions, plan.rotations)):
        m = Marker(header=header, ns="grasps", id=i, type=Marker.ARROW, action=Marker.ADD, color=GRASP_COLOUR)
        m.scale.x, m.scale.y, m.scale.z = 0.004, 0.01, 0.015
        m.pose.orientation.w = 1.0
        tail = p - 0.08 * r[:, 2]
        m.points = [
            Point(x=float(tail[0]), y=float(tail[1]), z=float(tail[2])),
            Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
        ]
        markers.append(m)
    return MarkerArray(markers=markers)


def main(args: list[str] | None = None) -> int:
    return run(lambda: EgaPreplanner(), args)


if __name__ == "__main__":
    sys.exit(main())
