"""Malformed inputs that bench/bench_fuzz.py found a node mishandling, each alone: the node
rejects or reports it and answers the next valid input as before."""

from __future__ import annotations

import numpy as np
from conftest import spin_until
from geometry_msgs.msg import PointStamped, PoseStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import ListParameters, SetParameters, SetParametersAtomically

from loadshare_ros.nodes.conversions import pose_array_from_arrays

NODE = "/loadshare/qp_postplanner"


def _call(ros_node, client, request):
    assert client.wait_for_service(timeout_sec=30)
    future = client.call_async(request)
    assert spin_until(ros_node, future.done, 10.0), "no answer"
    return future.result()


def _double(name: str, value: float) -> ParameterMsg:
    return ParameterMsg(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    )


def test_a_parameter_of_an_unknown_type_is_rejected_and_the_node_stays_up(ros_node, start_node):
    """rclpy's parameter service raised on a value type ParameterType does not define, which
    ended the node."""
    proc = start_node("qp_postplanner")
    client = ros_node.create_client(SetParameters, f"{NODE}/set_parameters")
    atomic = ros_node.create_client(SetParametersAtomically, f"{NODE}/set_parameters_atomically")
    unknown = ParameterMsg(name="epsilon", value=ParameterValue(type=64))
    good = _double("mass", 2.0)

    results = _call(ros_node, client, SetParameters.Request(parameters=[unknown, good])).results
    assert [r.successful for r in results] == [False, True]
    assert "epsilon" in results[0].reason and "64" in results[0].reason
    result = _call(ros_node, atomic, SetParametersAtomically.Request(parameters=[good, unknown])).result
    assert not result.successful and "epsilon" in result.reason
    assert proc.proc.poll() is None, "the node died"
    again = _call(ros_node, client, SetParameters.Request(parameters=[_double("mass", 3.0)]))
    assert again.results[0].successful
    assert proc.stop() == 0


def test_a_parameter_without_a_name_is_rejected(ros_node, start_node):
    """rclpy lets an empty name past its check for undeclared parameters (``any()`` of the names)
    and declared it."""
    start_node("qp_postplanner")
    client = ros_node.create_client(SetParameters, f"{NODE}/set_parameters")
    result = _call(ros_node, client, SetParameters.Request(parameters=[_double("", 1.0)])).results[0]
    assert not result.successful and "name" in result.reason
    lister = ros_node.create_client(ListParameters, f"{NODE}/list_parameters")
    assert "" not in _call(ros_node, lister, ListParameters.Request()).result.names


def test_grasp_candidates_with_a_zero_quaternion_are_rejected_and_others_normalised(ros_node, start_node):
    """A zero orientation passed the finite check, was ranked and published, and the markers'
    rotation raised (a bug report); an orientation of norm 1000 was published as it came."""
    from test_qp_postplanner import Inputs, Outputs, candidates

    start_node("qp_postplanner")
    inputs, out = Inputs(ros_node), Outputs(ros_node)
    assert spin_until(ros_node, lambda: inputs.cands.get_subscription_count() > 0)
    cand_pos, cand_quat = candidates()
    zero = cand_quat.copy()
    zero[3] = 0.0
    inputs.publish_all(cand_pos, zero)
    assert spin_until(ros_node, lambda: any("cannot rank" in m and "orientation" in m for m in out.errors()))
    long = cand_quat * 1000.0
    inputs.cands.publish(pose_array_from_arrays(inputs.header(), cand_pos, long))
    assert spin_until(ros_node, lambda: out.ranked)
    quats = np.array(
        [[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w] for p in out.ranked[-1].poses]
    )
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0)
    assert not [m for m in out.errors() if "bug while handling" in m]


def test_a_human_grasp_before_any_object_cloud_is_kept_for_it(ros_node, start_node):
    """The pre-planner compared the human grasp's stamp with the object cloud's before it checked
    that there was one: a human grasp first (after a reset, a restart) was a bug report."""
    import sys
    from pathlib import Path

    from geometry_msgs.msg import PointStamped
    from test_ega_preplanner import Rig

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit"))
    from test_faces import sim_object

    start_node("ega_preplanner")
    rig = Rig(ros_node)
    assert spin_until(ros_node, lambda: rig.human.get_subscription_count() > 0, 30.0)
    _, target, *_ = sim_object("box")
    human = PointStamped(header=rig.header(12))
    human.point.x, human.point.y, human.point.z = (float(v) for v in target.points[0])
    rig.human.publish(human)
    spin_until(ros_node, lambda: False, 1.0)
    rig.send_plane(target.foot, target.plane[:3])
    rig.send_cloud(target.points, sec=12)
    assert len(rig.wait_result(12).poses) > 0
    assert not [s.message for s in rig.diag if "bug while handling" in s.message]


