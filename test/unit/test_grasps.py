"""EGA5 grasps on the simulated box, tables and chair, checked against the scenes' ground truth
(the true solids and floor, not the planner's own cloud-based check), and on bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_faces import sim_object, support

from loadshare_ros.core.frames import quat_to_matrix
from loadshare_ros.core.grasps import GraspError, PrePlannerConfig, plan_grasps
from loadshare_ros.core.hand_sweep import hand_boxes
from loadshare_ros.sim.sequence import KINECT

CONFIG = PrePlannerConfig()
SCENES = ["box", "table_pose1", "table_pose2", "chair"]
TOL = 0.003  # [m] surface contact and sensor-noise allowance of the ground-truth checks


def plan(name: str, config: PrePlannerConfig = CONFIG, human=None):
    scene, target, rot, origin = sim_object(name)
    return plan_grasps(target.points, support(target), config, human), scene, rot, origin


def box_sdf(part, p_world: np.ndarray) -> np.ndarray:
    """Signed distance [m] of (N, 3) world points to a box part (negative inside)."""
    q = np.abs((p_world - part.center) @ part.pose[:3, :3]) - np.asarray(part.size) / 2
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def surface_samples(part, step: float = 0.005) -> np.ndarray:
    """(M, 3) world points on a box part's six faces, every ``step``."""
    half = np.asarray(part.size) / 2
    out = []
    for axis in range(3):
        a, b = [k for k in range(3) if k != axis]
        ua = np.linspace(-half[a], half[a], max(int(2 * half[a] / step), 1) + 1)
        ub = np.linspace(-half[b], half[b], max(int(2 * half[b] / step), 1) + 1)
        ga, gb = np.meshgrid(ua, ub, indexing="ij")
        for sign in (-1, 1):
            local = np.zeros((ga.size, 3))
            local[:, a], local[:, b], local[:, axis] = ga.ravel(), gb.ravel(), sign * half[axis]
            out.append(local)
    return np.vstack(out) @ part.pose[:3, :3].T + part.center


def check_against_truth(result, scene, rot, origin, config=CONFIG):
    """Every candidate on the true surface, the swept hand above the floor and clear of the solids."""
    assert len(result) > 0
    pos_w = result.positions @ rot.T + origin
    sdf = np.min([box_sdf(p, pos_w) for p in scene.parts], axis=0)
    assert np.all(np.abs(sdf) < 0.01), f"candidates off the true surface by {np.abs(sdf).max():.4f} m"
    assert np.all(pos_w[:, 2] > 0.0)
    surface = np.vstack([surface_samples(p) for p in scene.parts])
    for k in range(len(result)):
        r_w = rot @ result.rotations[k]
        boxes = hand_boxes(config, result.opening[k], swept=config.approach_clearance)
        corners = np.array(
            [[b[i, 0], b[j, 1], b[m, 2]] for b in boxes for i in (0, 1) for j in (0, 1) for m in (0, 1)]
        )
        assert (corners @ r_w.T + pos_w[k])[:, 2].min() > 0.0, f"candidate {k} reaches into the floor"
        local = (surface - pos_w[k]) @ r_w
        # The palm rests on the face: the true surface may rise into it by the face's flatness
        # band (face.plane_distance, e.g. a fitted plane across a rounded or bevelled edge).
        boxes[0, 1, 2] = -config.face_plane_distance
        for lo, hi in boxes:
            inside = np.all((local > lo + TOL) & (local < hi - TOL), axis=1)
            assert not np.any(inside), f"candidate {k}: the hand hits the object at {surface[inside][0]}"


@pytest.mark.parametrize("name", SCENES)
def test_candidates_against_ground_truth(name):
    result, scene, rot, origin = plan(name)
    check_against_truth(result, scene, rot, origin)


