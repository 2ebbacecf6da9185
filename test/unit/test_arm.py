"""The arm executor's core: hand model, IK, feasibility, trajectories (no ROS)."""

from __future__ import annotations

import dataclasses
import math

import coal
import numpy as np
import pinocchio as pin
import pytest
from conftest import ROOT

from loadshare_ros.core.arm import (
    HAND_JOINTS,
    MAX_OBJECT_BOXES,
    PANDA_READY,
    ArmConfig,
    ArmError,
    ArmModel,
    GraspRejected,
    Scene,
    box_footprints,
    find_hand_urdf,
    grasp_transforms,
    object_boxes,
    prism,
    reason_counts,
    scene_of,
    wrench_in_grasp_frame,
)
from loadshare_ros.core.frames import matrix_to_quat, quat_to_matrix
from loadshare_ros.core.grasps import PrePlannerConfig

# A camera-like cloud frame (z forward, x right, y down) looking down 30 deg at the floor; the arm
# base stands at the world origin, so base_pose = cloud_T_world.
_PITCH = math.radians(30)
WORLD_T_CLOUD = np.eye(4)
WORLD_T_CLOUD[:3, :3] = np.column_stack(
    [[0, -1, 0], [-math.sin(_PITCH), 0, -math.cos(_PITCH)], [math.cos(_PITCH), 0, -math.sin(_PITCH)]]
)
WORLD_T_CLOUD[:3, 3] = [-1.5, 0.2, 1.1]
CLOUD_T_WORLD = np.linalg.inv(WORLD_T_CLOUD)
BASE_POSE = tuple(CLOUD_T_WORLD[:3, 3]) + tuple(matrix_to_quat(CLOUD_T_WORLD[:3, :3]))
BOX_CENTER, BOX_HALF = np.array([0.55, 0.0, 0.10]), np.array([0.15, 0.10, 0.10])


def to_cloud(world_pose: np.ndarray) -> np.ndarray:
    return CLOUD_T_WORLD @ world_pose


def pose(position, x, y, z) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, y, z])
    t[:3, 3] = position
    return t


TOP_GRASP = pose(BOX_CENTER + [0, 0, BOX_HALF[2]], [-1, 0, 0], [0, 1, 0], [0, 0, -1])
FAR_GRASP = pose([2.0, 0.0, 0.2], [-1, 0, 0], [0, 1, 0], [0, 0, -1])
# On the box's +y side, closing vertically: the lower fingers go through the floor.
LOW_SIDE_GRASP = pose(BOX_CENTER + [0, BOX_HALF[1], 0], [1, 0, 0], [0, 0, 1], [0, -1, 0])


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel(ArmConfig(base_pose=BASE_POSE))


@pytest.fixture(scope="module")
def one_standoff() -> ArmModel:
    """The arm with pregrasp_distance as its only pre-grasp stand-off."""
    return ArmModel(ArmConfig(base_pose=BASE_POSE, pregrasp_min_distance=0.15, pregrasp_max_distance=0.15))


def box_scene() -> Scene:
    c = CLOUD_T_WORLD
    return Scene(
        c[:3, 3], c[:3, 2], (c[:3, :3] @ BOX_CENTER + c[:3, 3])[None], c[:3, :3][None], BOX_HALF[None]
    )


# ---- the hand -----------------------------------------------------------------------------


def test_hand_urdf_has_four_actuated_joints_and_coupled_fingers():
    assert find_hand_urdf() == ROOT / "urdf" / "barrett_hand.urdf"  # the source tree's, run from it
    hand = pin.buildModelFromUrdf(str(find_hand_urdf()), mimic=True)
    assert hand.nq == 4
    assert {hand.names[j] for j in range(1, hand.njoints) if hand.joints[j].nq} == set(HAND_JOINTS)
    data = hand.createData()
    q = np.array([0.4, 0.9, 0.6, 0.3])  # spread, flex of fingers 1, 2, 3
    pin.forwardKinematics(hand, data, q)
    rel = {n: data.oMi[hand.getJointId(n)] for n in ("bh_j11_joint", "bh_j21_joint")}
    # finger 2 spreads the mirror way of finger 1
    z1 = pin.log3(rel["bh_j11_joint"].rotation)[2]
    z2 = pin.log3(rel["bh_j21_joint"].rotation)[2]
    assert z1 == pytest.approx(0.4) and z2 == pytest.approx(-0.4)
    for prox, dist, value in (("bh_j12_joint", "bh_j13_joint", 0.9), ("bh_j32_joint", "bh_j33_joint", 0.3)):
        r = data.oMi[hand.getJointId(prox)].rotation.T @ data.oMi[hand.getJointId(dist)].rotation
        assert np.linalg.norm(pin.log3(r)) == pytest.approx(value / 3, rel=1e-3)


