"""arm_executor: the best ranked grasp the arm can reach, and the joint trajectory to it.

Inputs (reliable, transient local): ranked_grasps (PoseArray, best first), ranking (its table,
the robot's optimal wrench per grasp) and robot_wrench (WrenchStamped, grasp #0's) from
qp_postplanner, support_plane (PoseStamped) from cloud_filter, and object_cloud (PointCloud2)
from human_grasp_detector for the object's bounding boxes (optional: without it the object is
not collision-checked). All must share ranked_grasps' frame. The motion starts from the arm's
latest ``/joint_states`` (sensor_msgs/JointState, any QoS, the 7 arm joints by name), or from
the ``home`` parameter while none came; the diagnostics say which.

Outputs (reliable, transient local): selected_grasp (PoseStamped, header of ranked_grasps: the
first feasible ranked pose, possibly turned half a turn about its approach axis);
joint_trajectory (start -> pre-grasp -> grasp -> hold while the hand closes -> lift, the 7 arm
joints only, header stamp zero: "start now" to joint_trajectory_controller); hand_trajectory
(the 4 actuated hand joints on the same time base: open, closing at the grasp, closed on the
lift; stamp zero); expected_wrench (frame_id ``grasp_frame``, stamp of ranked_grasps: the
selected grasp's own optimal wrench, from its row of ranking, or robot_wrench when grasp #0 is
selected, expressed at the grasp frame); /diagnostics with the rejections by reason and the
planning's wall and CPU time (``plan_ms``, ``plan_cpu_ms``: apart on a loaded machine). Nothing
feasible: no output, an ERROR naming the reasons. The base stands at ``base_pose``, published
as TF on ``/tf_static`` (panda_link0 in the frame of the first input, again when it changes);
with ``base_frame`` set it is instead looked up in ``/tf_static`` and nothing is published. The
support plane, republished with every cloud, triggers a replan only when it moved 1 cm (2 deg)
from the one planned with; while it has not, the plane of object_cloud's frame (the same
stamp) is planned with, whichever came first (``latched.LatchedInputs.plane``).
``~/reset`` forgets every input and the selection, as does a support plane stamped more than
``common.STAMP_JUMP`` before the newest one (a looped bag). A replan walks only the poses not
planned since the scene or the start last changed (``Planner.select``; ``~/reset`` forgets them
too). The planning is ``loadshare_ros.core.arm``.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from geometry_msgs.msg import PoseArray, PoseStamped, WrenchStamped
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectory

from loadshare_ros.core.arm import (
    ARM_JOINTS,
    ArmConfig,
    ArmError,
    ArmModel,
    MotionPlan,
    Scene,
    grasp_transforms,
    reason_counts,
    scene_of,
    wrench_in_grasp_frame,
)
from loadshare_ros.core.errors import LoadshareError
from loadshare_ros.core.frames import matrix_to_quat, quat_to_matrix
from loadshare_ros.core.pointcloud import CloudLayoutError
from loadshare_ros.nodes.common import (
    ERROR,
    LATCHED_QOS,
    OK,
    SENSOR_QOS,
    WARN,
    LoadshareNode,
    run,
)
from loadshare_ros.nodes.conversions import (
    cloud_to_array,
    cloud_to_xyz,
    joint_trajectory_from_arrays,
    point_to_array,
    pose_array_to_arrays,
    pose_from_arrays,
    pose_to_arrays,
    transform_from_pose,
    wrench_from_arrays,
)
from loadshare_ros.nodes.latched import NEW_RECORDING, LatchedInputs, Offer, planner_qos
from loadshare_ros.nodes.static_transforms import TF_STATIC_TOPIC, StaticTransforms, waiting_message

INPUTS = {
    "ranked_grasps": PoseArray,
    "support_plane": PoseStamped,
    "object_cloud": PointCloud2,
    "robot_wrench": WrenchStamped,
    "ranking": PointCloud2,
}
WRENCH_FIELDS = ("x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz")
BASE_FRAME = "panda_link0"
# The ranked grasps tried at most, best first: a ranking holds up to about a hundred (a chair's,
# a table's); an infeasible grasp costs tens of ms, and a ranking of thousands none of which is
# feasible would keep the node from everything else for minutes.
MAX_CANDIDATES = 256


class ArmExecutor(LoadshareNode):
    def __init__(self) -> None:
        super().__init__("arm_executor", ArmConfig)
        self._arm = ArmModel(self.config)
        self._inputs = LatchedInputs("object_cloud")
        self._plan: MotionPlan | None = None
        self._joints: np.ndarray | None = None  # the arm's latest measured configuration
        self._pub_grasp = self.create_publisher(PoseStamped, "selected_grasp", LATCHED_QOS)
        self._pub_traj = self.create_publisher(JointTrajectory, "joint_trajectory", LATCHED_QOS)
        self._pub_hand = self.create_publisher(JointTrajectory, "hand_trajectory", LATCHED_QOS)
        self._pub_wrench = self.create_publisher(WrenchStamped, "expected_wrench", LATCHED_QOS)
        self._pub_tf = self.create_publisher(TFMessage, TF_STATIC_TOPIC, LATCHED_QOS)
        self._tf_frame = ""  # the cloud frame the base's transform was published in
        self._transforms = StaticTransforms(self, self._on_transforms)
        for topic, msg_type in INPUTS.items():
            self.create_subscription(msg_type, topic, self._setter(topic), planner_qos(topic))
        # best effort matches a driver's reliable or best-effort joint states alike
        self.create_subscription(JointState, "/joint_states", self._on_joint_states, SENSOR_QOS)
        self.create_service(Trigger, "~/reset", self._reset)
        self.diagnostics.report(OK, "waiting for ranked_grasps and support_plane")

    def _on_joint_states(self, msg: JointState) -> None:
        """Keep the arm's joints of a joint state (a hand's or another arm's joints alone: none)."""
        index = {name: k for k, name in enumerate(msg.name)}
        if not all(n in index and index[n] < len(msg.position) for n in ARM_JOINTS):
            return
        q = np.array([msg.position[index[n]] for n in ARM_JOINTS], dtype=float)
        if np.all(np.isfinite(q)):
            self._joints = q

    def _setter(self, topic: str):
        def callback(msg) -> None:
            if msg.header.frame_id and msg.header.frame_id != self._tf_frame and not self.config.base_frame:
                self._publish_base(msg.header.frame_id)
            offer = self._inputs.offer(topic, msg)
            if offer is Offer.NEW_RECORDING:
                self._plan = None
                self.diagnostics.report(WARN, NEW_RECORDING)
            elif offer is not Offer.REPLAN:
                self.diagnostics.count(f"inputs_{offer.name.lower()}")
                return
            if topic in ("robot_wrench", "ranking"):
                self._publish_wrench()
            else:
                self.replan()

        return callback

    def on_config(self, config: ArmConfig) -> None:
        self._arm = ArmModel(config)
        if self._tf_frame and not config.base_frame:
            self._publish_base(self._tf_frame)
        self.replan()

    def _on_transforms(self) -> None:
        if self.config.base_frame:
            self.replan()

    def _publish_base(self, frame: str) -> None:
        """base_pose as TF: panda_link0 in the cloud frame, on /tf_static (RViz, other stacks).
        Not while base_frame is set: the base's transform then comes from the cell's TF tree."""
        header = Header(frame_id=frame, stamp=self.get_clock().now().to_msg())
        t = transform_from_pose(header, BASE_FRAME, self.config.base_pose)
        self._pub_tf.publish(TFMessage(transforms=[t]))
        self._tf_frame = frame

    def _reset(self, request, response):
        self._inputs.reset()
        self._plan = None
        self._arm.planner.forget()  # the next lift plans from scratch, as the first did
        self.diagnostics.report(OK, "reset: waiting for ranked_grasps and support_plane")
        response.success, response.message = True, "forgot the inputs and the selected grasp"
        return response

    def replan(self) -> None:
        ranked, plane = self._inputs.get("ranked_grasps"), self._inputs.plane()
        if ranked is None or plane is None:
            return
        self._plan = None
        config = self._transforms.base_config(self.config, ranked.header.frame_id)
        if config is None:
            self.diagnostics.report(WARN, waiting_message(self.config, ranked.header.frame_id))
            return
        self._arm.config = config
        try:
            scene = self._scene(ranked.header.frame_id)
            positions, quats = pose_array_to_arrays(ranked)
            if not len(positions):
                raise ArmError("ranked_grasps is empty: nothing to execute")
            grasps = grasp_transforms(positions, quats)
            start, cpu = time.perf_counter(), time.thread_time()
            plan, rejections = self._arm.select(grasps, scene, MAX_CANDIDATES, start=self._joints)
            elapsed_ms = (time.perf_counter() - start) * 1e3
            cpu_ms = (time.thread_time() - cpu) * 1e3
        except LoadshareError as exc:  # ArmError, or a cloud whose layout does not describe its data
            self.diagnostics.report(ERROR, f"cannot plan: {exc}")
            return
        counts = {f"rejected.{k}": v for k, v in reason_counts(rejections).items()}
        counts["start"] = "home parameter" if self._joints is None else "joint_states"
        if plan is None:
            reasons = "; ".join(f"#{i} {reason}: {detail}" for i, reason, detail in rejections[:5])
            n = len(grasps)
            among = f"the first {MAX_CANDIDATES} of {n}" if n > MAX_CANDIDATES else str(n)
            self.diagnostics.report(
                ERROR,
                f"no feasible grasp among {among}: {reasons}",
                candidates=len(grasps),
                plan_ms=elapsed_ms,
                plan_cpu_ms=cpu_ms,
                **counts,
            )
            return
        self._plan = plan
        self._publish_plan(ranked.header, plan)
        self.diagnostics.report(
            OK,
            f"selected grasp #{plan.index} of {len(grasps)} after {len(rejections)} rejected; "
            f"trajectory {plan.trajectory.times[-1]:.2f} s",
            candidates=len(grasps),
            selected_index=plan.index,
            turned_over=plan.turned,
            plan_ms=elapsed_ms,
            plan_cpu_ms=cpu_ms,
            duration_s=float(plan.trajectory.times[-1]),
            **counts,
        )

    def _scene(self, frame: str) -> Scene:
        """The support plane and object box, checked to be in the grasps' frame."""
        if not frame:
            raise ArmError("ranked_grasps has an empty frame_id")
        for topic in ("support_plane", "object_cloud"):
            msg = self._inputs.get(topic)
            if msg is not None and msg.header.frame_id != frame:
                raise ArmError(
                    f"{topic} is in frame '{msg.header.frame_id}', ranked_grasps in "
                    f"'{frame}' (no TF lookup: publish them in one frame)"
                )
        position, quat = pose_to_arrays(self._inputs.plane().pose)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quat))) or np.linalg.norm(quat) < 1e-9:
            raise ArmError("support_plane is not a finite pose")
        cloud = self._inputs.get("object_cloud")
        points = cloud_to_xyz(cloud).reshape(-1, 3) if cloud is not None else None
        return scene_of(position, quat_to_matrix(quat), points)

    def _publish_plan(self, header, plan: MotionPlan) -> None:
        pose = plan.pose
        self._pub_grasp.publish(
            PoseStamped(header=header, pose=pose_from_arrays(pose[:3, 3], matrix_to_quat(pose[:3, :3])))
        )
        traj, arm = plan.trajectory, len(ARM_JOINTS)
        now = JointTrajectory().header  # stamp zero: the controller starts it on arrival
        for pub, columns in ((self._pub_traj, slice(0, arm)), (self._pub_hand, slice(arm, None))):
            pub.publish(
                joint_trajectory_from_arrays(
                    now,
                    traj.joint_names[columns],
                    traj.times,
                    traj.positions[:, columns],
                    traj.velocities[:, columns],
                )
            )
        self._publish_wrench()

    def _optimum(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The robot's optimal (force, torque, the point the torque is about) for the selected
        grasp: its row of ``ranking`` (the ranking of ranked_grasps: same header, same pose), or
        robot_wrench when grasp #0 is selected. None while the ranking of ranked_grasps is yet to
        come, None and a diagnostic when there is no ranking at all."""
        ranked, ranking = self._inputs["ranked_grasps"], self._inputs.get("ranking")
        i = self._plan.index
        position = point_to_array(ranked.poses[i].position)
        if ranking is not None:
            try:
                table = cloud_to_array(ranking, WRENCH_FIELDS).reshape(-1)
            except CloudLayoutError as exc:  # a layout that does not describe its data
                self.diagnostics.report(ERROR, f"ranking: {exc}")
                return None
            if ranking.header == ranked.header and len(table) == len(ranked.poses):
                row = np.array([table[name][i] for name in WRENCH_FIELDS], dtype=float)
                if np.allclose(row[:3], position, atol=1e-6):
                    return row[3:6], row[6:9], row[:3]
        wrench = self._inputs.get("robot_wrench")
        if i == 0 and wrench is not None:
            if wrench.header.frame_id != ranked.header.frame_id:
                self.diagnostics.report(
                    ERROR,
                    f"robot_wrench is in frame '{wrench.header.frame_id}', "
                    f"ranked_grasps in '{ranked.header.frame_id}'",
                )
                return None
            return point_to_array(wrench.wrench.force), point_to_array(wrench.wrench.torque), position
        if ranking is not None:
            # one ranking's table and poses come from two writers, apart (a replan for a new human
            # grasp keeps the candidates' header): the other one is on its way
            self.diagnostics.count("wrench_waits_for_ranking")
        elif wrench is not None:
            self.diagnostics.report(
                ERROR,
                f"no optimal wrench for the selected grasp #{i}: no ranking, and robot_wrench is grasp #0's",
            )
        return None

    def _publish_wrench(self) -> None:
        ranked = self._inputs.get("ranked_grasps")
        if self._plan is None or ranked is None or not ranked.poses:
            return
        optimum = self._optimum()
        if optimum is None:
            return
        force, torque, about = optimum
        with np.errstate(over="ignore", invalid="ignore"):  # checked below: a huge one overflows here
            f, tau = wrench_in_grasp_frame(force, torque, about, self._plan.pose)
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(tau))):
            self.diagnostics.report(ERROR, "the selected grasp's optimal wrench is not finite")
            return
        out = WrenchStamped(wrench=wrench_from_arrays(f, tau))
        out.header.stamp = ranked.header.stamp
        out.header.frame_id = "grasp_frame"
        self._pub_wrench.publish(out)


def main(args: list[str] | None = None) -> int:
    return run(lambda: ArmExecutor(), args)


if __name__ == "__main__":
    sys.exit(main())