def test_pose_convention():
    result, *_ = plan("box")
    assert len(result) > 0
    for k in range(len(result)):
        r = result.rotations[k]
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
        assert np.linalg.det(r) > 0.999
        face = result.faces[result.face[k]]
        np.testing.assert_allclose(r[:, 2], -face.normal, atol=1e-9)  # z: into the object
        assert min(abs(np.dot(r[:, 1], face.axes[0])), abs(np.dot(r[:, 1], face.axes[1]))) < 1e-9
        np.testing.assert_allclose(r[:, 0], np.cross(r[:, 1], r[:, 2]), atol=1e-9)
        np.testing.assert_allclose(quat_to_matrix(result.quats[k]), r, atol=1e-9)
        # y closes across a side that fits the opening, x runs along the other side
        width = abs(face.lengths @ np.abs(face.axes @ r[:, 1]))
        assert width + 2 * CONFIG.gripper_clearance <= CONFIG.gripper_max_opening + 1e-9
        np.testing.assert_allclose(result.opening[k], width + 2 * CONFIG.gripper_clearance, atol=1e-9)


def test_box_candidates_only_where_the_hand_fits():
    """The 0.40 x 0.30 x 0.20 m box: closing across the 0.30 m side on the top and on the short
    side; never across 0.40 m, never across the 0.20 m height (a finger would go under the box)."""
    result, scene, rot, origin = plan("box")
    ups = np.array([(rot @ result.faces[f].normal)[2] for f in result.face])
    closing_w = result.rotations[:, :, 1] @ rot.T
    assert np.any(ups > 0.99) and np.any(np.abs(ups) < 0.1)
    assert np.all(np.abs(closing_w[:, 2]) < 0.1), "no candidate closes vertically"
    box_x = scene.parts[0].pose[:3, 0]  # the 0.40 m axis
    assert np.all(np.abs(closing_w @ box_x) < 0.1), "no candidate closes across 0.40 m"
    assert result.rejected_sides["too_wide"] >= 2
    assert result.rejected_candidates["support_collision"] > 0


@pytest.mark.parametrize("name", ["table_pose1", "table_pose2"])
def test_table_candidates_on_the_top_edges(name):
    result, scene, rot, origin = plan(name)
    pos_w = result.positions @ rot.T + origin
    approach_w = result.rotations[:, :, 2] @ rot.T
    on_edge = np.abs(pos_w[:, 2] - 0.4875) < 0.01
    on_leg = np.min([np.abs(box_sdf(part, pos_w)) for part in scene.parts[1:]], axis=0) < 0.01
    assert on_edge.sum() >= 10, "candidates on the top's 2.5 cm edge"
    assert np.all(on_edge | on_leg), "every other candidate on a leg"
    assert np.all(np.abs(approach_w[:, 2]) < 0.1), "approaching the edge or leg horizontally"
    # closing across the top's thickness or a leg (each finger at most max_clearance from it)
    assert np.all(result.opening < 0.07 + 2 * CONFIG.gripper_max_clearance)


def test_a_tables_hidden_edge_gets_candidates_as_thick_as_its_visible_ones():
    """The camera sees the top's near edges; the edge facing away holds no points. It is as thick
    as the others, so it gets candidates there (the arm may stand on that side), on the true
    surface (check_against_truth covers every candidate)."""
    result, scene, rot, origin = plan("table_pose1")
    pos_w = result.positions @ rot.T + origin
    approach_w = result.rotations[:, :, 2] @ rot.T
    cam = scene.world_T_camera[:3, 3]
    top = scene.parts[0]
    outward = -approach_w
    facing_away = np.einsum("ij,ij->i", outward, cam - pos_w) < 0
    on_edge = np.abs(box_sdf(top, pos_w)) < 0.01
    assert np.count_nonzero(facing_away & on_edge & (np.abs(approach_w[:, 2]) < 0.1)) >= 5


def test_chair_candidates_on_seat_edges_and_backrest():
    result, scene, rot, origin = plan("chair")
    pos_w = result.positions @ rot.T + origin
    seat, back = scene.parts[0], scene.parts[1]
    on_seat_edge = (np.abs(box_sdf(seat, pos_w)) < 0.01) & (np.abs(pos_w[:, 2] - 0.435) < 0.01)
    on_back = np.abs(box_sdf(back, pos_w)) < 0.01
    assert on_seat_edge.sum() >= 5 and on_back.sum() >= 5