def test_grasp_frame_follows_the_convention_and_the_opening_matches_the_preplanner():
    hand = pin.buildModelFromUrdf(str(find_hand_urdf()), mimic=True)
    geom = pin.buildGeomFromUrdf(hand, str(find_hand_urdf()), pin.COLLISION)
    data, gdata = hand.createData(), geom.createData()
    tcp = hand.getFrameId("grasp_frame")

    def fingertips(q):
        pin.framesForwardKinematics(hand, data, q)
        pin.updateGeometryPlacements(hand, data, geom, gdata)
        world_t_tcp = data.oMf[tcp]
        tips = {}
        for k, g in enumerate(geom.geometryObjects):
            if g.name.endswith("3_link_0"):  # distal links
                m = world_t_tcp.actInv(gdata.oMg[k])
                tips[g.name[10]] = m.translation + m.rotation @ [0, 0, g.geometry.halfSide[2]]
        return tips

    opened = fingertips(np.zeros(4))
    # fingers reach forward along z (the approach), 1 and 2 on +y, 3 on -y
    assert all(t[2] > 0.1 for t in opened.values())
    assert opened["1"][1] > 0.15 and opened["2"][1] > 0.15 and opened["3"][1] < -0.15
    thickness = 0.02
    opening = opened["1"][1] - opened["3"][1] - thickness
    assert opening == pytest.approx(PrePlannerConfig().gripper_max_opening, abs=1e-6)
    closing = fingertips(np.array([0.0, 0.5, 0.5, 0.5]))
    # flexing moves every finger along y towards the grasp point (y is the closing direction)
    assert all(abs(closing[k][1]) < abs(opened[k][1]) - 0.05 for k in "123")


def test_the_arm_model_has_no_panda_hand_and_the_hand_on_the_flange(arm):
    names = [f.name for f in arm.model.frames]
    assert "panda_hand" not in names and "panda_leftfinger" not in names
    assert arm.model.nq == 11 and arm.joint_names[:7] == tuple(f"panda_joint{i}" for i in range(1, 8))
    geoms = {g.name for g in arm.collision_model.geometryObjects}
    assert {"panda_link7_0", "bh_base_link_0", "bh_finger_33_link_0"} <= geoms
    # the grasp frame of the IK model and of the full model agree
    q = np.concatenate([PANDA_READY, [0.3, 0.2, 0.1, 0.4]])
    pin.framesForwardKinematics(arm.model, arm.data, arm.full(q))
    full = arm.data.oMf[arm.model.getFrameId("grasp_frame")].homogeneous
    np.testing.assert_allclose(arm.tcp_pose(q[:7]), full, atol=1e-12)
    # 0.08 m palm + 0.107 m flange in front of panda_link7, along its z
    pin.framesForwardKinematics(arm.model, arm.data, arm.full(q))
    link7 = arm.data.oMf[arm.model.getFrameId("panda_link7")]
    local = link7.actInv(pin.SE3(full))
    np.testing.assert_allclose(local.translation, [0, 0, 0.187], atol=1e-9)


# ---- IK -----------------------------------------------------------------------------------


def test_fk_ik_round_trips(arm):
    rng = np.random.default_rng(7)
    home = np.array(PANDA_READY)
    for _ in range(60):
        q = rng.uniform(arm.lower[:7], arm.upper[:7])
        target = arm.tcp_pose(q).copy()
        result = arm.solve_ik(target, [home], 12)
        assert result.success
        assert np.all(result.q >= arm.lower[:7]) and np.all(result.q <= arm.upper[:7])
        reached = arm.tcp_pose(result.q)
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) <= 1e-3
        angle = np.linalg.norm(pin.log3(reached[:3, :3].T @ target[:3, :3]))
        assert angle <= math.radians(0.5)


def test_ik_from_the_solution_converges_at_once_and_out_of_reach_fails(arm):
    q = np.array(PANDA_READY) + 0.1
    target = arm.tcp_pose(q).copy()
    exact = arm.solve_ik(target, [q])
    assert exact.success and exact.iterations == 0
    far = target.copy()
    far[:3, 3] += [2.0, 0.0, 0.0]
    result = arm.solve_ik(far, [q], 4)
    assert not result.success and result.position_error > 0.9


def test_the_local_jacobian_matches_finite_differences(arm):
    q = np.array(PANDA_READY) + 0.2
    pin.computeJointJacobians(arm.ik_model, arm.ik_data, q)
    pin.updateFramePlacements(arm.ik_model, arm.ik_data)
    jac = pin.getFrameJacobian(arm.ik_model, arm.ik_data, arm.tcp_frame, pin.LOCAL)
    t0 = pin.SE3(arm.tcp_pose(q).copy())
    eps = 1e-6
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = eps
        t1 = pin.SE3(arm.tcp_pose(q + dq).copy())
        np.testing.assert_allclose(pin.log6(t0.actInv(t1)).vector / eps, jac[:, j], atol=1e-5)


