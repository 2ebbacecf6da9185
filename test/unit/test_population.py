"""The random scene population: determinism, ranges, views, the human side, the cell, the CLI."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import yaml

from loadshare_ros.core.frames import quat_to_matrix, transform
from loadshare_ros.sim import cell, objects, views
from loadshare_ros.sim import population as P
from loadshare_ros.sim.make_scene_bag import main as make_scene_bag
from loadshare_ros.sim.scenes import (
    APPROACH_ELEVATION,
    FOREARM_ANGLE,
    FrameLayout,
    Part,
    graspable,
    hand_parts,
    make_scene,
)
from loadshare_ros.sim.sequence import ground_truth, ground_truth_path, simulate

N = 200
DRAWS = [P.draw(s) for s in range(N)]
SCENES = [P.build(d) for d in DRAWS]
TINY = FrameLayout(alone=1, approach=1, hold=1)


def first_seed(kind: str, style: str | None = None) -> int:
    return next(d.seed for d in DRAWS if d.kind == kind and style in (None, d.style))


def horizontal(v: np.ndarray) -> np.ndarray:
    h = np.asarray(v, float) * [1.0, 1.0, 0.0]
    return h / np.linalg.norm(h)


def test_same_seed_same_draw_and_scene_other_seed_other_draw():
    assert P.draw(11) == P.draw(11) == DRAWS[11]
    a, b = P.build(P.draw(11)), P.build(P.draw(11))
    assert a.name == b.name == f"{DRAWS[11].kind}_11"
    np.testing.assert_array_equal(a.world_T_camera, b.world_T_camera)
    np.testing.assert_array_equal(a.world_T_base, b.world_T_base)
    np.testing.assert_array_equal(a.grasp_point, b.grasp_point)
    for p, q in zip(a.parts, b.parts, strict=True):
        assert p.size == q.size and np.array_equal(p.pose, q.pose)
    assert len({dataclasses.astuple(d) for d in DRAWS}) == N
    assert P.SceneDraw.from_dict(json.loads(json.dumps(dataclasses.asdict(DRAWS[3])))) == DRAWS[3]


def test_the_noise_argument_sets_only_the_noise():
    drawn = P.draw(4)
    assert 0.0 <= drawn.noise_persistence <= 1.0
    for model, value in P.NOISE_MODELS.items():
        fixed = P.draw(4, value)
        assert fixed.noise_persistence == value
        assert dataclasses.replace(fixed, noise_persistence=drawn.noise_persistence) == drawn
        assert P.kinect_model(fixed).noise_persistence == value, model
    assert {round(d.noise_persistence, 1) for d in DRAWS} >= {0.1, 0.5, 0.9}


def test_every_kind_and_style_appears():
    assert {d.kind for d in DRAWS} == set(objects.KINDS)
    styles = {(d.kind, d.style) for d in DRAWS}
    assert styles >= {
        ("round_table", "pedestal"),
        ("round_table", "legs"),
        ("bench", "slabs"),
        ("bench", "legs"),
        ("stool", "square"),
        ("stool", "round"),
    }
    assert {d.leg_count for d in DRAWS if d.kind == "stool"} == {3, 4}


def within(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] - 1e-12 <= value <= bounds[1] + 1e-12


def test_every_drawn_dimension_is_in_its_range():
    for d, scene in zip(DRAWS, SCENES):
        r = P.RANGES[d.kind]
        for field in (
            "length",
            "width",
            "height",
            "thickness",
            "leg_inset",
            "density",
            "leg_density",
            "back_height",
            "back_thickness",
            "handle_drop",
        ):
            if field in r and not (field == "leg_inset" and d.style == "pedestal"):
                assert within(getattr(d, field), r[field]), (d.seed, field)
        leg_range = r.get("leg", r.get(f"leg_{d.style}"))
        if leg_range is not None:
            assert within(d.leg, leg_range), d.seed
        if d.kind == "box":
            assert within(scene.mass, r["mass"]) and d.density <= P.BOX_MAX_DENSITY
        legs = {
            "box": {0},
            "crate": {0},
            "table": {4},
            "chair": {4},
            "bench": {2} if d.style == "slabs" else {4},
            "stool": {4} if d.style == "square" else {3, 4},
            "round_table": {1} if d.style == "pedestal" else {3, 4},
        }[d.kind]
        assert d.leg_count in legs, d.seed
        if d.kind != "crate" and d.style != "pedestal":  # top or seat (+ backrest) + the legs
            assert len(scene.parts) == 1 + (d.kind == "chair") + d.leg_count, d.seed
        if d.kind == "round_table" and d.style == "pedestal":
            assert within(d.foot_diameter / d.length, r["foot_fraction"])
            assert within(d.foot_thickness, r["foot_thickness"])
        if d.kind == "crate":
            assert d.width <= d.length
        if d.kind == "chair":
            assert d.grasp_side != "+y"  # the backrest's edge
        hand = P.RANGES["hand"]
        assert within(d.approach_elevation_deg, hand["approach_elevation_deg"])
        assert within(d.forearm_deg, hand["forearm_deg"])
        assert within(d.grasp_along, hand["grasp_along"])
        assert 0.0 <= d.yaw_deg < 360.0
        # every part is a solid primitive; the CoG is their volume-weighted mean
        masses = np.array([p.mass for p in scene.parts])
        assert (masses > 0).all() and all(p.shape in ("box", "cylinder") for p in scene.parts)
        lows = [p.mesh()[0][:, 2].min() for p in scene.parts]
        assert min(lows) == pytest.approx(0.0, abs=1e-9)  # it stands on the floor


def test_camera_view_is_in_range_and_sees_the_whole_object():
    view = P.RANGES["view"]
    for d, scene in zip(DRAWS, SCENES):
        cam = scene.world_T_camera
        assert within(np.linalg.norm(cam[:2, 3]), view["camera_distance"])
        assert within(cam[2, 3], view["camera_height"])
        assert cam[2, 0] == pytest.approx(0.0, abs=1e-12)  # image x horizontal
        # azimuth: from the perpendicular to the human-robot line, on the drawn side
        d_hat = horizontal(-scene.grasp_normal)
        nominal = d.camera_side * np.cross([0.0, 0.0, 1.0], d_hat)
        to_cam = horizontal(cam[:3, 3])
        off = np.degrees(np.arctan2(np.cross(nominal, to_cam)[2], nominal @ to_cam))
        assert off == pytest.approx(d.camera_azimuth_deg, abs=1e-9)
        assert within(off, view["camera_azimuth_deg"])
        # the object's bounding box: in the image, nowhere nearer than 0.6 m
        cam_T_world = np.linalg.inv(cam)
        corners = views.bbox_corners(scene.parts, d.yaw_deg) @ cam_T_world[:3, :3].T + cam_T_world[:3, 3]
        assert (corners[:, 2] >= views.MIN_DEPTH).all()
        uv = views.VGA.project(corners)
        assert (uv >= 0).all() and (uv[:, 0] <= 639).all() and (uv[:, 1] <= 479).all()
        # and every vertex lies inside that box
        verts = np.vstack([p.mesh()[0] for p in scene.parts]) @ cam_T_world[:3, :3].T + cam_T_world[:3, 3]
        uv = views.VGA.project(verts)
        assert (uv >= -1e-6).all() and (uv <= [639 + 1e-6, 479 + 1e-6]).all()


def test_human_side_faces_across_the_camera_and_grasp_is_on_a_top_edge():
    for d, scene in zip(DRAWS, SCENES):
        angle = views.human_side_angle(scene.grasp_normal, scene.world_T_camera)
        assert P.HUMAN_SIDE_DEG[0] <= angle <= P.HUMAN_SIDE_DEG[1]
        assert 60.0 - 1e-9 <= angle <= 120.0 + 1e-9  # the cell puts the camera at 90 +- 30 deg
        assert scene.grasp_normal[2] == pytest.approx(0.0, abs=1e-12)
        part = next(p for p in scene.parts if p.name == scene.grasp_part)
        inv = np.linalg.inv(part.pose)
        local = inv[:3, :3] @ scene.grasp_point + inv[:3, 3]
        n_local = inv[:3, :3] @ scene.grasp_normal
        half = np.asarray(part.size) / 2
        assert local[2] == pytest.approx(half[2], abs=1e-12)  # on the top face's boundary
        if part.shape == "cylinder":
            assert d.grasp_side == "rim"
            assert np.linalg.norm(local[:2]) == pytest.approx(half[0], abs=1e-12)
            np.testing.assert_allclose(n_local[:2], local[:2] / half[0], atol=1e-12)  # radial
        else:
            axis = {"x": 0, "y": 1}[d.grasp_side[1]]
            sign = 1.0 if d.grasp_side[0] == "+" else -1.0
            assert local[axis] == pytest.approx(sign * half[axis], abs=1e-12)
            assert abs(local[1 - axis]) <= 0.6 * half[1 - axis] + 1e-12
            assert n_local[axis] == pytest.approx(sign)
        # the hand at the touch sits on the point, with the drawn angles
        palm, _, forearm = scene.hand(scene.layout.touch)
        assert np.degrees(np.arcsin(forearm.pose[2, 2])) == pytest.approx(d.forearm_deg, abs=1e-9)
        first = scene.hand(scene.layout.alone)[0].center - palm.center
        assert np.degrees(np.arctan2(first[2], first @ scene.grasp_normal)) == pytest.approx(
            d.approach_elevation_deg, abs=1e-9
        )


def test_the_camera_sees_every_drawn_hand_and_its_edge_and_a_backrest_hides_them():
    for scene in SCENES:
        assert views.grasp_visible(scene.world_T_camera, scene.grasp_point, scene.grasp_normal, scene.parts)
    d = DRAWS[first_seed("chair")]
    parts = objects.object_parts(d)
    back = next(p for p in parts if p.name == "backrest")
    seat = next(p for p in parts if p.name == "seat")
    toward_back = back.center[:2] - seat.center[:2]
    toward_back /= np.linalg.norm(toward_back)
    top = seat.center[2] + seat.size[2] / 2
    edge = np.array([*(seat.center[:2] - 0.5 * seat.size[1] * toward_back), top])
    out = np.array([*(-toward_back), 0.0])
    # the seat's edge opposite the backrest: seen from behind the backrest, low, it is hidden;
    # from its own side it is seen
    behind = np.eye(4)
    behind[:3, 3] = [*(seat.center[:2] + 1.5 * toward_back), 0.7]
    front = np.eye(4)
    front[:3, 3] = [*(seat.center[:2] - 1.5 * toward_back), 0.7]
    assert not views.grasp_visible(behind, edge, out, parts)
    assert views.grasp_visible(front, edge, out, parts)
    # higher behind the backrest, the hand 2 cm above and beyond the edge comes into view before
    # the seat at the edge does: a hand on an edge the camera cannot see is no view
    eyes = [np.array([*(seat.center[:2] + 1.5 * toward_back), h]) for h in np.linspace(0.7, 4.0, 331)]
    hand = edge + 0.02 * out + [0.0, 0.0, 0.02]
    seat_at_edge = edge - views.EDGE_INSIDE * out + [0.0, 0.0, views.EDGE_ABOVE]
    seen = views._unobstructed
    only_hand = [e for e in eyes if seen(e, hand, parts) and not seen(e, seat_at_edge, parts)]
    assert only_hand
    for eye in only_hand:
        pose = np.eye(4)
        pose[:3, 3] = eye
        assert not views.grasp_visible(pose, edge, out, parts)
    pose[:3, 3] = eyes[-1]
    assert views.grasp_visible(pose, edge, out, parts)


def test_hand_defaults_reproduce_the_recorded_approach():
    point, normal = np.array([0.1, 0.2, 0.3]), np.array([0.0, -1.0, 0.0])
    assert APPROACH_ELEVATION == pytest.approx(53.130102, abs=1e-6) and FOREARM_ANGLE == 35.0
    legacy = hand_parts(point, normal, 0.2)
    palm = legacy[0].center
    np.testing.assert_array_equal(
        palm - point, 0.2 * (0.6 * normal + 0.8 * np.array([0, 0, 1.0])) + np.array([0, 0, 0.0015 + 0.0125])
    )
    np.testing.assert_array_equal(legacy[2].pose[:3, 2], 0.819 * normal + 0.574 * np.array([0, 0, 1.0]))
    assert make_scene("box").approach_elevation == APPROACH_ELEVATION


def footprint_extent(d: P.SceneDraw, direction: np.ndarray) -> float:
    """The footprint's farthest point along ``direction``, from the draw alone: a rectangle
    length x width turned by the yaw, or a disk (round tops)."""
    if d.kind == "round_table" or (d.kind == "stool" and d.style == "round"):
        return d.length / 2
    a = np.radians(d.yaw_deg)
    x, y = np.array([np.cos(a), np.sin(a), 0.0]), np.array([-np.sin(a), np.cos(a), 0.0])
    corners = [sx * d.length / 2 * x + sy * d.width / 2 * y for sx in (-1, 1) for sy in (-1, 1)]
    return max(float(c @ direction) for c in corners)


def test_cell_base_across_from_the_human_on_the_floor_facing_the_object():
    for d, scene in zip(DRAWS, SCENES):
        base = scene.world_T_base
        d_hat = horizontal(-scene.grasp_normal)
        pos = base[:3, 3]
        assert pos[2] == 0.0  # on the floor
        assert np.linalg.norm(pos - (pos @ d_hat) * d_hat) == pytest.approx(0.0, abs=1e-12)  # on the line
        assert pos @ d_hat == pytest.approx(footprint_extent(d, d_hat) + cell.BASE_CLEARANCE, abs=1e-9)
        np.testing.assert_allclose(base[:3, 0], -pos / np.linalg.norm(pos), atol=1e-12)  # x at the centre
        np.testing.assert_allclose(base[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)
        np.testing.assert_allclose(base[:3, :3].T @ base[:3, :3], np.eye(3), atol=1e-12)
        assert np.linalg.det(base[:3, :3]) == pytest.approx(1.0)
        # base_pose round-trips through the camera frame
        pose = cell.cell_base_pose(scene)
        back = scene.world_T_camera @ transform(quat_to_matrix(pose[3:]), pose[:3])
        np.testing.assert_allclose(back, base, atol=1e-9)


def test_cell_params():
    scene = SCENES[0]
    params = cell.cell_params(scene)
    base = params["/**/arm_executor"]["ros__parameters"]["base_pose"]
    up = params["/**/cloud_filter"]["ros__parameters"]["plane.up"]
    assert len(base) == 7 and len(up) == 3
    assert all(round(x, 6) == x for x in base + up)
    np.testing.assert_allclose(scene.world_T_camera[:3, :3] @ up, [0.0, 0.0, 1.0], atol=2e-6)
    assert yaml.safe_load(cell.cell_params_yaml(scene)) == params
    with pytest.raises(ValueError, match="no cell"):
        cell.cell_base_pose(make_scene("box"))


def test_graspable_rule():
    big = Part("box", "box", (0.60, 0.35, 0.35), transform(np.eye(3), np.array([0.0, 0.0, 0.175])), 50.0)
    verdict = graspable((big,))
    assert not verdict["any"] and "0.33" in verdict["reason"] and verdict["parts"] == []
    flat = Part("box", "box", (0.60, 0.40, 0.30), transform(np.eye(3), np.array([0.0, 0.0, 0.15])), 50.0)
    assert not graspable((flat,))["any"]  # only its height fits, and it stands on the floor
    lifted = Part("box", "box", (0.60, 0.40, 0.30), transform(np.eye(3), np.array([0.0, 0.0, 0.5])), 50.0)
    assert graspable((lifted,))["narrowest"]["box"] == 0.30
    table = graspable(make_scene("table_pose1").parts)
    assert table["any"] and table["narrowest"]["top"] == 0.025 and table["reason"] is None
    assert all(graspable(s.parts)["any"] for s in SCENES)  # every population kind has a thin part


@pytest.mark.parametrize("kind", ["round_table", "crate", "bench"])
def test_one_rendered_frame_shows_the_object_and_its_cog(kind):
    d = P.draw(first_seed(kind))
    scene = P.build(d, TINY)
    model = P.kinect_model(d)
    k = scene.layout.touch
    (frame,) = simulate(scene, model, d.seed, frames=range(k, k + 1))
    ids = frame.part_ids
    per_part = [(ids == i + 1).sum() for i in range(len(scene.parts))]
    assert sum(per_part) > 3000
    assert per_part[[p.name for p in scene.parts].index(scene.grasp_part)] > 50  # the held part is seen
    assert (ids > len(scene.parts)).sum() > 100  # the hand too
    truth = ground_truth(scene, model, d.seed)
    u, v = model.project(np.array(truth["object"]["cog"]))[0]
    assert 0 <= u < model.width and 0 <= v < model.height
    assert truth["population"]["kind"] == kind and truth["population"]["cell"]["base_pose"] == pytest.approx(
        cell.cell_base_pose(scene), abs=1e-6
    )
    assert truth["camera"]["noise_persistence"] == d.noise_persistence


def test_cli_random_scenes(tmp_path, capsys):
    out = tmp_path / "population"
    code = make_scene_bag(
        [
            "--random",
            "2",
            "--seed",
            "5",
            str(out),
            "--alone",
            "1",
            "--approach",
            "1",
            "--hold",
            "1",
            "--noise",
            "independent",
        ]
    )
    assert code == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2
    for i, seed in enumerate((5, 6)):
        d = P.draw(seed, 0.0)
        bag = out / d.name
        assert lines[i].startswith(str(bag))
        assert (bag / "metadata.yaml").is_file() and (bag / f"{d.name}.mcap").is_file()
        params = yaml.safe_load(bag.with_name(bag.name + ".params.yaml").read_text())
        assert len(params["/**/arm_executor"]["ros__parameters"]["base_pose"]) == 7
        assert len(params["/**/cloud_filter"]["ros__parameters"]["plane.up"]) == 3
        truth = json.loads(ground_truth_path(bag).read_text())
        assert truth["seed"] == seed and truth["scene"] == d.name and truth["frames"]["count"] == 3
        assert P.SceneDraw.from_dict(truth["population"]) == d  # --random 1 --seed 6 draws it again
        scene = P.build(d, TINY)
        assert truth == json.loads(json.dumps(ground_truth(scene, P.kinect_model(d), seed)))
    assert make_scene_bag(["--random", "1", "--seed", "5", str(out)]) == 2  # the bag exists already