def test_human_grasp_sphere_is_kept_clear():
    scene, target, rot, origin = sim_object("box")
    human = rot.T @ (scene.grasp_point - origin)
    free, *_ = plan("box")
    result, *_ = plan("box", human=human)
    assert result.rejected_candidates["human_collision"] > 0
    assert 0 < len(result) < len(free)
    for k in range(len(result)):
        h = (human - result.positions[k]) @ result.rotations[k]
        boxes = hand_boxes(CONFIG, result.opening[k], CONFIG.approach_clearance)
        gap = min(np.linalg.norm(h - np.clip(h, lo, hi)) for lo, hi in boxes)
        assert gap >= CONFIG.human_radius - 1e-9


def test_hand_boxes_open_around_the_face():
    boxes = hand_boxes(CONFIG, 0.2 + 2 * CONFIG.gripper_clearance, swept=0.1)
    inner = 0.1 + CONFIG.gripper_clearance
    assert np.all(boxes[1:3, 0, 1] >= inner - 1e-12) and boxes[3, 1, 1] <= -inner + 1e-12
    np.testing.assert_allclose(boxes[:, 0, 2], -CONFIG.gripper_palm_depth - 0.1)
    np.testing.assert_allclose(boxes[1:, 1, 2], CONFIG.gripper_finger_depth)


def test_config_validation():
    with pytest.raises(ValueError, match="gripper.max_opening"):
        PrePlannerConfig(gripper_max_opening=5.0)
    with pytest.raises(ValueError, match="finger_spread"):
        PrePlannerConfig(gripper_finger_spread=0.2)
    with pytest.raises(ValueError, match="twice"):
        PrePlannerConfig(gripper_max_opening=0.02, gripper_clearance=0.01)


# ---- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [0, 5])
def test_empty_or_tiny_cloud_raises(n):
    with pytest.raises(GraspError) as info:
        points = np.column_stack([np.arange(n), np.zeros(n), np.ones(n)]).astype(np.float32)  # distinct
        plan_grasps(points, (np.zeros(3), np.array([0.0, -1.0, 0.0])), CONFIG)
    assert info.value.n_points == n and "too few points" in str(info.value)


def test_missing_or_bad_support_plane_raises():
    _, target, *_ = sim_object("box")
    with pytest.raises(GraspError, match="no support plane"):
        plan_grasps(target.points, None, CONFIG)
    with pytest.raises(GraspError, match="zero normal"):
        plan_grasps(target.points, (target.foot, np.zeros(3)), CONFIG)


def test_sphere_gives_no_candidates():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(20000, 3))
    pts = 0.12 * d / np.linalg.norm(d, axis=1, keepdims=True) + [0.0, 0.0, 1.2]
    pts = pts[pts[:, 2] < 1.2][:5000] + rng.normal(0, KINECT.sigma(1.2), (5000, 3))
    floor = (np.array([0.0, 0.13, 1.2]), np.array([0.0, -1.0, 0.0]))  # the sphere sits on it
    result = plan_grasps(pts.astype(np.float32), floor, CONFIG)
    assert len(result) == 0 and result.faces == ()
    assert result.rejected_faces["curved"] > 0


def test_faces_larger_than_any_opening_give_no_candidates():
    small_hand = dataclasses.replace(CONFIG, gripper_max_opening=0.12)
    result, *_ = plan("box", small_hand)
    assert len(result) == 0 and len(result.faces) == 3
    assert result.rejected_sides["too_wide"] == 6