# ---- feasibility and trajectories -----------------------------------------------------------


def robot_points(arm: ArmModel, q: np.ndarray) -> dict[str, np.ndarray]:
    """Base-frame points of every robot collision geometry at q: hull vertices, box corners,
    cylinder rims; computed from the geometry itself, not with coal's collision test."""
    model, data = arm.model, arm.model.createData()
    geom = arm.collision_model
    gdata = geom.createData()
    pin.framesForwardKinematics(model, data, arm.full(q))
    pin.updateGeometryPlacements(model, data, geom, gdata)
    out = {}
    for k, g in enumerate(geom.geometryObjects):
        if g.name == "support_slab" or g.name.startswith("object_box"):
            continue
        shape = g.geometry
        if isinstance(shape, coal.Box):
            local = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * shape.halfSide
        elif isinstance(shape, coal.Cylinder):
            ang = np.linspace(0, 2 * np.pi, 32, endpoint=False)
            rim = np.column_stack([shape.radius * np.cos(ang), shape.radius * np.sin(ang)])
            local = np.vstack(
                [np.column_stack([rim, np.full(32, h)]) for h in (-shape.halfLength, shape.halfLength)]
            )
        else:  # the link meshes' convex hulls: their points include every extreme mesh vertex
            local = np.asarray(shape.points())
        m = gdata.oMg[k]
        out[g.name] = local @ m.rotation.T + m.translation
    return out


def check_trajectory(arm: ArmModel, plan, scene: Scene) -> None:
    traj = plan.trajectory
    assert traj.joint_names == arm.joint_names
    assert np.all(np.diff(traj.times) > 0)
    q, v = traj.positions, traj.velocities
    assert np.all(q >= arm.lower - 1e-9) and np.all(q <= arm.upper + 1e-9)
    assert np.all(np.abs(v) <= arm.velocity_limit * (1 + 1e-9))
    fd = np.diff(q, axis=0) / np.diff(traj.times)[:, None]  # what a controller interpolating sees
    assert np.all(np.abs(fd) <= arm.velocity_limit * 1.001)
    np.testing.assert_allclose(q[0, :7], arm.config.home)
    # every link above the support plane (the base stands on it), in the base frame
    base_inv = np.linalg.inv(arm.config.base_transform())
    normal = base_inv[:3, :3] @ scene.plane_normal
    point = base_inv[:3, :3] @ scene.plane_point + base_inv[:3, 3]
    lowest = min(
        float(((pts - point) @ normal).min())
        for k in range(0, len(q), 3)
        for pts in robot_points(arm, q[k]).values()
    )
    assert lowest >= -1e-3


def test_top_ranked_grasp_out_of_reach_selects_the_next_feasible_one(arm):
    scene = box_scene()
    grasps = np.array([to_cloud(FAR_GRASP), to_cloud(TOP_GRASP)])
    plan, rejections = arm.select(grasps, scene)
    assert plan is not None and plan.index == 1
    assert [(i, r) for i, r, _ in rejections] == [(0, "unreachable")]
    check_trajectory(arm, plan, scene)
    traj = plan.trajectory
    base_inv = np.linalg.inv(arm.config.base_transform())
    at_grasp = arm.tcp_pose(traj.positions[traj.waypoints["grasp"], :7])
    target = base_inv @ plan.pose
    assert np.linalg.norm(at_grasp[:3, 3] - target[:3, 3]) <= 1e-3
    assert np.linalg.norm(pin.log3(at_grasp[:3, :3].T @ target[:3, :3])) <= math.radians(0.5)
    lifted = arm.tcp_pose(traj.positions[-1, :7])
    up = base_inv[:3, :3] @ scene.plane_normal
    np.testing.assert_allclose((lifted[:3, 3] - at_grasp[:3, 3]) @ up, arm.config.lift_height, atol=1e-3)
    pre = arm.tcp_pose(traj.positions[traj.waypoints["pregrasp"], :7])
    np.testing.assert_allclose(
        at_grasp[:3, 3] - pre[:3, 3], arm.config.pregrasp_distance * target[:3, 2], atol=1e-3
    )
    # the hand closes at the grasp: the fingers flex only between 'grasp' and 'closed'
    hand = traj.positions[:, 7:]
    assert np.all(hand[: traj.waypoints["grasp"] + 1] == 0)
    assert np.all(hand[traj.waypoints["closed"] :, 1:] > 0.1)


