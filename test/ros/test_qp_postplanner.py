"""qp_postplanner as a real node in its own process, over real DDS on loopback."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, spin_until
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, WrenchStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from loadshare_ros.core.frames import frame_from_z, matrix_to_quat
from loadshare_ros.core.loadshare import PostPlannerConfig, rank
from loadshare_ros.core.pointcloud import table_buffer
from loadshare_ros.node_table import CANDIDATE_FIELDS, RANKING_FIELDS
from loadshare_ros.nodes.common import LATCHED_QOS
from loadshare_ros.nodes.conversions import (
    cloud_from_buffer,
    cloud_to_array,
    pose_array_from_arrays,
    pose_from_arrays,
)

FRAME = "camera_depth_optical_frame"
# A table seen by the camera: the support normal is -y (up) in the optical frame, tilted.
AXES = frame_from_z(np.array([0.0, -0.8, -0.6]), x_hint=np.array([1.0, 0.0, 0.0]))
COG = np.array([0.1, 0.2, 2.0])
HUMAN = COG + AXES @ np.array([0.35, 0.05, 0.02])


def candidates(n: int = 12, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    local = np.column_stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.3, 0.3, n), np.full(n, 0.02)])
    quat = np.tile(matrix_to_quat(AXES @ np.diag([1.0, -1.0, -1.0])), (n, 1))
    return COG + local @ AXES.T, quat


class Inputs:
    """Publishes the post-planner's four inputs from the test's node."""

    def __init__(self, node):
        self.node = node
        self.human = node.create_publisher(PointStamped, "/loadshare/human_grasp", LATCHED_QOS)
        self.cog = node.create_publisher(PointStamped, "/loadshare/object_cog", LATCHED_QOS)
        self.cands = node.create_publisher(PoseArray, "/loadshare/grasp_candidates", LATCHED_QOS)
        self.plane = node.create_publisher(PoseStamped, "/loadshare/support_plane", LATCHED_QOS)

    def header(self, frame: str = FRAME):
        msg = PoseStamped()
        msg.header.frame_id = frame
        msg.header.stamp.sec = 7
        return msg.header

    def point(self, pub, p, frame=FRAME):
        msg = PointStamped(header=self.header(frame))
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
        pub.publish(msg)

    def publish_all(self, cand_pos, cand_quat, human=HUMAN, frame=FRAME):
        self.plane.publish(
            PoseStamped(
                header=self.header(), pose=pose_from_arrays(COG - 0.1 * AXES[:, 2], matrix_to_quat(AXES))
            )
        )
        self.point(self.cog, COG)
        self.point(self.human, human)
        self.cands.publish(pose_array_from_arrays(self.header(frame), cand_pos, cand_quat))


class Outputs:
    def __init__(self, node, qos=LATCHED_QOS):
        self.ranked, self.costs, self.details, self.robot, self.markers = [], [], [], [], []
        self.diag: list[DiagnosticStatus] = []
        node.create_subscription(PoseArray, "/loadshare/ranked_grasps", self.ranked.append, qos)
        node.create_subscription(Float64MultiArray, "/loadshare/ranked_costs", self.costs.append, qos)
        node.create_subscription(Float64MultiArray, "/loadshare/ranked_details", self.details.append, qos)
        node.create_subscription(WrenchStamped, "/loadshare/robot_wrench", self.robot.append, qos)
        self.ranking = []
        node.create_subscription(PointCloud2, "/loadshare/ranking", self.ranking.append, qos)
        node.create_subscription(MarkerArray, "/loadshare/markers", self.markers.append, qos)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

    def _on_diag(self, msg):
        self.diag.extend(s for s in msg.status if s.name.endswith("qp_postplanner"))

    def errors(self):
        return [s.message for s in self.diag if s.level == DiagnosticStatus.ERROR]


def expected_ranking(cand_pos, human=HUMAN, config=None):
    config = config or PostPlannerConfig()
    return rank(
        ((human - COG) @ AXES)[None],
        (cand_pos - COG) @ AXES,
        config.wrenches(),
        [config.human()],
        config.robot(),
        config.cog_sigma,
        config.human_clearance,
    )


def start_planner(ros_node, start_node):
    """A running qp_postplanner, with the test's publishers of its inputs matched to it and
    subscribers of its outputs."""
    proc = start_node("qp_postplanner")
    inputs, out = Inputs(ros_node), Outputs(ros_node)
    assert spin_until(ros_node, lambda: inputs.cands.get_subscription_count() > 0)
    return proc, inputs, out


def test_ranking_matches_core_and_reaches_late_subscribers(ros_node, start_node):
    node_proc, inputs, out = start_planner(ros_node, start_node)
    cand_pos, cand_quat = candidates()
    inputs.publish_all(cand_pos, cand_quat)
    assert spin_until(
        ros_node, lambda: out.ranked and out.costs and out.details and out.robot and out.markers
    )

    ref = expected_ranking(cand_pos)
    ranked = np.array([[p.position.x, p.position.y, p.position.z] for p in out.ranked[-1].poses])
    np.testing.assert_allclose(ranked, cand_pos[ref.order], atol=1e-9)
    costs = np.array(out.costs[-1].data)
    np.testing.assert_allclose(costs, ref.costs[ref.order], rtol=1e-9)
    assert np.all(np.diff(costs) >= 0)
    assert len(ref.order) < len(cand_pos) or np.all(~ref.too_close)
    details = np.array(out.details[-1].data).reshape(-1, 4)
    np.testing.assert_allclose(details[:, 1], ref.robot_share[ref.order], rtol=1e-9)
    np.testing.assert_array_equal(details[:, 3], ref.order)
    assert out.ranked[-1].header.frame_id == FRAME and out.ranked[-1].header.stamp.sec == 7
    # The robot's wrench, back in the camera frame: its force along the support normal is its
    # share of the weight.
    f = out.robot[-1].wrench.force
    lift = np.array([f.x, f.y, f.z]) @ AXES[:, 2]
    assert lift == pytest.approx(ref.robot_share[ref.order[0]] * 9.81, rel=1e-6)

    # The whole ranking in one stamped message: the same rows, the robot's optimum per grasp.
    assert spin_until(ros_node, lambda: out.ranking)
    table = out.ranking[-1]
    assert table.header == out.ranked[-1].header
    assert [f.name for f in table.fields] == list(RANKING_FIELDS)
    rows = cloud_to_array(table, RANKING_FIELDS).reshape(-1)
    positions = np.column_stack([rows["x"], rows["y"], rows["z"]])
    np.testing.assert_allclose(positions, cand_pos[ref.order], atol=1e-12)
    np.testing.assert_allclose(rows["cost"], ref.costs[ref.order], rtol=1e-12)
    np.testing.assert_array_equal(rows["candidate_index"], ref.order)
    assert np.all(np.isnan(rows["opening"]))  # no candidates table was published
    robot = np.column_stack([rows[n] for n in ("fx", "fy", "fz", "tx", "ty", "tz")])
    np.testing.assert_allclose(robot[0, :3], [f.x, f.y, f.z], atol=1e-12)  # robot_wrench is row 0's
    expected = ref.wrenches[ref.order, -1] @ np.kron(np.eye(2), AXES.T)
    np.testing.assert_allclose(robot, expected, atol=1e-12)

    # A late subscriber (RViz, another stack) still gets the last ranking and markers.
    late = Outputs(ros_node)
    assert spin_until(ros_node, lambda: late.ranked and late.markers and late.costs)
    assert len(late.ranked[-1].poses) == len(ref.order)
    kinds = {m.type for m in late.markers[-1].markers}
    assert {2, 1, 0} <= kinds  # spheres, cubes (candidates) and arrows (best's axes)
    assert node_proc.stop() == 0


def test_bad_inputs_are_reported_and_the_next_good_input_is_ranked(ros_node, start_node):
    _, inputs, out = start_planner(ros_node, start_node)
    cand_pos, cand_quat = candidates()

    inputs.publish_all(cand_pos, cand_quat, human=np.array([np.nan, 0.0, 1.0]))
    assert spin_until(ros_node, lambda: any("non-finite" in m for m in out.errors()))
    assert not out.ranked

    inputs.publish_all(cand_pos, cand_quat, frame="other_frame")
    assert spin_until(ros_node, lambda: any("different frames" in m for m in out.errors()))

    inputs.publish_all(cand_pos[:0], cand_quat[:0])
    assert spin_until(ros_node, lambda: any("empty" in m for m in out.errors()))
    assert spin_until(ros_node, lambda: out.ranked and not out.ranked[-1].poses)

    inputs.publish_all(cand_pos, cand_quat)
    ref = expected_ranking(cand_pos)
    assert spin_until(
        ros_node,
        lambda: (
            out.ranked
            and len(out.ranked[-1].poses) == len(ref.order)
            and out.costs
            and len(out.costs[-1].data) == len(ref.order)
        ),
    )
    np.testing.assert_allclose(np.array(out.costs[-1].data), ref.costs[ref.order], rtol=1e-9)


def _set(ros_node, client, name, value: ParameterValue):
    request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=value)])
    future = client.call_async(request)
    assert spin_until(ros_node, future.done)
    return future.result().results[0]


def test_parameter_changes_are_validated_and_replan(ros_node, start_node):
    _, inputs, out = start_planner(ros_node, start_node)
    client = ros_node.create_client(SetParameters, "/loadshare/qp_postplanner/set_parameters")
    assert client.wait_for_service(timeout_sec=20)
    cand_pos, cand_quat = candidates()
    inputs.publish_all(cand_pos, cand_quat)
    assert spin_until(ros_node, lambda: out.costs)

    bad = _set(
        ros_node, client, "epsilon", ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0)
    )
    assert not bad.successful and "epsilon" in bad.reason
    bad = _set(
        ros_node, client, "task", ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="dance")
    )
    assert not bad.successful and "task" in bad.reason

    n_before = len(out.costs)
    good = _set(
        ros_node, client, "epsilon", ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.5)
    )
    assert good.successful
    assert spin_until(ros_node, lambda: len(out.costs) > n_before)
    ref = expected_ranking(cand_pos, config=PostPlannerConfig(epsilon=0.5))
    np.testing.assert_allclose(np.array(out.costs[-1].data), ref.costs[ref.order], rtol=1e-9)


def test_invalid_start_up_parameters_fail_loudly(start_node):
    proc = start_node("qp_postplanner", "-p", "mass:=-2.0")
    assert proc.proc.wait(timeout=30) == 1
    proc.stop()
    assert "mass" in proc.output


def test_readme_listener_example_receives_the_ranking(ros_node, start_node):
    """examples/ranked_grasps_listener.py, as the README shows it, started after the ranking."""
    _, inputs, out = start_planner(ros_node, start_node)
    cand_pos, cand_quat = candidates()
    inputs.publish_all(cand_pos, cand_quat)
    assert spin_until(ros_node, lambda: out.costs)
    ref = expected_ranking(cand_pos)
    listener = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "ranked_grasps_listener.py"), "--once"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert listener.returncode == 0, listener.stderr
    best = cand_pos[ref.order[0]]
    assert f"{len(ref.order)} grasps in {FRAME}" in listener.stdout
    assert f"best at ({best[0]:.3f}, {best[1]:.3f}, {best[2]:.3f})" in listener.stdout
    assert f"cost {ref.costs[ref.order[0]]:.3f}" in listener.stdout


def test_a_killed_and_restarted_node_recovers_the_latched_inputs(ros_node, start_node):
    """The inputs are transient local: a post-planner killed mid-run and started again gets them
    back from their publishers and publishes the same ranking; late subscribers get it too."""
    first, inputs, out = start_planner(ros_node, start_node)
    cand_pos, cand_quat = candidates()
    inputs.publish_all(cand_pos, cand_quat)
    assert spin_until(ros_node, lambda: out.costs and out.ranked)
    before = np.array(out.costs[-1].data)
    first.proc.kill()  # no clean shutdown
    first.proc.wait(10)
    assert spin_until(ros_node, lambda: inputs.cands.get_subscription_count() == 0)

    start_node("qp_postplanner")  # the inputs are not published again
    late = Outputs(ros_node)
    assert spin_until(ros_node, lambda: late.costs and late.markers and late.ranked, timeout=30)
    np.testing.assert_allclose(np.array(late.costs[-1].data), before, rtol=1e-12)
    assert len(late.ranked[-1].poses) == len(before)


def test_the_task_frame_takes_the_plane_of_the_cogs_frame(ros_node, start_node):
    """Whichever support planes came first (a planner that matched late, or waited for a core),
    the ranking uses the plane with object_cog's stamp once it has it: a replay repeats."""
    _, inputs, out = start_planner(ros_node, start_node)
    cand_pos, cand_quat = candidates()
    tilted = AXES @ frame_from_z(np.array([0.0, np.sin(np.radians(1.0)), np.cos(np.radians(1.0))]))
    earlier = PoseStamped(
        header=inputs.header(), pose=pose_from_arrays(COG - 0.1 * AXES[:, 2], matrix_to_quat(tilted))
    )
    earlier.header.stamp.sec = 5  # an earlier frame's plane, 1 deg off: within the replan tolerance
    inputs.plane.publish(earlier)
    inputs.point(inputs.cog, COG)  # stamped 7
    inputs.point(inputs.human, HUMAN)
    inputs.cands.publish(pose_array_from_arrays(inputs.header(), cand_pos, cand_quat))
    assert spin_until(ros_node, lambda: out.costs)
    first = np.array(out.costs[-1].data)
    ref = expected_ranking(cand_pos)
    assert not np.allclose(first, ref.costs[ref.order], rtol=1e-6)  # ranked in the tilted frame
    seen = len(out.costs)
    inputs.plane.publish(
        PoseStamped(
            header=inputs.header(), pose=pose_from_arrays(COG - 0.1 * AXES[:, 2], matrix_to_quat(AXES))
        )
    )  # the CoG's frame's plane (stamp 7)
    assert spin_until(ros_node, lambda: len(out.costs) > seen)
    np.testing.assert_allclose(np.array(out.costs[-1].data), ref.costs[ref.order], rtol=1e-9)