def test_collision_check_equals_a_per_candidate_check():
    """The vectorised check (interval searches along x shared by all candidates of a side) gives
    the same first failing reason as testing every candidate's boxes against every point."""
    from loadshare_ros.core.hand_sweep import HUMAN, OBJECT, SUPPORT, collisions

    rng = np.random.default_rng(4)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    centre = np.array([0.1, -0.05, 1.2])
    offsets = (np.arange(15) - 7) * 0.03
    width, margin = 0.06, 0.004
    s_normal = rot @ np.array([0.3, 0.0, -1.0]) / np.hypot(0.3, 1.0)  # tilted: some candidates too low
    s_point = centre - 0.09 * s_normal
    human = centre + rot @ np.array([0.26, 0.0, -0.1])
    obstacles = rng.uniform([-0.4, -0.12, -0.25], [0.4, 0.12, 0.06], size=(12, 3))
    # probes of the margins: beside the -y finger of candidate 9 within the margin (a hit), and
    # on candidate 4's palm within the face band (not a hit: the palm rests on the face)
    inner = width / 2 + CONFIG.gripper_clearance
    obstacles[0] = [offsets[9] + CONFIG.gripper_finger_width / 2 + margin / 2, -inner - 0.01, 0.0]
    obstacles[1] = [offsets[4], 0.0, -CONFIG.face_plane_distance + margin / 2]
    opening = width + 2 * CONFIG.gripper_clearance
    contact = CONFIG.face_plane_distance
    reason = collisions(
        rot, centre, offsets, opening, obstacles.T, s_point, s_normal, human, CONFIG, margin, contact
    )

    boxes = hand_boxes(CONFIG, opening, swept=CONFIG.approach_clearance)
    boxes[0, 1, 2] = -contact
    grown = boxes + np.array([[-margin], [margin]])[None]
    grown[0, 1, 2] = boxes[0, 1, 2]
    expected = []
    for off in offsets:
        shift = np.array([off, 0.0, 0.0])
        corners = (
            np.array(
                [[b[i, 0], b[j, 1], b[k, 2]] for b in boxes for i in (0, 1) for j in (0, 1) for k in (0, 1)]
            )
            + shift
        )
        h = rot.T @ (human - centre) - shift
        local = obstacles - shift
        if ((centre + corners @ rot.T - s_point) @ s_normal).min() < CONFIG.support_margin:
            expected.append(SUPPORT)
        elif min(np.linalg.norm(h - np.clip(h, lo, hi)) for lo, hi in boxes) < CONFIG.human_radius:
            expected.append(HUMAN)
        elif any(np.any(np.all((local > lo) & (local < hi), axis=1)) for lo, hi in grown):
            expected.append(OBJECT)
        else:
            expected.append(0)
    np.testing.assert_array_equal(reason, expected)
    assert set(expected) == {0, SUPPORT, HUMAN, OBJECT}, expected  # every branch exercised


def test_a_candidate_where_the_face_has_no_points_closes_on_nothing():
    """A rectangle fitted to a face seen in part reaches past the object: the candidates with
    no point of the face under the palm's centre are rejected (``no_surface``), however free
    the hand is there; the others are planned as before. On an edge (its points are the rows
    along its borders), a finger-wide strip across it counts."""
    from loadshare_ros.core.faces import Face
    from loadshare_ros.core.hand_sweep import NO_SURFACE, side_candidates

    face = Face(
        centre=np.array([0.0, 0.0, 1.0]),
        normal=np.array([0.0, 0.0, -1.0]),
        axes=np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
        lengths=np.array([0.40, 0.03]),
        fill=1.0,
        reach=0.0,
        indices=np.arange(300),
    )
    rng = np.random.default_rng(0)
    seen = rng.uniform([-0.20, -0.015, 0.0], [0.05, 0.015, 0.0], size=(300, 3)).T  # to 5 cm past the middle
    support = (np.array([0.0, 0.5, 1.0]), np.array([0.0, -1.0, 0.0]))  # far below: never in the way
    empty = np.zeros((3, 0))
    rot, positions, opening, first = side_candidates(face, 1, seen, empty, *support, None, CONFIG, 0.004)
    along = (positions - face.centre) @ face.axes[0]
    bare = along - CONFIG.gripper_finger_width / 2 > 0.05
    assert bare.any() and (~bare).any()
    assert np.all(first[bare] == NO_SURFACE) and np.all(opening[bare] == 0)
    assert np.all(first[~bare] == 0) and np.all(opening[~bare] > 0)
    whole = rng.uniform([-0.20, -0.015, 0.0], [0.20, 0.015, 0.0], size=(600, 3)).T
    *_, opening_whole, first_whole = side_candidates(face, 1, whole, empty, *support, None, CONFIG, 0.004)
    assert np.all(first_whole == 0) and np.all(opening_whole > 0)
    # a wall 20 cm wide with a handle's hole in its middle, the far wall seen through it: across
    # a wide face, the points on its plane under the palm's centre count, not the strip's
    wall = dataclasses.replace(face, lengths=np.array([0.40, 0.20]))
    around = rng.uniform([-0.20, -0.10, 0.0], [0.20, 0.10, 0.0], size=(8000, 3)).T
    around = around[:, (np.abs(around[0]) > 0.04) | (np.abs(around[1]) > 0.05)]
    far = rng.uniform([-0.04, -0.05, -0.30], [0.04, 0.05, -0.30], size=(200, 3)).T
    around = np.hstack([around, far])
    _, positions, opening, first = side_candidates(wall, 1, around, empty, *support, None, CONFIG, 0.004)
    hole = np.abs((positions - wall.centre) @ wall.axes[0]) + CONFIG.gripper_finger_width / 2 < 0.04
    assert hole.any() and (~hole).any()
    assert np.all(first[hole] == NO_SURFACE) and np.all(first[~hole] == 0)