def test_a_pre_grasp_out_of_reach_is_tried_at_shorter_stand_offs(arm, one_standoff):
    # approached sideways at the arm's reach: 0.15 m back along +y is beyond it, 0.06 m is not
    grasp = to_cloud(pose([0.45, -0.36, 0.4], [-1, 0, 0], [0, 0, 1], [0, 1, 0]))
    floor = Scene(CLOUD_T_WORLD[:3, 3], CLOUD_T_WORLD[:3, 2])
    plan, rejections = one_standoff.select(grasp[None], floor)
    assert plan is None and rejections[0][1] == "unreachable" and "pre-grasp" in rejections[0][2]

    np.testing.assert_allclose(arm.planner.standoffs(), [0.15, 0.12, 0.18, 0.09, 0.21, 0.06, 0.24])
    plan, rejections = arm.select(grasp[None], floor)
    assert plan is not None and rejections == []
    traj = plan.trajectory
    at_grasp = arm.tcp_pose(traj.positions[traj.waypoints["grasp"], :7])
    pre = arm.tcp_pose(traj.positions[traj.waypoints["pregrasp"], :7])
    back = at_grasp[:3, 3] - pre[:3, 3]  # along the approach z, by a stand-off tried
    np.testing.assert_allclose(np.cross(back, at_grasp[:3, 2]), 0.0, atol=1e-3)
    assert 0.06 - 1e-3 <= back @ at_grasp[:3, 2] < 0.15 - 1e-3
    check_trajectory(arm, plan, floor)


def test_the_stand_offs_share_one_walk_back_from_the_grasp(arm, monkeypatch):
    """A longer stand-off extends the shorter one's line instead of walking it again, and a
    pose that failed fails every longer line without being solved again (before, each stand-off
    walked its own line from the grasp: the executor's slowest scenes walked it seven times)."""
    from loadshare_ros.core.arm.planner import StraightLine

    solved = []
    solve = arm.ik.solve
    monkeypatch.setattr(arm.ik, "solve", lambda target, *a, **k: solved.append(1) or solve(target, *a, **k))
    base_inv = np.linalg.inv(arm.config.base_transform())

    def line(world_pose: np.ndarray) -> StraightLine:
        t = base_inv @ to_cloud(world_pose)
        q = arm.ik.solve(t, [np.asarray(arm.config.home)], arm.config.ik_seeds).q
        return StraightLine(arm.planner, "pre-grasp", t, -t[:3, 2], q)

    back = line(TOP_GRASP)
    solved.clear()
    short = back.to(0.15)
    assert len(short) == 16 and len(solved) == 15  # every 0.01 m (continuity.path_step)
    long = back.to(0.24)
    assert len(solved) == 24 and len(long) == 25
    np.testing.assert_array_equal(long[:16], short)
    np.testing.assert_array_equal(back.to(0.12), short[:13])
    assert len(solved) == 24
    # sideways at the arm's reach: 0.15 m back is out of reach
    back = line(pose([0.45, -0.36, 0.4], [-1, 0, 0], [0, 0, 1], [0, 1, 0]))
    with pytest.raises(GraspRejected) as failed:
        back.to(0.15)
    solved.clear()
    with pytest.raises(GraspRejected) as again:
        back.to(0.24)
    assert again.value is failed.value and not solved


def test_a_pre_grasp_in_the_object_box_is_tried_farther_out(arm, one_standoff):
    # a grasp from above on a lower part of an object (a crate's end wall): the object's box,
    # wider than the open hand, reaches 0.05 m higher, so the open fingers 0.15 m back are
    # still inside it, farther back they clear it
    c = CLOUD_T_WORLD
    centre, half = BOX_CENTER + [0, 0, 0.025], np.array([0.15, 0.25, 0.125])
    taller = Scene(c[:3, 3], c[:3, 2], (c[:3, :3] @ centre + c[:3, 3])[None], c[:3, :3][None], half[None])
    grasp = to_cloud(TOP_GRASP)[None]
    plan, rejections = one_standoff.select(grasp, taller)
    assert plan is None and rejections[0][1] == "collision" and "object_box_0" in rejections[0][2]

    plan, rejections = arm.select(grasp, taller)
    assert plan is not None and rejections == []
    traj = plan.trajectory
    at_grasp = arm.tcp_pose(traj.positions[traj.waypoints["grasp"], :7])
    pre = arm.tcp_pose(traj.positions[traj.waypoints["pregrasp"], :7])
    assert (at_grasp[:3, 3] - pre[:3, 3]) @ at_grasp[:3, 2] > 0.15 + 1e-3
    check_trajectory(arm, plan, taller)