def test_a_support_plane_stamped_back_in_time_forgets_the_inputs(ros_node, start_node):
    """A looped bag: the next support plane is stamped seconds before the newest one. The
    post-planner forgets the latched inputs (they belong to the first pass) and waits for new
    ones, which it ranks."""
    _, inputs, out = start_planner(ros_node, start_node)
    cand_pos, cand_quat = candidates()
    inputs.publish_all(cand_pos, cand_quat)
    assert spin_until(ros_node, lambda: out.ranked)
    plane = pose_from_arrays(COG - 0.1 * AXES[:, 2], matrix_to_quat(AXES))
    back = PoseStamped(header=inputs.header(), pose=plane)
    back.header.stamp.sec = 2  # 5 s before the inputs' stamp 7
    inputs.plane.publish(back)
    assert spin_until(
        ros_node,
        lambda: any(s.level == DiagnosticStatus.WARN and "jumped back" in s.message for s in out.diag),
    )
    waiting = "waiting for human_grasp, object_cog, grasp_candidates"
    assert spin_until(ros_node, lambda: any(waiting in s.message for s in out.diag))
    n = len(out.ranked)
    inputs.publish_all(cand_pos, cand_quat)  # the second pass's inputs, stamp 7 again
    assert spin_until(ros_node, lambda: len(out.ranked) > n)


def test_the_ranking_carries_the_openings_of_the_candidates_table(ros_node, start_node):
    """ega_preplanner's candidates table (same header, same grasps) gives each ranked grasp its
    hand opening; a table of another header is not used."""
    _, inputs, out = start_planner(ros_node, start_node)
    table_pub = ros_node.create_publisher(PointCloud2, "/loadshare/candidates", LATCHED_QOS)
    cand_pos, cand_quat = candidates()
    opening = np.linspace(0.05, 0.30, len(cand_pos))
    table = np.column_stack([cand_pos, cand_quat, opening])
    table_pub.publish(cloud_from_buffer(inputs.header(), table_buffer(CANDIDATE_FIELDS, table)))
    assert spin_until(ros_node, lambda: table_pub.get_subscription_count() > 0)
    inputs.publish_all(cand_pos, cand_quat)
    ref = expected_ranking(cand_pos)

    def openings():
        rows = cloud_to_array(out.ranking[-1], RANKING_FIELDS).reshape(-1) if out.ranking else None
        return rows["opening"] if rows is not None and len(rows) else None

    assert spin_until(ros_node, lambda: openings() is not None and not np.isnan(openings()).any())
    np.testing.assert_allclose(openings(), opening[ref.order])