def population_plan(seed: int, kind: str):
    """(draw, scene, Kinect model, configs, target, plan) of population scene ``seed`` with
    static noise: the first frame's target and its candidates, the scene's own cell."""
    from loadshare_ros.core.target import extract_target
    from loadshare_ros.sim import population
    from loadshare_ros.sim.cell import cell_params
    from loadshare_ros.sim.offline import load_configs
    from loadshare_ros.sim.sequence import simulate

    draw = population.draw(seed, 1.0)
    scene = population.build(draw)
    assert draw.kind == kind
    configs = load_configs(cell_params(scene), executor=False)
    model = dataclasses.replace(KINECT, noise_persistence=1.0)
    frame = next(simulate(scene, model, seed, range(1)))
    target = extract_target(frame.xyz, configs.cloud_filter)
    return (
        draw,
        scene,
        model,
        configs,
        target,
        plan_grasps(target.points, support(target), configs.preplanner),
    )


@pytest.mark.parametrize("seed", [15, 18])  # a crate 1.0 m and 2.4 m from the camera
def test_a_crate_is_grasped_on_its_walls_rims(seed):
    """A crate's 12 mm wall: the rim's thickness is read from the points attached to the wall's
    face (not the far wall seen across the open crate), and where the wall's noisy face meets
    the closed-in finger the hand opens wider (``gripper.max_clearance``)."""
    from loadshare_ros.sim.offline import surface_distance
    from loadshare_ros.sim.sequence import ground_truth

    draw, scene, model, configs, target, result = population_plan(seed, "crate")
    rot = scene.world_T_camera[:3, :3]
    approach_w = result.rotations[:, :, 2] @ rot.T
    from_above = approach_w[:, 2] < -0.99
    off = surface_distance(ground_truth(scene, model, seed), result.positions[from_above])
    assert np.count_nonzero(off < 0.01) >= 5, "candidates on the rims, approached from above"
    # A short wall's rim reads up to 2 cm high: its face's rectangle takes in the ends of the
    # taller long walls flush with it (docs: limitations).
    assert np.all(off < 0.02)
    assert np.all(result.opening[from_above] < draw.thickness + 2 * CONFIG.gripper_max_clearance + 0.02)
    narrow = plan_grasps(
        target.points,
        support(target),
        dataclasses.replace(configs.preplanner, gripper_max_clearance=CONFIG.gripper_clearance),
    )
    assert len(narrow) < len(result), "the wider openings add candidates"


@pytest.mark.parametrize(
    ("seed", "kind"), [(61, "round_table"), (95, "bench")]
)  # 2.4 and 1.8 m from the camera
def test_a_tops_hidden_edges_lie_at_its_own_border(seed, kind):
    """The edges on a top's hidden side are read from the mirror images of its seen side, but
    lie where the top's own points end: the mirror plane sits where the depth noise pushes the
    near sides. Before, 12 of the round table's candidates and 7 of the bench's sat 1.0-1.2 cm
    off the object. An edge lies at its own last row of points, which on the far side of a top
    seen at a slant can stop a row short of the rim (rows a depth step apart along the top):
    one of the round table's chords sits 1.2 cm inside it."""
    from loadshare_ros.sim.offline import surface_distance
    from loadshare_ros.sim.sequence import ground_truth

    _, scene, model, _, target, result = population_plan(seed, kind)
    n = len(target.points)
    hidden = [i for i, f in enumerate(result.faces) if np.mean(f.indices >= n) > 0.5]
    on_hidden = np.isin(result.face, hidden)
    assert np.count_nonzero(on_hidden) >= 10, "candidates on the hidden side's edges"
    off = surface_distance(ground_truth(scene, model, seed), result.positions)
    assert np.median(off[on_hidden]) < 0.005, np.round(np.sort(off[on_hidden]), 3)
    assert np.all(off < 0.015), np.round(off[off >= 0.01], 3)


