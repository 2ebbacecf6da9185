"""The human grasp state machine on simulated Kinect sequences (loadshare_ros.sim) and by hand.

A target cloud is what cloud_filter publishes: each simulated frame goes through its chain
(core.target.extract_target), so an approaching hand joins the target only when it touches.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from loadshare_ros.core.human_grasp import (
    DetectorState,
    GraspInputError,
    HumanGraspConfig,
    NearIndex,
    first_per_cell,
    fitted_motion,
    grasp_estimate,
    new_points,
    step,
)
from loadshare_ros.core.target import CloudFilterConfig, extract_target

CONFIG = HumanGraspConfig()


def voxelise(points: np.ndarray, voxel: float = 0.01) -> np.ndarray:
    _, inverse, counts = np.unique(
        np.floor(points / voxel).astype(np.int64), axis=0, return_inverse=True, return_counts=True
    )
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.ravel(), points)
    return sums / counts[:, None]


@dataclasses.dataclass(frozen=True)
class Sequence:
    clouds: tuple  # per frame, (N, 3) target points, camera frame [m]
    planes: tuple  # per frame, (point, up normal) found by the chain, camera frame
    cog: np.ndarray  # true CoG, camera frame
    normal: np.ndarray  # true support normal, camera frame
    grasp: np.ndarray  # true grasp point, camera frame
    touch: int  # first frame with the hand on the object
    exact: np.ndarray  # the object alone without noise (N, 3)


@functools.cache
def simulated(name: str, seed: int = 0, alone: int = 12, approach: int = 4, hold: int = 6) -> Sequence:
    from loadshare_ros.sim.camera import KinectModel, render
    from loadshare_ros.sim.scenes import FrameLayout, make_scene
    from loadshare_ros.sim.sequence import simulate

    scene = make_scene(name, FrameLayout(alone, approach, hold))
    model, chain = KinectModel(), CloudFilterConfig()
    rot, origin = scene.world_T_camera[:3, :3], scene.world_T_camera[:3, 3]

    def to_camera(p):
        return (np.asarray(p, float) - origin) @ rot

    frames = simulate(scene, model, seed)
    targets = [extract_target(frame.xyz, chain, seed=k) for k, frame in enumerate(frames)]
    exact = render(model, [scene.floor.mesh(), *(p.mesh() for p in scene.parts)], scene.world_T_camera, None)
    ids = exact.part_ids.ravel()
    return Sequence(
        tuple(t.points for t in targets),
        tuple((t.foot, t.plane[:3]) for t in targets),
        to_camera(scene.cog),
        rot.T @ np.array([0.0, 0.0, 1.0]),
        to_camera(scene.grasp_point),
        scene.layout.touch,
        exact.xyz.reshape(-1, 3)[ids > 0].astype(float),
    )


def run(seq: Sequence, config: HumanGraspConfig = CONFIG):
    """(state, [updates]) after every frame of a sequence."""
    state, updates = DetectorState(), []
    for cloud, plane in zip(seq.clouds, seq.planes):
        state, update = step(state, cloud, plane, config)
        updates.append(update)
    return state, updates


@pytest.mark.parametrize("name", ["box", "chair"])
def test_simulated_grasp_is_reported_after_touch_within_tolerance(name):
    seq = simulated(name)
    state, updates = run(seq)
    latched = [i for i, u in enumerate(updates) if u.latched]
    assert latched == [CONFIG.reference_frames - 1]
    reported = [i for i, u in enumerate(updates) if u.grasp is not None]
    assert reported, "no grasp reported"
    assert seq.touch <= reported[0] <= seq.touch + 4  # within 5 frames of the touch, never before
    assert all(u.new_points < CONFIG.min_new_points for u in updates[: seq.touch])
    for i in reported:
        assert np.linalg.norm(updates[i].grasp - seq.grasp) <= 0.03
    # The hand never leaks into the latched CoG.
    d = state.reference.cog - seq.cog
    assert np.linalg.norm(d - np.dot(d, seq.normal) * seq.normal) <= {"box": 0.02, "chair": 0.04}[name]


def test_hand_does_not_change_the_latched_reference():
    seq = simulated("box")
    state = DetectorState()
    n = CONFIG.reference_frames
    for cloud, plane in zip(seq.clouds[:n], seq.planes[:n]):
        state, _ = step(state, cloud, plane, CONFIG)
    reference = state.reference
    for cloud, plane in zip(seq.clouds[n:], seq.planes[n:]):
        state, _ = step(state, cloud, plane, CONFIG)
    assert state.reference is reference
    assert state.grasp is not None


def test_no_grasp_on_200_frames_of_sensor_noise():
    # Independent axial noise every frame: harsher than the simulator, whose noise is mostly
    # a fixed per-pixel pattern.
    seq = simulated("table_pose1", alone=1, approach=1, hold=1)
    rng = np.random.default_rng(7)
    z = seq.exact[:, 2:3]
    sigma = 0.0012 + 0.0019 * (z - 0.4) ** 2
    state, counts = DetectorState(), []
    for _ in range(CONFIG.reference_frames + 200):
        cloud = voxelise(seq.exact * (1.0 + rng.normal(size=z.shape) * sigma / z))
        state, update = step(state, cloud, seq.planes[0], CONFIG)
        assert update.grasp is None
        counts.append(update.new_points)
    assert state.reference is not None and state.grasp is None
    assert max(counts) < CONFIG.min_new_points


def test_moving_target_is_not_latched():
    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(300, 3)) * 0.05 + [0.0, 0.0, 2.0]
    plane = (np.array([0.0, 0.3, 2.0]), np.array([0.0, -1.0, 0.0]))
    state = DetectorState()
    for i in range(30):  # 2 cm per frame: never still
        state, update = step(state, cloud + [0.02 * i, 0.0, 0.0], plane, CONFIG)
        assert not update.latched
    assert state.reference is None
    assert update.motion == pytest.approx(0.02 * (CONFIG.reference_frames - 1), rel=1e-6)


def test_a_jittering_still_target_latches_and_a_slow_drift_does_not():
    # At 1.5-2.5 m the depth steps move a still object's centroid by 1-1.5 cm from frame to
    # frame (population scenes 168 and 195 never latched on the centroids' spread); a drift of
    # the same size over the window is motion.
    surface = np.stack(np.meshgrid(np.arange(-0.2, 0.2, 0.01), np.arange(0.0, 0.3, 0.01)), -1).reshape(-1, 2)
    cloud = np.c_[surface, np.full(len(surface), 2.0)]
    config = dataclasses.replace(CONFIG, cog_method="aabb")  # a flat patch has no support box
    k = config.reference_frames
    for offsets, latches in (
        ([0.006 * (-1) ** i for i in range(3 * k)], True),  # 1.2 cm jitter
        ([0.0015 * i for i in range(3 * k)], False),  # 1.35 cm over the window
    ):
        state, latched = DetectorState(), []
        for dz in offsets:
            state, update = step(state, cloud + [0.0, 0.0, dz], None, config)
            latched.append(update.latched)
        assert np.flatnonzero(latched).tolist() == ([k - 1] if latches else [])
    assert fitted_motion(np.array([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]])) == pytest.approx(0.02)
    assert fitted_motion(np.array([[0.0, 0, 0], [0.02, 0, 0], [0.0, 0, 0]])) == 0.0


def test_no_latch_without_plane_but_aabb_needs_none():
    cloud = np.random.default_rng(0).normal(size=(300, 3)) * 0.05 + [0.0, 0.0, 2.0]
    state = DetectorState()
    for _ in range(CONFIG.reference_frames + 2):
        state, _ = step(state, cloud, None, CONFIG)
    assert state.reference is None
    aabb = dataclasses.replace(CONFIG, cog_method="aabb")
    state, latched = DetectorState(), []
    for _ in range(CONFIG.reference_frames):
        state, update = step(state, cloud, None, aabb)
        latched.append(update.latched)
    assert latched[-1] and not any(latched[:-1])
    np.testing.assert_allclose(state.reference.cog, cloud.min(0) / 2 + cloud.max(0) / 2, atol=0.02)


def test_grasp_estimate_is_mean_of_k_nearest_new_points():
    reference = np.zeros((1, 3))
    points = np.array([[0.01, 0, 0], [0.05, 0, 0], [0.06, 0, 0], [0.5, 0, 0]])
    new, distance = new_points(NearIndex.of(reference, 0.02), points)
    np.testing.assert_allclose(new, points[1:])
    np.testing.assert_allclose(grasp_estimate(new, distance, 2), [0.055, 0, 0])
    np.testing.assert_allclose(grasp_estimate(new, distance, 10), new.mean(0))


@pytest.mark.parametrize("distance", [0.02, 0.005])
def test_near_index_answers_as_the_tree(distance):
    """The cell lookup gives the k-d tree's answer: on a surface, near it, off the grid on every
    side; and with points spanning too many cells for the keys, the tree alone."""
    rng = np.random.default_rng(3)
    reference = np.c_[rng.uniform(-0.2, 0.2, (3000, 2)), rng.normal(1.0, 0.002, 3000)]
    queries = np.concatenate(
        [
            reference + rng.normal(0, distance / 2, reference.shape),
            rng.uniform(-0.4, 0.4, (2000, 3)) + [0, 0, 1.0],
            rng.uniform(-1e3, 1e3, (200, 3)),
        ]
    )
    expected = np.isfinite(cKDTree(reference).query(queries, distance_upper_bound=distance)[0])
    index = NearIndex.of(reference, distance)
    assert len(index.keys) > 100 and 0.2 < expected.mean() < 0.9
    # the cells answer, not only the tree: every reference point's own cell, and some queries'
    assert np.isin(NearIndex._keys(reference, index.lo, distance), index.keys).all()
    assert np.isin(NearIndex._keys(queries, index.lo, distance), index.keys).mean() > 0.03
    np.testing.assert_array_equal(index.near(queries), expected)
    spread = np.concatenate([reference, [[-900.0, 0, 0], [900.0, 0, 0]]])  # 3.6 M cells of 0.5 mm
    wide = NearIndex.of(spread, 0.001)
    assert len(wide.keys) == 0
    np.testing.assert_array_equal(
        wide.near(queries), np.isfinite(cKDTree(spread).query(queries, distance_upper_bound=0.001)[0])
    )


def test_first_per_cell_is_uniques():
    rng = np.random.default_rng(4)
    repeated = rng.uniform(-0.3, 0.3, (50, 3)).repeat(3, axis=0)  # the same point thrice
    points = np.concatenate([rng.uniform(-0.3, 0.3, (20000, 3)), repeated])
    for cell in (0.005, 0.05, 1.0):
        _, first = np.unique(np.floor(points / cell).astype(np.int64), axis=0, return_index=True)
        np.testing.assert_array_equal(first_per_cell(points, cell), first)


def test_bad_input_raises_and_keeps_state():
    state = DetectorState()
    for bad, match in [
        (np.full((5, 3), np.nan), "no finite"),
        (np.zeros((0, 3)), "no finite"),
        (np.full((5, 3), 1e30), "no finite"),
        (np.full((5, 3), np.inf), "no finite"),
        (np.zeros((5, 2)), "shape"),
    ]:
        with pytest.raises(GraspInputError, match=match):
            step(state, bad, None, CONFIG)


@pytest.mark.parametrize(
    "field, value",
    [("reference_frames", 0), ("change_distance", -0.01), ("k_nearest", 0), ("cog_method", "obb")],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError):
        HumanGraspConfig(**{field: value})


def test_real_cereal_box_latches_without_false_grasp():
    # mOSD test5: the largest cluster is a cereal box (label 20). Replayed as 30 frames with the
    # sensor's noise redrawn, it latches once, its CoG stands over its own footprint, both
    # plane-aligned estimators agree on a box, and no grasp is ever reported.
    from conftest import REAL_DATA

    from loadshare_ros.core.cog import estimate_cog
    from loadshare_ros.core.pcd import read_pcd

    pcd = read_pcd(REAL_DATA / "mosd_test5.pcd")
    xyz = pcd.xyz(finite=False).reshape(pcd.height, pcd.width, 3)
    labels = pcd.data["label"]
    rng = np.random.default_rng(3)
    z = xyz[..., 2:3]
    state, updates = DetectorState(), []
    for k in range(30):
        noisy = xyz * (1.0 + rng.normal(size=z.shape) * (0.0012 + 0.0019 * (z - 0.4) ** 2) / z)
        target = extract_target(noisy.astype(np.float32), CloudFilterConfig(), seed=k)
        state, update = step(state, target.points, (target.foot, target.plane[:3]), CONFIG)
        updates.append(update)
    assert [u.latched for u in updates].count(True) == 1
    assert all(u.grasp is None for u in updates) and state.grasp is None
    foot, normal = target.foot, target.plane[:3]
    box = xyz[labels == 20].astype(float)
    cog = state.reference.cog
    support = estimate_cog(state.reference.cloud, "support_box", foot, normal)
    d = cog - support
    assert np.linalg.norm(d - np.dot(d, normal) * normal) < 0.01
    # The CoG's foot lies within the labelled box's footprint, in the plane's axes.
    axes = np.linalg.svd(np.eye(3) - np.outer(normal, normal))[0][:, :2]
    uv = (box - foot) @ axes
    lo, hi = uv.min(0), uv.max(0)
    assert np.all((cog - foot) @ axes > lo) and np.all((cog - foot) @ axes < hi)


def test_pure_noise_target_never_latches_nor_grasps():
    # A target of sensor noise alone (a blob redrawn every frame): its centroid is still, but no
    # frame resembles the previous one, so nothing is latched and no grasp reported.
    rng = np.random.default_rng(5)
    plane = (np.array([0.0, 0.3, 2.0]), np.array([0.0, -1.0, 0.0]))
    state, still = DetectorState(), 0
    for k in range(200):
        cloud = rng.uniform([-0.2, 0.0, 1.8], [0.2, 0.3, 2.2], size=(2000, 3))
        state, update = step(state, cloud, plane, CONFIG)
        assert not update.latched and update.grasp is None
        if k >= CONFIG.reference_frames:
            assert update.overlap < 0.9
            still += update.motion < CONFIG.stable_distance
    assert still > 100  # the centroid alone would have latched


def test_a_saved_state_resumes_the_same_lift(tmp_path):
    """save_state / load_state: the restored detector goes on exactly as the one that saved,
    and the saved object is recognised in a frame with the hand but not once it moved."""
    from loadshare_ros.core.human_grasp import (
        RESUME_OVERLAP,
        SavedState,
        StateFileError,
        load_state,
        resume_overlap,
        save_state,
    )

    seq = simulated("box")
    state, n = DetectorState(), CONFIG.reference_frames + 4
    for cloud, plane in zip(seq.clouds[:n], seq.planes[:n]):
        state, _ = step(state, cloud, plane, CONFIG)
    assert state.reference is not None
    path = tmp_path / "state" / "detector.npz"
    save_state(path, SavedState(state, "camera", 5, 7))
    saved = load_state(path, CONFIG)
    assert (saved.frame_id, saved.latched_ns, saved.grasp_ns) == ("camera", 5, 7)
    np.testing.assert_array_equal(saved.state.reference.cloud, state.reference.cloud)
    np.testing.assert_array_equal(saved.state.reference.cog, state.reference.cog)
    assert (saved.state.grasp is None) == (state.grasp is None)
    held = seq.clouds[-1]  # the hand on the object
    assert resume_overlap(saved, held, CONFIG) >= RESUME_OVERLAP
    assert resume_overlap(saved, held + np.float32(0.3), CONFIG) < 0.1
    original, restored = state, saved.state
    for cloud, plane in zip(seq.clouds[n:], seq.planes[n:]):
        original, a = step(original, cloud, plane, CONFIG)
        restored, b = step(restored, cloud, plane, CONFIG)
        assert a.new_points == b.new_points
    np.testing.assert_allclose(restored.grasp, original.grasp)
    path.write_bytes(b"not a state file")
    with pytest.raises(StateFileError, match="not a state file"):
        load_state(path, CONFIG)
