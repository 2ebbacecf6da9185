"""qp_postplanner: ranks the candidate grasps by the load-sharing QP and explains the ranking.

Inputs (reliable, transient local): human_grasp, object_cog (PointStamped), grasp_candidates
(PoseArray), support_plane (PoseStamped), and optionally candidates (ega_preplanner's table of the
same grasps, for their openings). It replans whenever one of them, or a parameter,
changes; the support plane and the human grasp (republished with every frame) only when they
moved 1 cm (2 deg) from the ones planned with. A support plane stamped more than
``common.STAMP_JUMP`` before the newest one (a looped bag) forgets every input, as ``~/reset``.
The task frame is the CoG's with the axes of the support plane of the frame the CoG was latched
in (the same stamp), whichever planes came first: a replay repeats to the bit. Outputs: ranking
(the whole ranking in one stamped message, see ``node_table.RANKING_FIELDS``), and for RViz and
simple listeners ranked_grasps, ranked_costs, ranked_details, robot_wrench, human_wrench,
markers; /diagnostics.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, WrenchStamped
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from loadshare_ros.core.errors import LoadshareError
from loadshare_ros.core.frames import quat_to_matrix
from loadshare_ros.core.loadshare import PostPlannerConfig, Ranking, RankingError, rank_about
from loadshare_ros.core.pointcloud import CloudLayoutError, table_buffer
from loadshare_ros.node_table import CANDIDATE_FIELDS, RANKING_FIELDS
from loadshare_ros.nodes import markers
from loadshare_ros.nodes.common import ERROR, LATCHED_QOS, OK, WARN, LoadshareNode, run
from loadshare_ros.nodes.conversions import (
    cloud_from_buffer,
    cloud_to_array,
    float_array,
    point_to_array,
    pose_array_from_arrays,
    pose_array_to_arrays,
    pose_to_arrays,
    wrench_from_arrays,
)
from loadshare_ros.nodes.latched import (
    NEW_RECORDING,
    LatchedInputs,
    Offer,
    older_than_latch,
    planner_qos,
)

DETAIL_COLUMNS = ("cost", "robot_share", "internal_force", "candidate_index")


class QpPostPlanner(LoadshareNode):
    def __init__(self) -> None:
        super().__init__("qp_postplanner", PostPlannerConfig)
        self._inputs = LatchedInputs("object_cog")
        for topic, msg_type in (
            ("human_grasp", PointStamped),
            ("object_cog", PointStamped),
            ("grasp_candidates", PoseArray),
            ("support_plane", PoseStamped),
            ("candidates", PointCloud2),
        ):
            self.create_subscription(msg_type, topic, self._setter(topic), planner_qos(topic))
        self._pub_ranking = self.create_publisher(PointCloud2, "ranking", LATCHED_QOS)
        self._pub_ranked = self.create_publisher(PoseArray, "ranked_grasps", LATCHED_QOS)
        self._pub_costs = self.create_publisher(Float64MultiArray, "ranked_costs", LATCHED_QOS)
        self._pub_details = self.create_publisher(Float64MultiArray, "ranked_details", LATCHED_QOS)
        self._pub_robot = self.create_publisher(WrenchStamped, "robot_wrench", LATCHED_QOS)
        self._pub_human = self.create_publisher(WrenchStamped, "human_wrench", LATCHED_QOS)
        self._pub_markers = self.create_publisher(MarkerArray, "markers", LATCHED_QOS)
        self.create_service(Trigger, "~/reset", self._reset)
        self.diagnostics.report(OK, "waiting for human_grasp, object_cog, grasp_candidates, support_plane")

    def _setter(self, topic: str):
        def callback(msg) -> None:
            offer = self._inputs.offer(topic, msg)
            if offer is Offer.NEW_RECORDING:
                self.diagnostics.report(WARN, NEW_RECORDING)
            elif offer is not Offer.REPLAN:
                self.diagnostics.count(f"inputs_{offer.name.lower()}")
                return
            cands = self._inputs.get("grasp_candidates")
            if topic != "candidates" or (cands is not None and cands.header == msg.header):
                self.replan()  # a table comes before its grasp_candidates: ranked when they come

        return callback

    def on_config(self, config: PostPlannerConfig) -> None:
        self.replan()

    def _reset(self, request, response):
        self._inputs.reset()
        self.diagnostics.report(OK, "reset: waiting for new inputs")
        response.success, response.message = True, "forgot all inputs"
        return response

    def replan(self) -> None:
        missing = [
            t
            for t in ("human_grasp", "object_cog", "grasp_candidates", "support_plane")
            if t not in self._inputs
        ]
        if missing:
            self.diagnostics.report(OK, f"waiting for {', '.join(missing)}")
            return
        human, cog = self._inputs["human_grasp"], self._inputs["object_cog"]
        if older_than_latch(human, cog):
            self.diagnostics.report(
                OK,
                "waiting for a human_grasp of this object_cog's lift (the kept one is older than the latch)",
            )
            return
        cands, plane = self._inputs["grasp_candidates"], self._inputs.plane()
        frames = {m.header.frame_id for m in (human, cog, cands, plane)}
        if len(frames) != 1:
            self.diagnostics.report(
                ERROR,
                f"inputs in different frames {sorted(frames)}: not "
                "ranking (loadshare_ros does not transform between frames)",
            )
            return
        cand_pos, cand_quat = pose_array_to_arrays(cands)
        try:
            origin, axes = self._object_frame(cog, plane)
            if not len(cand_pos):
                raise RankingError("grasp_candidates is empty: nothing to rank")
            norms = np.linalg.norm(cand_quat, axis=1)
            if not np.all(np.isfinite(norms) & (norms > 1e-12)):
                raise RankingError("grasp_candidates has non-finite or zero orientations")
            cand_quat = cand_quat / norms[:, None]  # published as unit quaternions
            start = time.perf_counter()
            config = self.config
            ranking = rank_about(config, origin, axes, point_to_array(human.point), cand_pos)
            elapsed_ms = (time.perf_counter() - start) * 1e3
        except LoadshareError as exc:  # RankingError, a bad pose (FrameError)
            self.diagnostics.report(ERROR, f"cannot rank: {exc}")
            if not len(cand_pos):
                self._publish_ranking(cands.header, cand_pos, cand_quat, None, None)
            return
        self._publish_ranking(cands.header, cand_pos, cand_quat, ranking, axes)
        self._pub_markers.publish(
            markers.ranking_markers(
                cands.header,
                point_to_array(human.point),
                origin,
                cand_pos,
                cand_quat,
                ranking,
                config.human_clearance,
            )
        )
        self._report(ranking, elapsed_ms)

    @staticmethod
    def _object_frame(cog: PointStamped, plane: PoseStamped) -> tuple[np.ndarray, np.ndarray]:
        """The QP's object frame: origin at the CoG, axes of the support plane (z = normal)."""
        origin = point_to_array(cog.point)
        _, quat = pose_to_arrays(plane.pose)
        if not (np.all(np.isfinite(origin)) and np.all(np.isfinite(quat))):
            raise RankingError("object_cog or support_plane is not finite")
        return origin, quat_to_matrix(quat)

    def _openings(self, cands: PoseArray) -> np.ndarray:
        """(N,) the hand's opening of each candidate [m], from the candidates table published
        with grasp_candidates (the same header and poses); NaN without one."""
        table, n = self._inputs.get("candidates"), len(cands.poses)
        if table is not None and table.header == cands.header:
            try:
                rows = cloud_to_array(table, CANDIDATE_FIELDS).reshape(-1)
            except CloudLayoutError as exc:  # a layout that does not describe its data
                self.diagnostics.report(WARN, f"candidates table ignored: {exc}")
            else:
                if len(rows) == n:
                    return np.asarray(rows["opening"], dtype=float)
        return np.full(n, np.nan)

    def _publish_ranking(
        self, header, cand_pos, cand_quat, ranking: Ranking | None, axes: np.ndarray | None
    ) -> None:
        if ranking is None:  # nothing to rank: an empty ranking replaces the old one
            order, details = np.zeros(0, dtype=int), np.zeros((0, len(DETAIL_COLUMNS)))
            wrenches = np.zeros((0, 2, 6))
        else:
            order = ranking.order
            details = np.column_stack(
                [ranking.costs[order], ranking.robot_share[order], ranking.internal_force[order], order]
            )
            # (R, agents, 6): every agent's optimum per ranked grasp, object -> header frame
            wrenches = ranking.wrenches[order] @ np.kron(np.eye(2), axes.T)
        opening = self._openings(self._inputs["grasp_candidates"])[order]
        table = np.column_stack(
            [cand_pos[order], cand_quat[order], details[:, :3], opening, wrenches[:, -1], order]
        )
        self._pub_ranking.publish(cloud_from_buffer(header, table_buffer(RANKING_FIELDS, table)))
        self._pub_ranked.publish(pose_array_from_arrays(header, cand_pos[order], cand_quat[order]))
        self._pub_costs.publish(float_array(details[:, 0], ("rank",)))
        self._pub_details.publish(float_array(details, ("rank", ",".join(DETAIL_COLUMNS))))
        if not len(order):
            return
        for pub, wrench in ((self._pub_human, wrenches[0, 0]), (self._pub_robot, wrenches[0, -1])):
            pub.publish(WrenchStamped(header=header, wrench=wrench_from_arrays(wrench[:3], wrench[3:])))

    def _report(self, ranking: Ranking, elapsed_ms: float) -> None:
        n, order = len(ranking.costs), ranking.order
        values = dict(
            candidates=n,
            ranked=len(order),
            dropped_too_close=int(ranking.too_close.sum()),
            dropped_infeasible=int(ranking.infeasible.sum()),
            solved_with_limits=int(ranking.limited.sum()),
            rank_ms=elapsed_ms,
        )
        if not len(order):
            self.diagnostics.report(
                WARN,
                f"no candidate of {n} can be ranked (too close to the human or beyond the force limits)",
                **values,
            )
            return
        best = order[0]
        values.update(
            best_index=int(best),
            best_cost=float(ranking.costs[best]),
            best_robot_share=float(ranking.robot_share[best]),
        )
        self.diagnostics.report(
            OK,
            f"ranked {len(order)} of {n} candidates; best #{best} cost "
            f"{ranking.costs[best]:.4g}, robot share "
            f"{ranking.robot_share[best]:.2f}",
            **values,
        )


def main(args: list[str] | None = None) -> int:
    return run(QpPostPlanner, args)


if __name__ == "__main__":
    sys.exit(main())
