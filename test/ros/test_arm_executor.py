"""arm_executor as a real node in its own process, over real DDS on loopback."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import spin_until
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseStamped, WrenchStamped
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from loadshare_ros.core.arm import ARM_JOINTS, HAND_JOINTS, HOME_RAISED, ArmConfig, ArmModel
from loadshare_ros.core.frames import matrix_to_quat, quat_to_matrix
from loadshare_ros.core.pointcloud import table_buffer
from loadshare_ros.node_table import RANKING_FIELDS
from loadshare_ros.nodes.common import LATCHED_QOS
from loadshare_ros.nodes.conversions import (
    cloud_from_buffer,
    pose_array_from_arrays,
    pose_from_arrays,
    pose_to_arrays,
    wrench_from_arrays,
)

FRAME = "camera_depth_optical_frame"
# Camera-like cloud frame looking down 30 deg; the arm base at the world origin (floor, z up).
_P = math.radians(30)
WORLD_T_CLOUD = np.eye(4)
WORLD_T_CLOUD[:3, :3] = np.column_stack(
    [[0, -1, 0], [-math.sin(_P), 0, -math.cos(_P)], [math.cos(_P), 0, -math.sin(_P)]]
)
WORLD_T_CLOUD[:3, 3] = [-1.5, 0.2, 1.1]
C = np.linalg.inv(WORLD_T_CLOUD)  # cloud_T_world = the base pose
BASE_POSE = [float(v) for v in (*C[:3, 3], *matrix_to_quat(C[:3, :3]))]
DOWN = np.column_stack([[-1, 0, 0], [0, 1, 0], [0, 0, -1]])  # grasp axes of a top grasp (world)
TOP = C[:3, :3] @ [0.55, 0.0, 0.2] + C[:3, 3]
FAR = C[:3, :3] @ [2.0, 0.0, 0.2] + C[:3, 3]
QUAT = matrix_to_quat(C[:3, :3] @ DOWN)


def header(frame: str = FRAME, sec: int = 11):
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec = sec
    return msg.header


class Harness:
    def __init__(self, node):
        self.node = node
        self.ranked = node.create_publisher(PoseArray, "/loadshare/ranked_grasps", LATCHED_QOS)
        self.plane = node.create_publisher(PoseStamped, "/loadshare/support_plane", LATCHED_QOS)
        self.wrench = node.create_publisher(WrenchStamped, "/loadshare/robot_wrench", LATCHED_QOS)
        self.ranking = node.create_publisher(PointCloud2, "/loadshare/ranking", LATCHED_QOS)
        self.joints = node.create_publisher(JointState, "/joint_states", 10)
        self.selected, self.traj, self.hand, self.expected, self.diag = [], [], [], [], []
        node.create_subscription(JointTrajectory, "/loadshare/hand_trajectory", self.hand.append, LATCHED_QOS)
        node.create_subscription(PoseStamped, "/loadshare/selected_grasp", self.selected.append, LATCHED_QOS)
        node.create_subscription(
            JointTrajectory, "/loadshare/joint_trajectory", self.traj.append, LATCHED_QOS
        )
        node.create_subscription(
            WrenchStamped, "/loadshare/expected_wrench", self.expected.append, LATCHED_QOS
        )
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

    def _on_diag(self, msg):
        self.diag.extend(s for s in msg.status if s.name.endswith("arm_executor"))

    def connect(self):
        assert spin_until(
            self.node,
            lambda: (
                self.ranked.get_subscription_count() > 0
                and self.plane.get_subscription_count() > 0
                and self.wrench.get_subscription_count() > 0
            ),
            30,
        )

    def send_plane(self, frame=FRAME):
        self.plane.publish(
            PoseStamped(header=header(frame), pose=pose_from_arrays(C[:3, 3], matrix_to_quat(C[:3, :3])))
        )

    def send_grasps(self, positions, frame=FRAME):
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        self.ranked.publish(
            pose_array_from_arrays(header(frame), positions, np.tile(QUAT, (len(positions), 1)))
        )

    def send_ranking(self, positions, wrenches, sec: int = 11):
        """qp_postplanner's table of the grasps ``send_grasps`` sent (another ranking's with
        another ``sec``): (N, 6) optimal wrenches."""
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        n = len(positions)
        table = np.column_stack([positions, np.tile(QUAT, (n, 1)), np.ones((n, 4)), wrenches, np.arange(n)])
        self.ranking.publish(cloud_from_buffer(header(sec=sec), table_buffer(RANKING_FIELDS, table)))

    def wait_error(self, text: str, timeout=30.0) -> DiagnosticStatus:
        def found():
            return any(s.level == DiagnosticStatus.ERROR and text in s.message for s in self.diag)

        assert spin_until(self.node, found, timeout), [s.message for s in self.diag]
        return next(s for s in self.diag if s.level == DiagnosticStatus.ERROR and text in s.message)


@pytest.fixture
def harness(start_node, ros_node):
    proc = start_node("arm_executor", "-p", f"base_pose:={BASE_POSE}")
    h = Harness(ros_node)
    h.connect()
    h.proc = proc
    return h


def test_out_of_reach_top_grasp_selects_the_next_one_with_a_valid_trajectory(harness):
    h = harness
    h.send_plane()
    force, torque = np.array([0.0, -4.9, 0.0]), np.array([0.1, 0.0, 0.0])
    h.wrench.publish(WrenchStamped(header=header(), wrench=wrench_from_arrays(force, torque)))
    h.send_grasps([FAR, TOP])
    assert spin_until(h.node, lambda: h.traj and h.hand and h.selected, 60), [s.message for s in h.diag]
    # robot_wrench is grasp #0's optimum: without the ranking's row of #1, no expected wrench
    h.wait_error("no optimal wrench for the selected grasp #1")
    assert not h.expected
    position, quat = pose_to_arrays(h.selected[-1].pose)
    np.testing.assert_allclose(position, TOP, atol=1e-9)
    assert h.selected[-1].header.frame_id == FRAME and h.selected[-1].header.stamp.sec == 11
    traj, hand = h.traj[-1], h.hand[-1]
    arm = ArmModel(ArmConfig(base_pose=tuple(BASE_POSE)))
    # a controller's message: the arm's joints only, stamp zero (start on arrival)
    assert tuple(traj.joint_names) == ARM_JOINTS and tuple(hand.joint_names) == HAND_JOINTS
    for msg in (traj, hand):
        assert msg.header.stamp.sec == 0 and msg.header.stamp.nanosec == 0
    q = np.array([np.r_[p.positions, k.positions] for p, k in zip(traj.points, hand.points, strict=True)])
    v = np.array([np.r_[p.velocities, k.velocities] for p, k in zip(traj.points, hand.points)])
    t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in traj.points])
    assert [k.time_from_start for k in hand.points] == [p.time_from_start for p in traj.points]
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(q[0, :7], HOME_RAISED)  # no joint state published: from home
    assert np.all(q >= arm.lower - 1e-9) and np.all(q <= arm.upper + 1e-9)
    assert np.all(np.abs(v) <= arm.velocity_limit * (1 + 1e-9))
    # the trajectory passes through the selected grasp pose
    base_inv = np.linalg.inv(arm.config.base_transform())
    reached = [
        np.linalg.norm(arm.tcp_pose(qk[:7])[:3, 3] - (base_inv[:3, :3] @ TOP + base_inv[:3, 3])) for qk in q
    ]
    assert min(reached) <= 1e-3
    # every link above the support plane (the floor, z = 0 of the base frame), checked on the
    # robot's geometry points rather than with the node's own collision test
    from unit.test_arm import robot_points

    lowest = min(float(pts[:, 2].min()) for qk in q[::3] for pts in robot_points(arm, qk).values())
    assert lowest >= -1e-3

    def selected_status():
        return [s for s in h.diag if s.level == DiagnosticStatus.OK and "selected" in s.message]

    assert spin_until(h.node, selected_status, 10)
    status = selected_status()[-1]
    values = {kv.key: kv.value for kv in status.values}
    assert values["selected_index"] == "1" and values["rejected.unreachable"] == "1"
    assert values["start"] == "home parameter"
    # the next rankings' tables, come before their ranked_grasps (another cloud's; a replan of
    # the same candidates, same header): no wrench yet, and no error
    own = np.array([0.0, 0.0, 4.9, 0.0, 0.3, 0.0])
    errors = len([s for s in h.diag if s.level == DiagnosticStatus.ERROR])
    h.send_ranking([FAR, TOP], [np.r_[force, torque], own], sec=12)
    h.send_ranking([TOP, FAR], [own, np.r_[force, torque]])
    spin_until(h.node, lambda: False, 1.5)
    assert not h.expected
    assert len([s for s in h.diag if s.level == DiagnosticStatus.ERROR]) == errors, [
        s.message for s in h.diag
    ]
    # the expected wrench is grasp #1's own optimum (its row of the ranking), in its frame
    h.send_ranking([FAR, TOP], [np.r_[force, torque], own])
    assert spin_until(h.node, lambda: h.expected, 30), [s.message for s in h.diag]
    w = h.expected[-1]
    assert w.header.frame_id == "grasp_frame" and w.header.stamp.sec == 11
    r = quat_to_matrix(quat)
    f = np.array([w.wrench.force.x, w.wrench.force.y, w.wrench.force.z])
    tau = np.array([w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z])
    np.testing.assert_allclose(r @ f, own[:3], atol=1e-9)
    np.testing.assert_allclose(r @ tau, own[3:], atol=1e-9)


def test_base_pose_is_published_as_tf_in_the_inputs_frame(harness):
    from tf2_msgs.msg import TFMessage

    h = harness
    tf = []
    h.node.create_subscription(TFMessage, "/tf_static", tf.append, LATCHED_QOS)
    h.send_plane()
    assert spin_until(h.node, lambda: tf, 20)
    (t,) = tf[-1].transforms
    assert t.header.frame_id == FRAME and t.child_frame_id == "panda_link0"
    got = [
        t.transform.translation.x,
        t.transform.translation.y,
        t.transform.translation.z,
        t.transform.rotation.x,
        t.transform.rotation.y,
        t.transform.rotation.z,
        t.transform.rotation.w,
    ]
    np.testing.assert_allclose(got, BASE_POSE, atol=1e-9)


def test_the_motion_starts_from_the_published_joint_state(harness):
    h = harness
    q0 = np.array(HOME_RAISED) + np.array([0.3, 0.1, -0.2, 0.2, 0.1, -0.1, 0.2])
    # a driver's order, the hand's joints among the arm's
    names = [*HAND_JOINTS[:2], *ARM_JOINTS[::-1], *HAND_JOINTS[2:]]
    positions = [0.0, 0.0, *q0[::-1], 0.0, 0.0]
    assert spin_until(h.node, lambda: h.joints.get_subscription_count() > 0, 10)

    def stream() -> bool:  # as a driver does, for a second before the grasps come
        h.joints.publish(JointState(name=names, position=positions))
        h.joints.publish(JointState(name=list(HAND_JOINTS), position=[0.5] * 4))  # the hand alone: q0 kept
        return False

    spin_until(h.node, stream, 1.0)
    h.send_plane()
    h.send_grasps([TOP])
    assert spin_until(h.node, lambda: h.traj, 60), [s.message for s in h.diag]
    np.testing.assert_allclose(h.traj[-1].points[0].positions, q0, atol=1e-12)
    assert spin_until(
        h.node,
        lambda: any(kv.key == "start" and kv.value == "joint_states" for s in h.diag for kv in s.values),
        10,
    )


def test_survives_empty_nan_wrong_frame_and_unreachable_inputs(harness):
    h = harness
    h.send_plane()
    h.send_grasps(np.zeros((0, 3)))
    h.wait_error("empty")
    h.send_grasps([[np.nan, 0.0, 1.0]])
    h.wait_error("NaN")
    h.send_plane(frame="base_link")  # replans the latched (NaN) grasps: the frame is checked first
    h.wait_error("frame")
    h.send_plane()
    h.send_grasps([FAR])
    status = h.wait_error("no feasible grasp")
    assert "unreachable" in status.message
    assert {kv.key: kv.value for kv in status.values}["rejected.unreachable"] == "1"
    assert not h.traj and not h.selected  # nothing feasible: no trajectory
    h.send_grasps([TOP])
    assert spin_until(h.node, lambda: h.traj and h.selected, 60)
    assert h.proc.proc.poll() is None
    assert h.proc.stop() == 0


def test_replans_only_when_the_support_plane_moves(harness):
    h = harness
    h.send_plane()
    h.send_grasps([TOP])
    assert spin_until(h.node, lambda: h.traj, 60)
    n = len(h.traj)

    def plane_at(height: float) -> PoseStamped:
        return PoseStamped(
            header=header(),
            pose=pose_from_arrays(C[:3, :3] @ [0.0, 0.0, height] + C[:3, 3], matrix_to_quat(C[:3, :3])),
        )

    for height in (0.002, 0.005, 0.008):  # cloud_filter's frame-to-frame noise: no replan
        h.plane.publish(plane_at(height))
    spin_until(h.node, lambda: len(h.traj) > n, 3.0)
    assert len(h.traj) == n
    h.plane.publish(plane_at(0.011))  # 3 mm from the last, 11 mm from the one planned with
    assert spin_until(h.node, lambda: len(h.traj) > n, 30)


def test_base_frame_reads_the_base_from_tf_static(start_node, ros_node):
    """base_frame set: base_pose (left at its default, wrong for this cell) is not used, the
    node publishes no transform of its own and waits; once /tf_static connects the cloud frame
    to panda_link0 through the cell's root, it plans as with base_pose given."""
    from tf2_msgs.msg import TFMessage

    from loadshare_ros.core.frames import pose_matrix
    from loadshare_ros.nodes.conversions import transform_from_pose
    from loadshare_ros.nodes.static_transforms import TF_STATIC_QOS

    start_node("arm_executor", "-p", "base_frame:=panda_link0")
    h = Harness(ros_node)
    h.connect()
    heard = []
    h.node.create_subscription(TFMessage, "/tf_static", heard.append, TF_STATIC_QOS)
    h.send_plane()
    h.send_grasps([FAR, TOP])
    assert spin_until(
        h.node,
        lambda: any(
            s.level == DiagnosticStatus.WARN and "waiting for /tf_static" in s.message for s in h.diag
        ),
        30,
    ), [s.message for s in h.diag]
    assert not h.traj
    # the cell's tree: the world's root, the arm base at its origin, the camera's calibration
    tf = ros_node.create_publisher(TFMessage, "/tf_static", TF_STATIC_QOS)
    world_base = np.eye(4)
    world_base[:3, 3] = (0.7, -0.2, 0.0)
    cell = Header(frame_id="world")
    tf.publish(
        TFMessage(
            transforms=[
                transform_from_pose(cell, "panda_link0", (0.7, -0.2, 0.0, 0.0, 0.0, 0.0, 1.0)),
                transform_from_pose(
                    cell,
                    FRAME,
                    tuple(np.r_[(world_base @ WORLD_T_CLOUD)[:3, 3], matrix_to_quat(WORLD_T_CLOUD[:3, :3])]),
                ),
            ]
        )
    )
    assert spin_until(h.node, lambda: h.traj and h.selected, 60), [s.message for s in h.diag]
    np.testing.assert_allclose(pose_to_arrays(h.selected[-1].pose)[0], TOP, atol=1e-9)
    arm = ArmModel(ArmConfig(base_pose=tuple(BASE_POSE)))
    base_inv = np.linalg.inv(pose_matrix(BASE_POSE))
    q = np.array([p.positions for p in h.traj[-1].points])
    reached = [
        np.linalg.norm(arm.tcp_pose(qk)[:3, 3] - (base_inv[:3, :3] @ TOP + base_inv[:3, 3])) for qk in q
    ]
    assert min(reached) <= 1e-3
    assert all(t.header.frame_id == "world" for msg in heard for t in msg.transforms)
