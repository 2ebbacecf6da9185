"""ega_preplanner as a real node in its own process, over real DDS on loopback.

One node process serves the whole module (starting one costs seconds): the tests publish in
turn a simulated box cloud, bad clouds, no support plane and a human grasp, and read the latched
candidates, markers and /diagnostics.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import NodeProcess, spin_until
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from loadshare_ros.core.frames import frame_from_z, matrix_to_quat
from loadshare_ros.core.grasps import PrePlannerConfig, plan_grasps
from loadshare_ros.nodes.common import LATCHED_QOS
from loadshare_ros.nodes.conversions import cloud_from_points, pose_array_to_arrays, pose_from_arrays

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit"))
from test_faces import sim_object  # noqa: E402  (the simulated scenes of the unit tests)

FRAME = "camera_depth_optical_frame"


class Rig:
    def __init__(self, node):
        self.node = node
        self.cloud = node.create_publisher(PointCloud2, "/loadshare/object_cloud", LATCHED_QOS)
        self.plane = node.create_publisher(PoseStamped, "/loadshare/support_plane", LATCHED_QOS)
        self.human = node.create_publisher(PointStamped, "/loadshare/human_grasp", LATCHED_QOS)
        self.grasps: list[PoseArray] = []
        self.markers: list[MarkerArray] = []
        self.diag: list[DiagnosticStatus] = []
        node.create_subscription(PoseArray, "/loadshare/grasp_candidates", self.grasps.append, LATCHED_QOS)
        node.create_subscription(
            MarkerArray, "/loadshare/ega_preplanner/markers", self.markers.append, LATCHED_QOS
        )
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.reset = node.create_client(Trigger, "/loadshare/ega_preplanner/reset")

    def _on_diag(self, msg):
        self.diag.extend(s for s in msg.status if s.name.endswith("ega_preplanner"))

    def header(self, sec: int):
        msg = PoseStamped()
        msg.header.frame_id = FRAME
        msg.header.stamp.sec = sec
        return msg.header

    def send_cloud(self, points, sec: int):
        self.cloud.publish(cloud_from_points(self.header(sec), np.asarray(points, np.float32)))

    def send_plane(self, point, normal, sec: int = 1):
        quat = matrix_to_quat(frame_from_z(normal))
        self.plane.publish(PoseStamped(header=self.header(sec), pose=pose_from_arrays(point, quat)))

    def wait_result(self, sec: int, timeout: float = 20.0) -> PoseArray:
        assert spin_until(self.node, lambda: any(g.header.stamp.sec == sec for g in self.grasps), timeout)
        spin_until(self.node, lambda: False, 0.3)  # the diagnostics published with it
        return next(g for g in reversed(self.grasps) if g.header.stamp.sec == sec)

    def last_diag(self) -> DiagnosticStatus:
        return self.diag[-1]


@pytest.fixture(scope="module")
def rig_and_node(rclpy_context):
    import rclpy

    proc = NodeProcess("ega_preplanner")
    node = rclpy.create_node("test_ega_preplanner")
    rig = Rig(node)
    assert spin_until(
        node, lambda: rig.cloud.get_subscription_count() > 0 and rig.plane.get_subscription_count() > 0, 30.0
    ), "node did not start"
    yield rig, proc
    node.destroy_node()
    assert proc.stop() == 0, proc.output


def test_missing_support_plane_gives_zero_candidates(rig_and_node):
    rig, _ = rig_and_node
    _, target, *_ = sim_object("box")
    rig.send_cloud(target.points, sec=10)
    msg = rig.wait_result(10)
    assert len(msg.poses) == 0 and msg.header.frame_id == FRAME
    status = rig.last_diag()
    assert status.level == DiagnosticStatus.ERROR and "no support plane" in status.message


def test_box_candidates_match_the_core(rig_and_node):
    rig, _ = rig_and_node
    _, target, *_ = sim_object("box")
    rig.send_plane(target.foot, target.plane[:3])
    rig.send_cloud(target.points, sec=11)
    msg = rig.wait_result(11)
    expected = plan_grasps(target.points, (target.foot, target.plane[:3]), PrePlannerConfig())
    pos, quat = pose_array_to_arrays(msg)
    assert len(msg.poses) == len(expected) > 0
    np.testing.assert_allclose(pos, expected.positions, atol=1e-6)
    np.testing.assert_allclose(np.abs(np.sum(quat * expected.quats, axis=1)), 1.0, atol=1e-6)
    status = rig.last_diag()
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == DiagnosticStatus.OK
    assert values["candidates"] == str(len(expected)) and values["faces"] == str(len(expected.faces))
    assert values["rejected_sides.too_wide"] == str(expected.rejected_sides["too_wide"])
    assert values["rejected_candidates.support_collision"] == str(
        expected.rejected_candidates["support_collision"]
    )
    assert spin_until(
        rig.node,
        lambda: any(len(m.markers) == 1 + len(expected.faces) + len(expected) for m in rig.markers),
        5.0,
    )


def test_human_grasp_removes_candidates(rig_and_node):
    rig, _ = rig_and_node
    scene, target, rot, origin = sim_object("box")
    human = rot.T @ (scene.grasp_point - origin)
    msg = PointStamped(header=rig.header(12))
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in human)
    n_before = len(rig.grasps)
    rig.human.publish(msg)
    assert spin_until(rig.node, lambda: len(rig.grasps) > n_before, 20.0)
    spin_until(rig.node, lambda: False, 0.3)
    expected = plan_grasps(target.points, (target.foot, target.plane[:3]), PrePlannerConfig(), human)
    assert len(rig.grasps[-1].poses) == len(expected)
    values = {kv.key: kv.value for kv in rig.last_diag().values}
    assert int(values["rejected_candidates.human_collision"]) > 0


@pytest.mark.parametrize("case", ["empty", "tiny", "sphere"])
def test_bad_clouds_give_zero_candidates_and_a_clear_diagnostic(rig_and_node, case):
    rig, proc = rig_and_node
    sec = {"empty": 20, "tiny": 21, "sphere": 22}[case]
    rng = np.random.default_rng(0)
    if case == "empty":
        pts = np.zeros((0, 3))
    elif case == "tiny":
        pts = rng.normal(0, 0.05, (10, 3)) + [0, 0, 1.5]
    else:
        d = rng.normal(size=(12000, 3))
        pts = 0.12 * d / np.linalg.norm(d, axis=1, keepdims=True) + [0.0, 0.0, 1.5]
        pts = pts[pts[:, 2] < 1.5]
    rig.send_cloud(pts, sec=sec)
    msg = rig.wait_result(sec)
    assert len(msg.poses) == 0
    status = rig.last_diag()
    assert status.level == DiagnosticStatus.ERROR
    assert ("too few points" in status.message) if case != "sphere" else ("no planar" in status.message)
    assert proc.proc.poll() is None, "the node must survive bad input"


def test_faces_wider_than_the_hand_give_zero_candidates_after_a_parameter_change(rig_and_node):
    rig, _ = rig_and_node
    client = rig.node.create_client(SetParameters, "/loadshare/ega_preplanner/set_parameters")
    assert client.wait_for_service(timeout_sec=10.0)

    def set_opening(value: float) -> None:
        param = ParameterMsg(
            name="gripper.max_opening",
            value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value),
        )
        future = client.call_async(SetParameters.Request(parameters=[param]))
        assert spin_until(rig.node, future.done, 10.0) and future.result().results[0].successful

    _, target, *_ = sim_object("box")
    rig.send_cloud(target.points, sec=40)
    assert len(rig.wait_result(40).poses) > 0
    n_before = len(rig.grasps)
    set_opening(0.12)  # the box's sides are 0.20 m and more: the hand fits nowhere
    assert spin_until(rig.node, lambda: len(rig.grasps) > n_before, 20.0)
    spin_until(rig.node, lambda: False, 0.3)
    assert len(rig.grasps[-1].poses) == 0
    status = rig.last_diag()
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == DiagnosticStatus.WARN and "fits nowhere" in status.message
    assert values["rejected_sides.too_wide"] == "6" and values["faces"] == "3"
    set_opening(PrePlannerConfig().gripper_max_opening)


def test_support_plane_in_another_frame_gives_zero_candidates(rig_and_node):
    rig, _ = rig_and_node
    _, target, *_ = sim_object("box")
    quat = matrix_to_quat(frame_from_z(target.plane[:3]))
    header = rig.header(1)
    header.frame_id = "base_link"
    rig.plane.publish(PoseStamped(header=header, pose=pose_from_arrays(target.foot, quat)))
    rig.send_cloud(target.points, sec=50)
    assert len(rig.wait_result(50).poses) == 0
    assert "base_link" in rig.last_diag().message and rig.last_diag().level == DiagnosticStatus.ERROR
    rig.send_plane(target.foot, target.plane[:3])
    rig.send_cloud(target.points, sec=51)
    assert len(rig.wait_result(51).poses) > 0


def test_reset_forgets_the_inputs(rig_and_node):
    rig, _ = rig_and_node
    assert rig.reset.wait_for_service(timeout_sec=10.0)
    future = rig.reset.call_async(Trigger.Request())
    assert spin_until(rig.node, future.done, 10.0) and future.result().success
    _, target, *_ = sim_object("box")
    rig.send_cloud(target.points, sec=30)  # no support plane since the reset
    assert len(rig.wait_result(30).poses) == 0
    assert "no support plane" in rig.last_diag().message


def settled(rig, send) -> int:
    """Send the inputs, wait until the node has planned with all of them (the topics arrive in
    any order, each may replan) and published candidates, then a while longer; the number of
    results then."""
    n = len(rig.grasps)
    send()
    assert spin_until(rig.node, lambda: len(rig.grasps) > n and len(rig.grasps[-1].poses) > 0, 20.0)
    spin_until(rig.node, lambda: False, 1.5)  # the replans of the other inputs (tens of ms each)
    return len(rig.grasps)


def test_replans_only_when_the_support_plane_moves(rig_and_node):
    # cloud_filter republishes the plane with every frame: its noise must not replan; steps that
    # add up to a real move must (the plane planned with is kept, not the last one received)
    rig, _ = rig_and_node
    _, target, *_ = sim_object("box")
    normal = target.plane[:3]
    n = settled(
        rig, lambda: (rig.send_plane(target.foot, normal, sec=20), rig.send_cloud(target.points, sec=20))
    )
    for step in range(1, 4):  # 3, 6, 9 mm: no replan
        rig.send_plane(target.foot + 0.003 * step * normal, normal, sec=20)
    spin_until(rig.node, lambda: len(rig.grasps) > n, 2.0)
    assert len(rig.grasps) == n
    rig.send_plane(target.foot + 0.012 * normal, normal, sec=20)  # 12 mm from the one planned with
    assert spin_until(rig.node, lambda: len(rig.grasps) > n, 20.0)


def test_replans_only_when_the_human_grasp_moves(rig_and_node):
    # the detector re-reports the human grasp with every frame: millimetres of smoothing noise
    # must not replan, a centimetre must
    rig, _ = rig_and_node
    scene, target, rot, origin = sim_object("box")
    human = rot.T @ (scene.grasp_point - origin)

    def send(point, sec):
        msg = PointStamped(header=rig.header(sec))
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in point)
        rig.human.publish(msg)

    n = settled(
        rig,
        lambda: (
            rig.send_plane(target.foot, target.plane[:3], sec=21),
            rig.send_cloud(target.points, sec=21),
            send(human, 30),
        ),
    )
    for step in range(1, 4):  # 3, 6, 9 mm from the grasp planned with
        send(human + (0.003 * step, 0.0, 0.0), 30)
    spin_until(rig.node, lambda: len(rig.grasps) > n, 2.0)
    assert len(rig.grasps) == n
    send(human + (0.012, 0.0, 0.0), 30)
    assert spin_until(rig.node, lambda: len(rig.grasps) > n, 20.0)


def test_plans_with_the_plane_of_the_object_clouds_frame_whichever_came_first(rig_and_node):
    """A planner that matched cloud_filter late, or waited for a core, kept another frame's plane
    than one that did not: both plan with the plane of object_cloud's frame (the same stamp),
    so a replay repeats to the bit."""
    rig, _ = rig_and_node
    assert rig.reset.wait_for_service(timeout_sec=10.0)
    future = rig.reset.call_async(Trigger.Request())
    assert spin_until(rig.node, future.done, 10.0) and future.result().success
    _, target, *_ = sim_object("chair")  # the support plane trims its candidates
    normal = target.plane[:3]
    tilted = frame_from_z(normal) @ np.array([np.sin(np.radians(1.0)), 0.0, np.cos(np.radians(1.0))])
    earlier = (target.foot + 0.005 * normal, tilted)  # within the replan tolerance: kept
    rig.send_plane(*earlier, sec=60)
    rig.send_plane(target.foot, normal, sec=61)
    spin_until(rig.node, lambda: False, 1.0)  # the planes in before the object: the usual order
    rig.send_cloud(target.points, sec=61)
    pos, _ = pose_array_to_arrays(rig.wait_result(61))
    assert sum(g.header.stamp.sec == 61 for g in rig.grasps) == 1  # planned once, with that plane
    expected = plan_grasps(target.points, (target.foot, normal), PrePlannerConfig())
    kept = plan_grasps(target.points, earlier, PrePlannerConfig())
    assert kept.positions.shape != expected.positions.shape or not np.allclose(
        kept.positions, expected.positions, atol=1e-4
    )
    assert pos.shape == expected.positions.shape
    np.testing.assert_allclose(pos, expected.positions, atol=1e-6)