@pytest.mark.parametrize(("seed", "kind"), [(93, "crate"), (82, "chair")])
def test_no_candidate_closes_on_nothing_past_a_face_seen_in_part(seed, kind):
    """Faces seen in part whose rectangles reached past the object (a crate's rim over its
    handle hole, a chair's edge past its seat): 2 of the crate's 10 candidates sat 3.8 and
    6.3 cm off, and 14 of the chair's 97 up to 5.2 cm off, until the ``no_surface`` check
    rejected them. Since upright faces have upright sides (``faces._upright_axes``) these
    rectangles stay on the object and the check rejects none here; it is tested on a face of
    its own (``test_a_candidate_where_the_face_has_no_points_closes_on_nothing``)."""
    from loadshare_ros.sim.offline import surface_distance
    from loadshare_ros.sim.sequence import ground_truth

    _, scene, model, _, _, result = population_plan(seed, kind)
    assert len(result) >= 5
    off = surface_distance(ground_truth(scene, model, seed), result.positions)
    assert np.all(off < 0.01), np.round(off, 3)


@pytest.mark.parametrize(
    ("seed", "kind"), [(62, "bench"), (96, "chair"), (116, "table")]
)  # 1.9, 2.3 and 2.4 m from the camera
def test_a_thin_edge_lies_on_its_own_points(seed, kind):
    """A seat's or a top's edge lies where the points behind its border are, not on the border
    of the top's rectangle, which spans the noisiest extreme points: before, its grasps sat
    1.1-1.7 cm (median) out from the true side, half of them more than 1 cm."""
    from loadshare_ros.sim.offline import surface_distance
    from loadshare_ros.sim.sequence import ground_truth

    _, scene, model, _, _, result = population_plan(seed, kind)
    edge = np.array([result.faces[f].lengths[1] < 0.05 for f in result.face])
    assert np.count_nonzero(edge) >= 30
    off = surface_distance(ground_truth(scene, model, seed), result.positions[edge])
    assert np.median(off) < 0.008 and off.max() < 0.02, (np.median(off), off.max())


UP = np.array([0.0, 0.0, 1.0])


def flat_face(lengths, n: int):
    """The face z = 0, facing +z (up), centred on the origin along x and y, of the first n points."""
    from loadshare_ros.core.faces import Face

    return Face(np.zeros(3), UP, np.eye(3)[:2], np.array(lengths, dtype=float), 1.0, 0.003, np.arange(n))


def test_a_top_seen_from_above_gets_edges_on_the_borders_it_hides():
    """A top's far edge is hidden from a camera above it: only its points reach the border. With
    face.hidden_edges (the default) it gets an edge as thick as the one seen (round table 56:
    every candidate out of the arm's reach before); a wall's hidden border does not, nor any
    without it."""
    from loadshare_ros.core.edge_faces import edge_faces

    rng = np.random.default_rng(4)
    top = np.column_stack([rng.uniform(-0.3, 0.3, 6000), rng.uniform(-0.2, 0.2, 6000), np.zeros(6000)])
    side = np.column_stack([rng.uniform(-0.3, 0.3, 600), np.full(600, -0.2), -rng.uniform(0, 0.025, 600)])
    pts = np.vstack([top, side]).T  # the -y side seen, 2.5 cm thick
    face = flat_face([0.6, 0.4], 6000)
    loc = face.local_rows(pts)
    assert CONFIG.face_hidden_edges
    edges = edge_faces(face, loc, [], 0.04, CONFIG, UP)
    outward = sorted(tuple(np.round(e.normal, 3)) for e in edges)
    assert outward == [(-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)]
    for e in edges:
        assert e.lengths.min() == pytest.approx(0.025, abs=0.004)
        assert abs(e.centre[2] + e.lengths.min() / 2) < 0.002  # half its thickness under the top
    seen = [(0.0, -1.0, 0.0)]
    wall = edge_faces(face, loc, [], 0.04, CONFIG, np.array([1.0, 0.0, 0.0]))
    assert [tuple(np.round(e.normal, 3)) for e in wall] == seen
    seen_only = dataclasses.replace(CONFIG, face_hidden_edges=False)
    assert [tuple(np.round(e.normal, 3)) for e in edge_faces(face, loc, [], 0.04, seen_only, UP)] == seen


