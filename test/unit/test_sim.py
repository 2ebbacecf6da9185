"""Kinect simulator: noise model, disparity quantisation, projector shadows, scenes, ground truth."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from loadshare_ros.core.frames import quat_to_matrix, transform
from loadshare_ros.sim import KinectModel, make_scene, render
from loadshare_ros.sim.camera import cast, expose
from loadshare_ros.sim.scenes import SCENES, FrameLayout, Part
from loadshare_ros.sim.sequence import ground_truth, ground_truth_path, simulate, write_scene_bag

MODEL = KinectModel()
SHORT = FrameLayout(alone=1, approach=1, hold=1)


def wall(z: float, half: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """A plane facing the camera at depth z (camera frame = world frame)."""
    return Part(
        "wall", "box", (2 * half, 2 * half, 0.01), transform(np.eye(3), np.array([0, 0, z + 0.005])), 0.0
    ).mesh()


def box_at(x: float, z: float, size: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    return Part(
        "box", "box", (size, size, size), transform(np.eye(3), np.array([x, 0, z + size / 2])), 0.0
    ).mesh()


def static(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((MODEL.height, MODEL.width))


@pytest.mark.parametrize("depth", [1.0, 1.5, 2.5])
def test_noise_on_a_plane_has_the_modelled_sigma(depth):
    frame = render(MODEL, [wall(depth)], np.eye(4), static(1), np.random.default_rng(2))
    z = frame.xyz[..., 2]
    assert np.isfinite(z).mean() > 0.99
    err = z[np.isfinite(z)] - depth
    sigma = MODEL.sigma(depth)
    assert abs(err.mean()) < 0.1 * sigma
    assert err.std() == pytest.approx(sigma, rel=0.2)


def test_noise_over_depths_matches_the_model_closely():
    """On one fixed depth the error depends on where it falls between two disparity steps; over
    a tilted plane (all phases) its standard deviation is sigma(z) itself."""
    a = np.radians(3.0)
    tilt = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    plane = Part("plane", "box", (10.0, 10.0, 1e-4), transform(tilt, np.array([0.0, 0.0, 2.0])), 0.0).mesh()
    clean = render(MODEL, [plane], np.eye(4), None).xyz[..., 2]
    noisy = render(MODEL, [plane], np.eye(4), static(1), np.random.default_rng(2)).xyz[..., 2]
    ok = np.isfinite(clean) & np.isfinite(noisy)
    normalised = (noisy - clean)[ok] / MODEL.sigma(clean[ok])
    assert normalised.std() == pytest.approx(1.0, abs=0.03)
    assert abs(normalised.mean()) < 0.02


@pytest.mark.parametrize("persistence", [1.0, 0.5, 0.0])
def test_noise_persistence_sets_how_much_of_the_noise_repeats(persistence):
    """Two frames of a still wall: the fixed field repeats, the fresh share does not; the total
    error keeps sigma(z) whatever the mix."""
    model = dataclasses.replace(MODEL, noise_persistence=persistence)
    raycast = cast(model, [wall(2.0)], np.eye(4))
    a, b = (expose(model, raycast, static(1), np.random.default_rng([2, k])).xyz[..., 2] for k in (0, 1))
    ok = np.isfinite(a) & np.isfinite(b)
    assert (a[ok] - 2.0).std() == pytest.approx(model.sigma(2.0), rel=0.2)
    changed = np.mean(a[ok] != b[ok])
    if persistence == 1.0:  # only the flicker: a step up or down in either frame
        assert changed < 3 * model.flicker
    else:
        assert changed > 0.3
    # the frames' errors correlate as much as the noise persists (the quantisation blurs it)
    low, high = {1.0: (0.8, 1.0), 0.5: (0.1, 0.8), 0.0: (-0.1, 0.1)}[persistence]
    assert low < np.corrcoef(a[ok], b[ok])[0, 1] < high
    with pytest.raises(ValueError, match="noise_persistence"):
        dataclasses.replace(MODEL, noise_persistence=1.5)


def test_noise_free_render_is_exact():
    frame = render(MODEL, [wall(1.5)], np.eye(4), None)
    z = frame.xyz[..., 2]
    np.testing.assert_allclose(z[np.isfinite(z)], 1.5, atol=1e-5)
    # x = (u - cx) z / fx on the organized grid
    np.testing.assert_allclose(frame.xyz[240, 600, 0], (600 - MODEL.cx) * 1.5 / MODEL.fx, rtol=1e-5)


def test_depth_is_quantised_in_disparity_steps():
    frame = render(MODEL, [wall(2.0)], np.eye(4), static(), np.random.default_rng(0))
    z = frame.xyz[..., 2][np.isfinite(frame.xyz[..., 2])].astype(np.float64)
    steps = MODEL.subpixel * MODEL.fx * MODEL.baseline / z
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)
    assert len(np.unique(np.round(steps))) < 60  # a handful of levels, not a continuum


def test_shadow_beside_left_edge_with_the_baseline_width():
    z_box, z_wall = 1.0, 2.0
    frame = render(MODEL, [wall(z_wall), box_at(0.0, z_box)], np.eye(4), None)
    row = frame.part_ids[240]
    box_cols = np.flatnonzero(row == 1)
    left, right = box_cols.min(), box_cols.max()
    shadow_cols = np.flatnonzero(frame.shadow[240])
    expected = MODEL.fx * MODEL.baseline * (1 / z_box - 1 / z_wall)  # 19.7 px
    assert shadow_cols.size == pytest.approx(expected, abs=2)
    assert shadow_cols.max() < left and shadow_cols.min() > left - expected - 3  # just left of the box
    assert not frame.shadow[240, right + 1 :].any()
    assert np.isnan(frame.xyz[240, shadow_cols, 2]).all()


def test_range_limits():
    near = render(MODEL, [wall(0.45)], np.eye(4), None)
    far = render(MODEL, [wall(4.2)], np.eye(4), None)
    assert np.isnan(near.xyz).all() and np.isnan(far.xyz).all()


@pytest.mark.parametrize("name", sorted(SCENES))
def test_true_cog_projects_into_the_object_pixels(name):
    scene = make_scene(name, SHORT)
    truth = ground_truth(scene, MODEL, 0)
    (frame,) = simulate(scene, MODEL, 0, frames=range(1))
    u, v = np.round(MODEL.project(np.array(truth["object"]["cog"]))[0]).astype(int)
    object_ids = set(range(1, 1 + len(scene.parts)))
    assert frame.part_ids[v, u] in object_ids
    # and the object covers a fair patch of the image, the hand is absent while alone
    assert np.isin(frame.part_ids, list(object_ids)).sum() > 5000
    assert (frame.part_ids > len(scene.parts)).sum() == 0


@pytest.mark.parametrize("name", sorted(SCENES))
def test_hand_approaches_and_holds_on_the_grasp_point(name):
    scene = make_scene(name, FrameLayout(alone=2, approach=3, hold=2))
    frames = list(simulate(scene, MODEL, 0))
    hand = [(f.part_ids > len(scene.parts)).sum() for f in frames]
    assert hand[0] == hand[1] == 0 and min(hand[2:]) > 300
    assert np.array_equal(frames[5].xyz, frames[6].xyz) is False  # flicker differs
    dists = [scene.layout.hand_distance(k) for k in range(2, 7)]
    assert dists[0] > dists[1] > dists[2] > 0 and dists[3] == dists[4] == 0
    # at the touch the palm rests 1.5 mm above the grasped part; no hand part is inside it
    part = next(p for p in scene.parts if p.name == scene.grasp_part)
    inv = np.linalg.inv(part.pose)
    half = np.asarray(part.size) / 2
    for i, hp in enumerate(scene.hand(scene.layout.touch)):
        verts = hp.mesh()[0] @ inv[:3, :3].T + inv[:3, 3]
        assert not (np.abs(verts) < half - 1e-6).all(axis=1).any()
        if i == 0:
            gap = np.linalg.norm(np.maximum(np.abs(verts) - half, 0.0), axis=1)
            assert gap.min() == pytest.approx(0.0015, abs=1e-6)
    # the grasp point is on the top edge of the grasped part
    local = inv[:3, :3] @ scene.grasp_point + inv[:3, 3]
    assert local[2] == pytest.approx(half[2])
    assert np.isclose(np.abs(local[:2]), half[:2]).any()


def test_ground_truth_of_the_box():
    scene = make_scene("box", SHORT)
    truth = ground_truth(scene, MODEL, 7)
    assert truth["object"]["weight"] == pytest.approx(4.2, abs=1e-4)
    assert truth["object"]["cog_world"] == pytest.approx([0.0, 0.0, 0.1], abs=1e-6)
    plane = truth["support_plane"]
    n, d = np.array(plane["normal"]), plane["offset"]
    assert np.linalg.norm(n) == pytest.approx(1.0)
    assert d == pytest.approx(truth["camera"]["position_world"][2], abs=1e-6)  # camera height
    assert n @ np.array(plane["point"]) + d == pytest.approx(0.0, abs=1e-6)
    assert n @ np.array(truth["object"]["cog"]) + d == pytest.approx(0.1, abs=1e-6)
    assert n @ np.array(truth["human_grasp"]["point"]) + d == pytest.approx(0.2, abs=1e-6)
    cam_rot = quat_to_matrix(np.array(truth["camera"]["quaternion_world"]))
    np.testing.assert_allclose(cam_rot, scene.world_T_camera[:3, :3], atol=1e-5)
    np.testing.assert_allclose(np.array(truth["camera"]["world_T_camera"]), scene.world_T_camera, atol=1e-6)
    (part,) = truth["object"]["parts"]
    np.testing.assert_allclose(
        cam_rot @ quat_to_matrix(np.array(part["quaternion"])), scene.parts[0].pose[:3, :3], atol=1e-5
    )  # camera-frame orientation
    frames = {k: v for k, v in truth["frames"].items() if k != "first_stamp_ns"}
    assert frames == {
        "count": 3,
        "rate_hz": 30.0,
        "alone": [0, 0],
        "approach": [1, 1],
        "touch": 2,
        "hold": [2, 2],
    }


def test_table_cog_comes_from_volumes_and_densities():
    scene = make_scene("table_pose1", SHORT)
    top, legs = scene.parts[0], scene.parts[1:]
    mass = top.mass + sum(p.mass for p in legs)
    z = (top.mass * top.center[2] + sum(p.mass * p.center[2] for p in legs)) / mass
    assert scene.cog[2] == pytest.approx(z)
    assert scene.cog[2] < top.center[2] - 0.02  # the legs pull it below the top's centre
    aabb_mid = 0.25  # the object's bounding box is 0..0.50 m high: the CoG is not its centre
    assert abs(scene.cog[2] - aabb_mid) > 0.1


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path):
    scene = make_scene("chair", SHORT)
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):  # same bag name: it is in the metadata
        (tmp_path / name).mkdir()
        write_scene_bag(tmp_path / name / "bag", scene, MODEL, seed)
    read = {n: (tmp_path / n / "bag" / "bag.mcap").read_bytes() for n in "abc"}
    assert read["a"] == read["b"]
    assert read["a"] != read["c"]
    truth = json.loads(ground_truth_path(tmp_path / "a" / "bag").read_text())
    assert truth["seed"] == 3 and truth["scene"] == "chair"


def test_unknown_scene_and_bad_layout():
    with pytest.raises(ValueError, match="unknown scene"):
        make_scene("sofa")
    with pytest.raises(ValueError, match="at least one frame"):
        FrameLayout(alone=0)