def test_a_walk_that_flips_from_the_grasp_configuration_is_walked_from_another_branch(arm, monkeypatch):
    # close to the base and approached away from it (an object's near edge in the population's
    # cell): from the first IK solution at the grasp, either way round, the line back to the
    # pre-grasp leaves the solution's branch
    import loadshare_ros.core.arm.planner as planner_module

    grasp = to_cloud(pose([0.30, 0.0, 0.54], [0, 1, 0], [0, 0, 1], [1, 0, 0]))
    floor = Scene(CLOUD_T_WORLD[:3, 3], CLOUD_T_WORLD[:3, 2])
    with monkeypatch.context() as m:
        m.setattr(planner_module, "WALK_BRANCHES", 0)  # the grasp's first branch alone
        plan, rejections = arm.select(grasp[None], floor)
    assert plan is None and rejections[0][1] == "discontinuity" and "pre-grasp" in rejections[0][2]

    arm.planner.forget()  # that outcome was the first branch's alone
    plan, rejections = arm.select(grasp[None], floor)
    assert plan is not None and rejections == []
    base_inv = np.linalg.inv(arm.config.base_transform())
    first = arm.ik.solve(base_inv @ plan.pose, [np.asarray(arm.config.home)], arm.config.ik_seeds - 1)
    assert first.success and np.abs(plan.q_grasp - first.q).max() > planner_module.SAME_BRANCH
    check_trajectory(arm, plan, floor)


def test_a_replan_on_the_same_scene_plans_only_the_new_poses(arm, monkeypatch):
    """A new ranking of the same candidates (the human grasp refined frame by frame) is walked
    from the outcomes of the last: only poses not planned since the scene, the start or the
    parameters changed are planned, and the plan carries its new ranking index."""
    planned = []
    plan_either_way = arm.planner._plan_either_way
    monkeypatch.setattr(
        arm.planner, "_plan_either_way", lambda i, g, s: planned.append(i) or plan_either_way(i, g, s)
    )
    scene = box_scene()
    far, top = to_cloud(FAR_GRASP), to_cloud(TOP_GRASP)
    first, _ = arm.select(np.array([far, top]), scene)
    assert planned == [0, 1] and first is not None and first.index == 1
    again, rejections = arm.select(np.array([top]), scene)
    assert planned == [0, 1] and again.index == 0 and rejections == []
    np.testing.assert_array_equal(again.trajectory.positions, first.trajectory.positions)
    arm.select(np.array([far, top]), scene, start=np.asarray(arm.config.home) + 0.01)
    assert planned == [0, 1, 0, 1], "a new start plans again"
    moved = dataclasses.replace(scene, plane_point=scene.plane_point + 0.01 * scene.plane_normal)
    arm.select(np.array([far, top]), moved)
    assert planned == [0, 1, 0, 1, 0, 1], "a new scene plans again"


def test_the_independent_trajectory_check_can_fail(arm):
    scene = box_scene()
    plan, _ = arm.select(np.array([to_cloud(TOP_GRASP)]), scene)
    check_trajectory(arm, plan, scene)
    c = CLOUD_T_WORLD
    raised = Scene(c[:3, :3] @ [0, 0, 0.3] + c[:3, 3], c[:3, 2])  # a floor 0.3 m higher
    with pytest.raises(AssertionError):
        check_trajectory(arm, plan, raised)


def test_a_grasp_through_the_floor_is_rejected_for_collision(arm):
    plan, rejections = arm.select(np.array([to_cloud(LOW_SIDE_GRASP)]), box_scene())
    assert plan is None
    assert rejections[0][1] == "collision" and "support_slab" in rejections[0][2]
    assert reason_counts(rejections) == {
        "unreachable": 0,
        "joint_limits": 0,
        "collision": 1,
        "discontinuity": 0,
    }


def test_the_coarse_to_fine_check_finds_a_collision_where_the_ordered_one_does(arm):
    """Checked coarse to fine (the motions from home), a path collides exactly when it does
    sample by sample from its start; both name the segment of a colliding sample."""
    from loadshare_ros.core.arm.model import hand_open

    planner = arm.planner
    planner.set_scene(box_scene())
    rng = np.random.default_rng(3)
    lo, hi = planner.robot.lower[:7], planner.robot.upper[:7]
    home = np.concatenate([np.asarray(planner.config.home), hand_open()])
    outcomes = set()
    for _ in range(30):
        via, end = (np.concatenate([rng.uniform(lo, hi), hand_open()]) for _ in range(2))
        segments, names = [np.array([home, via]), np.array([via, end])], ("home", "via", "end")
        ordered = planner._collision(segments, names, hand_touches_object=False)
        coarse = planner._collision(segments, names, hand_touches_object=False, coarse=True)
        assert (ordered is None) == (coarse is None)
        outcomes.add(ordered is None)
        for rejection in (ordered, coarse):
            assert rejection is None or rejection.detail.split(":")[0] in ("home -> via", "via -> end")
    assert outcomes == {True, False}  # free and colliding paths both tried