def test_the_executor_tries_at_most_max_candidates_of_a_long_ranking(rclpy_context, monkeypatch):
    """A ranked_grasps of 10,000 poses none of which is feasible (here: every plan collides) took
    the executor minutes, deaf to everything else; it now walks the best MAX_CANDIDATES."""
    from test_arm_executor import QUAT, TOP, header

    import loadshare_ros.nodes.arm_executor as ae
    from loadshare_ros.core.arm import GraspRejected, Planner
    from loadshare_ros.nodes.conversions import pose_from_arrays

    calls, reports = [], []

    def collides(self, index, grasp, start=None):
        calls.append(index)
        raise GraspRejected("collision", "grasp: panda_link1_0 with support_slab")

    monkeypatch.setattr(Planner, "plan", collides)
    node = ae.ArmExecutor()  # in this process: its core is made to reject every grasp
    try:
        monkeypatch.setattr(node.diagnostics, "report", lambda level, text, **values: reports.append(text))
        node._inputs.offer("support_plane", PoseStamped(header=header(), pose=pose_from_arrays(TOP, QUAT)))
        # distinct poses: the planner plans a pose it has planned on this scene only once
        positions = TOP + np.arange(10_000)[:, None] * np.array([1e-6, 0.0, 0.0])
        node._inputs.offer(
            "ranked_grasps", pose_array_from_arrays(header(), positions, np.tile(QUAT, (10_000, 1)))
        )
        node.replan()
        tried = len(set(calls))
        assert tried < 10_000 and f"first {tried} of 10000" in reports[-1]
        assert tried == ae.MAX_CANDIDATES
    finally:
        node.destroy_node()


def test_a_kept_human_grasp_older_than_the_latch_gives_way_to_the_next(ros_node, start_node):
    """The post-planner waits while its human grasp is older than object_cog (the lift before's),
    but kept that one against every newer grasp within 1 cm of it: a detector that re-latched (a
    parameter change, a stamp-only garbage grasp before) never got its grasp ranked."""
    from test_qp_postplanner import AXES, COG, HUMAN, Inputs, Outputs, candidates

    from loadshare_ros.core.frames import matrix_to_quat
    from loadshare_ros.nodes.conversions import pose_from_arrays

    start_node("qp_postplanner")
    inputs, out = Inputs(ros_node), Outputs(ros_node)
    assert spin_until(ros_node, lambda: inputs.cands.get_subscription_count() > 0)
    cand_pos, cand_quat = candidates()

    def point(pub, p, sec):
        msg = PointStamped(header=inputs.header())
        msg.header.stamp.sec = sec
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
        pub.publish(msg)

    point(inputs.human, HUMAN, 5)  # stamped before the CoG's latch at 7
    inputs.plane.publish(
        PoseStamped(
            header=inputs.header(), pose=pose_from_arrays(COG - 0.1 * AXES[:, 2], matrix_to_quat(AXES))
        )
    )
    point(inputs.cog, COG, 7)
    inputs.cands.publish(pose_array_from_arrays(inputs.header(), cand_pos, cand_quat))
    assert spin_until(ros_node, lambda: any("older than the latch" in s.message for s in out.diag))
    point(inputs.human, HUMAN + [0.0, 0.0, 0.005], 9)  # this lift's grasp, 5 mm from the kept one
    assert spin_until(ros_node, lambda: out.ranked and len(out.ranked[-1].poses) > 0)


def test_a_robot_wrench_that_overflows_in_the_grasp_frame_is_not_published(ros_node, start_node):
    """robot_wrench was checked for finiteness before it was rotated into the grasp frame: a force
    near float64's largest overflowed there and expected_wrench went out with inf."""
    from geometry_msgs.msg import WrenchStamped
    from test_arm_executor import BASE_POSE, TOP, Harness, header

    from loadshare_ros.nodes.conversions import wrench_from_arrays

    start_node("arm_executor", "-p", f"base_pose:={BASE_POSE}")
    h = Harness(ros_node)
    h.connect()
    h.send_plane()
    h.send_grasps([TOP])
    assert spin_until(ros_node, lambda: h.selected, 60), [s.message for s in h.diag]
    huge = np.array([1.5e308, -1.5e308, 1.5e308])
    h.wrench.publish(WrenchStamped(header=header(), wrench=wrench_from_arrays(huge, np.zeros(3))))
    h.wait_error("optimal wrench is not finite")
    assert all(np.isfinite(w.wrench.force.x) and np.isfinite(w.wrench.torque.z) for w in h.expected)


def test_a_take_that_fails_in_the_shutdown_ends_the_node_cleanly():
    """SIGINT while messages stream in: the executor could still take one as the context shut down,
    and rclpy's conversion of it raised RuntimeError, ending the process with a traceback and
    exit code 1 instead of 0."""
    import subprocess
    import sys
    import textwrap

    from conftest import ROOT

    code = textwrap.dedent("""
        import rclpy
        from loadshare_ros.nodes import common
        def spin(node):
            rclpy.shutdown()  # what SIGINT does, then the executor's take fails
            raise RuntimeError("Unable to convert call argument '0' to Python object")
        common.rclpy.spin = spin
        raise SystemExit(common.run(lambda: rclpy.create_node("shutdown_race")))
    """)
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert result.returncode == 0, result.stderr