def test_an_edge_follows_its_own_points_where_the_top_is_set_askew():
    """The calipers set a long top's rectangle up to a degree off its sides (bench 388: 0.9 deg,
    its seat's edges 1.0-1.4 cm off at the ends). The edge read along a border turns to the line
    of its own points behind it; where they show no turn, it keeps the border's direction."""
    from loadshare_ros.core.edge_faces import edge_faces

    rng = np.random.default_rng(5)
    turn = np.radians(1.0)
    c, s = np.cos(turn), np.sin(turn)
    askew = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # the true top, turned 1 deg
    top = np.column_stack([rng.uniform(-0.7, 0.7, 20000), rng.uniform(-0.2, 0.2, 20000), np.zeros(20000)])
    side = np.column_stack([rng.uniform(-0.7, 0.7, 2000), np.full(2000, -0.2), -rng.uniform(0, 0.025, 2000)])
    side[:, 1] += rng.normal(0.0, 0.003, 2000)  # the depth noise across the side
    pts = (np.vstack([top, side]) @ askew.T).T
    face = flat_face([1.4, 0.4], 20000)  # the rectangle as the calipers set it: along x and y
    edges = edge_faces(face, face.local_rows(pts), [], 0.04, CONFIG, UP)
    (edge,) = [e for e in edges if e.normal[1] < -0.9]
    true_normal = askew @ [0.0, -1.0, 0.0]
    assert np.degrees(np.arccos(edge.normal @ true_normal)) < 0.2
    outer = edge.centre + UP * edge.lengths.min() / 2  # the side's line at the top's level
    for end in (-0.7, 0.7):
        point = outer + end * edge.axes[np.argmax(edge.lengths)]
        assert abs((point - askew @ [0.0, -0.2, 0.0]) @ true_normal) < 0.003, end  # on the true side

    pts = np.vstack([top, side]).T  # the same points unturned: the border's own direction
    edges = edge_faces(face, face.local_rows(pts), [], 0.04, CONFIG, UP)
    (edge,) = [e for e in edges if e.normal[1] < -0.9]
    np.testing.assert_array_equal(edge.normal, [0.0, -1.0, 0.0])


def test_a_round_border_is_told_from_a_rectangle():
    from loadshare_ros.core.edge_faces import round_border

    rng = np.random.default_rng(0)
    uv = rng.uniform(-0.5, 0.5, (20000, 2))

    def border(keep):
        loc = np.vstack([uv[keep].T, rng.normal(0.0, 0.002, np.count_nonzero(keep))])
        return round_border(loc, 0.01)

    r = np.hypot(uv[:, 0] - 0.05, uv[:, 1])
    centre, radius = border(r <= 0.35)
    np.testing.assert_allclose(centre, [0.05, 0.0], atol=0.01)
    assert abs(radius - 0.35) < 0.01
    # a chord cut off (the view's edge, a nearer part) leaves the circle
    centre, radius = border((r <= 0.35) & (uv[:, 1] < 0.25))
    assert abs(radius - 0.35) < 0.01
    assert border((np.abs(uv[:, 0]) <= 0.3) & (np.abs(uv[:, 1]) <= 0.3)) is None  # a square
    assert border((np.abs(uv[:, 0]) <= 0.4) & (np.abs(uv[:, 1]) <= 0.2)) is None