def test_the_object_box_blocks_the_arm_but_not_the_hand_at_its_grasp(arm):
    scene = box_scene()
    plan, _ = arm.select(np.array([to_cloud(TOP_GRASP)]), scene)
    arm.set_scene(scene)
    q = np.concatenate([plan.q_grasp, plan.hand_closed])
    arm.set_pairs(hand_touches_object=True)
    assert not arm.in_collision(q)
    arm.set_pairs(hand_touches_object=False)
    assert arm.colliding_pair(q)[1] == "object_box_0"  # the closed fingers are inside the box


def test_a_start_beyond_the_joint_limits_is_an_arm_error(arm):
    """A measured configuration far outside the limits (a garbage /joint_states) made the
    collision check's dense path numpy's 'Maximum allowed size exceeded' ValueError."""
    scene, grasps = box_scene(), to_cloud(TOP_GRASP)[None]
    assert arm.select(grasps, scene, start=np.array(ArmConfig().home))[0] is not None
    for start in (np.array(ArmConfig().home) + [1e30, 0, 0, 0, 0, 0, 0], arm.upper[:7] + 1.0):
        with pytest.raises(ArmError, match="joint limits"):
            arm.select(grasps, scene, start=start)


def test_rows_a_driver_marks_invalid_are_dropped_from_the_scene():
    """Rows at 1e30 overflowed the integer cells of the object's footprint (an IndexError)."""
    rng = np.random.default_rng(3)
    points = shell(rng, np.array([0.2, 0.1, 0.15]), 3000) + [0.3, -0.2, 1.5]
    plane = (np.array([0.3, -0.2, 1.5]), np.eye(3))
    expected = scene_of(*plane, points)
    marked = scene_of(*plane, np.vstack([points, [[1e30, 0.0, 1.0], [0.0, 0.0, -1e30]]]))
    np.testing.assert_allclose(marked.box_center, expected.box_center)
    np.testing.assert_allclose(marked.box_half, expected.box_half)