@pytest.mark.parametrize("seed", [21, 172])  # round tables 2.0 and 2.3 m away, legs and a pedestal
def test_a_round_table_is_grasped_on_its_rim(seed):
    """The rim has no straight side: its grasps lie on chords tangent to it, approached towards
    the top's centre and closing across its thickness."""
    from loadshare_ros.sim.offline import surface_distance
    from loadshare_ros.sim.sequence import ground_truth

    draw, scene, model, _, _, result = population_plan(seed, "round_table")
    rot, origin = scene.world_T_camera[:3, :3], scene.world_T_camera[:3, 3]
    pos_w = result.positions @ rot.T + origin
    approach_w = result.rotations[:, :, 2] @ rot.T
    closing_w = result.rotations[:, :, 1] @ rot.T
    on_rim = np.abs(pos_w[:, 2] - (draw.height - draw.thickness / 2)) < 0.01
    assert np.count_nonzero(on_rim) >= 10, "candidates along the rim"
    assert np.all(np.abs(closing_w[on_rim, 2]) > 0.95), "closing across the top's thickness"
    inward = -pos_w[on_rim, :2] / np.linalg.norm(pos_w[on_rim, :2], axis=1, keepdims=True)
    assert np.all(np.sum(approach_w[on_rim, :2] * inward, axis=1) > np.cos(np.radians(10)))
    radius = np.linalg.norm(pos_w[on_rim, :2], axis=1)
    np.testing.assert_allclose(radius, draw.length / 2, atol=0.01)
    off = surface_distance(ground_truth(scene, model, seed), result.positions[on_rim])
    assert np.all(off < 0.01)


def test_attached_depth_stops_at_the_first_gap_and_skips_detached_slots():
    from loadshare_ros.core.edge_faces import _attached_depth

    slot = np.array([0, 0, 0, 0, 1, 1, 3])
    depth = np.array([0.006, 0.012, 0.30, 0.31, 0.25, 0.26, 0.004])
    # slot 0: the rim (6-12 mm), then the far wall across a gap; slot 1 starts beyond the gap
    # (nothing attached); slot 2 is empty; slot 3 one point
    np.testing.assert_allclose(_attached_depth(slot, depth, 0.02), [0.012, 0.0, 0.0, 0.004])
    np.testing.assert_allclose(_attached_depth(slot[4:6], depth[4:6], 0.02), [0.0, 0.0])


def test_a_border_with_only_detached_points_behind_it_gives_no_edge():
    """Points behind a face's border, but none within a gap of the face (a wall seen across an
    open crate, nothing of the rim): no edge, and no failure."""
    from loadshare_ros.core.edge_faces import edge_faces

    rng = np.random.default_rng(0)
    face_pts = np.column_stack([rng.uniform(-0.15, 0.15, (900, 2)), np.zeros(900)])
    behind = np.column_stack(
        [rng.uniform(-0.15, 0.15, 200), np.full(200, 0.15), -rng.uniform(0.10, 0.20, 200)]
    )  # at the +y border, 10-20 cm deep
    pts = np.vstack([face_pts, behind]).T
    face = flat_face([0.3, 0.3], 900)
    assert edge_faces(face, face.local_rows(pts), [], 0.04, CONFIG, UP) == []


def test_rows_a_driver_marks_invalid_are_no_measurement():
    """Rows at 1e30 (a driver's invalid pixels, an endian-flipped cloud) are dropped as the
    detector drops them: they overflowed the face grid's integer cells (an IndexError)."""
    _, target, *_ = sim_object("box")
    marked = np.vstack([target.points, [[1e30, 0.0, 1.0], [0.0, -1e30, 2.0]]]).astype(np.float32)
    expected = plan_grasps(target.points, support(target), CONFIG)
    result = plan_grasps(marked, support(target), CONFIG)
    assert len(result) == len(expected) > 0
    np.testing.assert_allclose(result.positions, expected.positions)


def test_duplicated_points_give_the_plan_of_the_cloud():
    """Every point twice (a merged cloud, a driver's repeated rows): a twin at distance 0 broke
    the face fitting (no candidate at all), and many copies made it take seconds."""
    _, target, *_ = sim_object("box")
    expected = plan_grasps(target.points, support(target), CONFIG)
    twice = plan_grasps(np.tile(target.points, (2, 1)), support(target), CONFIG)
    assert len(twice) == len(expected) > 0
    np.testing.assert_allclose(twice.positions, expected.positions)