def test_a_new_config_applies_to_the_ik_and_the_planning_at_once(arm):
    # the node swaps in the base pose that /tf_static gives without building a new model
    grasps, right = np.array([to_cloud(TOP_GRASP)]), arm.config
    try:
        arm.config = dataclasses.replace(right, base_pose=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
        assert arm.ik.config is arm.config and arm.planner.config is arm.config
        plan, rejections = arm.select(grasps, box_scene())
        assert plan is None and rejections[0][1] == "unreachable"
    finally:
        arm.config = right
    plan, _ = arm.select(grasps, box_scene())
    assert plan is not None


def test_bad_inputs_raise_arm_errors(arm):
    with pytest.raises(ArmError):
        grasp_transforms(np.array([[np.nan, 0, 0]]), np.array([[0, 0, 0, 1.0]]))
    with pytest.raises(ArmError):
        grasp_transforms(np.zeros((1, 3)), np.zeros((1, 4)))
    bad_plane = Scene(np.array([0, np.nan, 0]), np.array([0, 0, 1.0]))
    with pytest.raises(ArmError):
        arm.select(np.eye(4)[None], bad_plane)
    with pytest.raises(ValueError, match="base_pose"):
        ArmConfig(base_pose=(0, 0, 0, 0, 0, 0, 0))
    with pytest.raises(ValueError, match="home"):
        ArmConfig(home=(0.0,) * 6)


# ---- helpers --------------------------------------------------------------------------------


def shell(rng, half: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) points on the x and y faces of a box of half extents ``half``, standing on z = 0."""
    local = rng.uniform(-1, 1, (n, 3)) * half
    side = rng.integers(0, 2, n)
    local[np.arange(n), side] = np.sign(local[np.arange(n), side]) * half[side]
    local[:, 2] += half[2]
    return local


def polygon_area(vertices: np.ndarray) -> float:
    x, y = vertices.T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_a_round_top_is_its_polygon_not_its_box_corners():
    """The box around a round top has corners the top does not have. An arm reaching for the
    rim collided with them (round tables 119, 154 and 199 of the population)."""
    rng = np.random.default_rng(1)
    radius, n = 0.3, 4000
    angle, r = rng.uniform(0, 2 * np.pi, n), radius * np.sqrt(rng.uniform(0, 1, n))
    top = np.c_[r * np.cos(angle), r * np.sin(angle), rng.uniform(0.68, 0.7, n)]
    pedestal = np.c_[rng.normal(0, 0.02, (800, 2)), rng.uniform(0.0, 0.68, 800)]
    scene = scene_of(np.zeros(3), np.eye(3), np.vstack([top, pedestal]))
    k = int(np.argmax(scene.box_center[:, 2]))
    footprint, half = scene.box_footprint[k], scene.box_half[k]
    assert np.linalg.norm(footprint, axis=1).max() <= 1.03 * radius
    assert polygon_area(footprint) == pytest.approx(np.pi * radius**2, rel=0.03)
    shape, box = prism(footprint, half[2]), coal.Box(*(2 * half))

    def hit(obstacle, u: float, v: float) -> bool:  # a 2 cm ball at (u, v) of the box's frame
        ball = coal.Transform3s(np.eye(3), np.array([u, v, 0.0]))
        request, result = coal.CollisionRequest(), coal.CollisionResult()
        return coal.collide(obstacle, coal.Transform3s(), coal.Sphere(0.02), ball, request, result) > 0

    corner = (0.9 * half[0], 0.9 * half[1])  # in the box, 0.38 m from the centre
    rim = (0.65 * half[0], 0.65 * half[1])  # on the top, 0.28 m from the centre
    assert hit(box, *corner) and not hit(shape, *corner)
    assert hit(box, *rim) and hit(shape, *rim)


def test_a_box_seen_from_a_corner_keeps_its_hidden_corner():
    """Two visible sides and their mirror images through the centre fill the whole rectangle:
    the hidden corner stays an obstacle."""
    rng = np.random.default_rng(2)
    half = np.array([0.2, 0.1, 0.15])
    points = shell(rng, half, 3000)
    seen = points[(points[:, 0] > 0.199) | (points[:, 1] < -0.099)]  # the +x and -y sides
    centers, rotations, halves = object_boxes(seen, np.zeros(3), np.eye(3))
    (footprint,) = box_footprints(seen, centers, rotations, halves)
    assert polygon_area(footprint) == pytest.approx(4 * halves[0, 0] * halves[0, 1], rel=1e-6)
    np.testing.assert_allclose(np.abs(footprint).max(axis=0), halves[0, :2], atol=1e-9)


def test_object_boxes_of_a_rotated_box_on_a_tilted_plane_is_one_box():
    rng = np.random.default_rng(3)
    plane_rot = quat_to_matrix(np.array([0.2, -0.1, 0.3, 0.9]))
    plane_point = np.array([0.3, -0.2, 1.5])
    yaw = np.array([[math.cos(0.5), -math.sin(0.5), 0], [math.sin(0.5), math.cos(0.5), 0], [0, 0, 1]])
    half = np.array([0.2, 0.1, 0.15])
    points = (shell(rng, half, 3000) @ yaw.T) @ plane_rot.T + plane_point
    centers, rotations, halves = object_boxes(points, plane_point, plane_rot)
    assert len(centers) == 1
    np.testing.assert_allclose(np.sort(halves[0]), np.sort(half), atol=3e-3)
    np.testing.assert_allclose(rotations[0][:, 2], plane_rot[:, 2], atol=1e-9)
    np.testing.assert_allclose(centers[0], plane_rot @ [0, 0, half[2]] + plane_point, atol=3e-3)
    assert np.linalg.det(rotations[0]) == pytest.approx(1.0)


def test_object_boxes_of_a_chair_leave_the_room_above_the_seat_free():
    rng = np.random.default_rng(4)
    seat = shell(rng, np.array([0.2, 0.2, 0.225]), 4000)  # legs and seat: 0.45 m high
    back = shell(rng, np.array([0.2, 0.015, 0.19]), 2000) + [0.0, 0.185, 0.45]  # backrest on top
    centers, rotations, halves = object_boxes(np.vstack([seat, back]), np.zeros(3), np.eye(3))
    assert len(centers) == 2
    low, high = np.argsort(centers[:, 2])
    np.testing.assert_allclose(centers[low, 2] - halves[low, 2], 0.0, atol=1e-9)  # on the floor
    np.testing.assert_allclose(centers[low, 2] + halves[low, 2], centers[high, 2] - halves[high, 2])
    np.testing.assert_allclose(centers[high, 2] + halves[high, 2], 0.83, atol=2e-3)
    # the upper box is the backrest only: 3 cm thick, at the seat's back edge
    assert min(halves[high, :2]) == pytest.approx(0.015, abs=2e-3)
    above_seat = np.array([0.0, 0.0, 0.6])
    local = rotations[high].T @ (above_seat - centers[high])
    assert np.any(np.abs(local) > halves[high])


def test_wrench_in_grasp_frame_rotates_and_moves_the_torque():
    grasp = pose([1.0, 0.0, 0.0], [0, 1, 0], [0, 0, 1], [1, 0, 0])
    force, torque = np.array([0.0, 0.0, 10.0]), np.array([0.0, 0.0, 0.0])
    f, tau = wrench_in_grasp_frame(force, torque, np.zeros(3), grasp)
    np.testing.assert_allclose(f, [0.0, 10.0, 0.0])
    # the same force applied at the origin is, about the grasp point, tau = (0 - p) x f
    np.testing.assert_allclose(grasp[:3, :3] @ tau, np.cross(-grasp[:3, 3], force))


def test_trajectory_timing_reaches_every_waypoint_at_the_velocity_bound(arm):
    a = np.concatenate([PANDA_READY, np.zeros(4)])
    b = a.copy()
    b[0] += 1.5  # joint 1 dominates: 1.5 rad at 0.5 x 2.175 rad/s
    c = b.copy()
    c[8:] = 0.8  # then the fingers close
    polyline = np.array([b, b, c])  # a repeated point must not break the timing
    traj = arm.trajectory([np.array([a, b]), polyline], ("home", "b", "c"))
    np.testing.assert_allclose(traj.positions[traj.waypoints["b"]], b, atol=1e-12)
    np.testing.assert_allclose(traj.positions[-1], c, atol=1e-12)
    assert np.all(np.isfinite(traj.velocities))
    np.testing.assert_allclose(traj.velocities[[0, traj.waypoints["b"], -1]], 0.0, atol=1e-12)
    v_max = arm.config.velocity_scale * arm.velocity_limit
    first = traj.velocities[: traj.waypoints["b"] + 1, 0]
    assert first.max() == pytest.approx(v_max[0], rel=0.02)  # velocity-limited, not slower
    assert np.all(np.abs(traj.velocities) <= v_max * (1 + 1e-9))
    assert traj.times[traj.waypoints["b"]] == pytest.approx(1.875 * 1.5 / v_max[0], abs=0.05)


def test_the_hand_closes_to_the_object_width_between_the_fingers(arm):
    c = CLOUD_T_WORLD
    top = BOX_CENTER[2] + BOX_HALF[2]
    expected = {}
    # a ridge 0.16 m wide along the closing direction (world y) on top of the box, and the box alone
    rng = np.random.default_rng(5)
    ridge = np.column_stack([rng.uniform(0.5, 0.6, 400), np.linspace(-0.08, 0.08, 400), np.full(400, top)])
    for name, points, width in (("ridge", ridge, 0.16), ("box only", None, 2 * BOX_HALF[1])):
        scene = dataclasses.replace(
            box_scene(), points=None if points is None else points @ c[:3, :3].T + c[:3, 3]
        )
        plan, _ = arm.select(np.array([to_cloud(TOP_GRASP)]), scene)
        # a straight finger's tip (0.126 m) meets the side when it has moved in by the gap
        gap = 0.18 - width / 2
        expected[name] = math.asin(gap / 0.126)
        np.testing.assert_allclose(plan.hand_closed[1:], expected[name], atol=1e-3)
        assert plan.hand_closed[0] == 0.0  # spread: fingers 1 and 2 stay opposite finger 3
    assert expected["ridge"] > expected["box only"]


def test_object_boxes_of_a_table_leave_the_room_between_its_legs_free():
    rng = np.random.default_rng(5)
    top = shell(rng, np.array([0.45, 0.3, 0.0125]), 4000) + [0.0, 0.0, 0.475]
    legs = [
        shell(rng, np.array([0.025, 0.025, 0.2375]), 500) + [sx * 0.38, sy * 0.24, 0.0]
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    centers, rotations, halves = object_boxes(np.vstack([top, *legs]), np.zeros(3), np.eye(3))
    assert 5 <= len(centers) <= MAX_OBJECT_BOXES
    under_top = np.array([0.0, 0.0, 0.25])  # between the legs
    inside = [np.all(np.abs(r.T @ (under_top - c)) <= h) for c, r, h in zip(centers, rotations, halves)]
    assert not any(inside)
    for sx in (-1, 1):  # every leg is covered
        leg = np.array([sx * 0.38, 0.24, 0.2])
        assert any(np.all(np.abs(r.T @ (leg - c)) <= h + 1e-9) for c, r, h in zip(centers, rotations, halves))


def test_object_boxes_of_many_posts_stay_within_the_box_budget():
    rng = np.random.default_rng(6)
    posts = [
        shell(rng, np.array([0.01, 0.01, 0.2]), 100) + [0.1 * i, 0.1 * j, 0.0]
        for i in range(6)
        for j in range(6)
    ]
    centers, _, halves = object_boxes(np.vstack(posts), np.zeros(3), np.eye(3))
    assert len(centers) <= MAX_OBJECT_BOXES
    assert np.all(halves[:, 2] > 0.1)
