"""The filter chain: each stage against a brute-force or Open3D reference, then the real clouds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml
from conftest import REAL_DATA, ROOT
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from loadshare_ros.core.clusters import (
    beneath,
    depth_compressed,
    euclidean_clusters,
    mean_knn_distance,
    outlier_mask,
    radius_graph,
    touching,
)
from loadshare_ros.core.params import from_params
from loadshare_ros.core.pcd import read_pcd
from loadshare_ros.core.plane import fit_plane, heights, surface_sample
from loadshare_ros.core.target import CloudFilterConfig, TargetError, extract_target
from loadshare_ros.core.unstack import level_points, unstack
from loadshare_ros.core.voxels import (
    VoxelGrid,
    columns,
    crop_cells,
    in_box,
    voxel_centroids,
    voxel_grid,
    voxels_above,
)

RNG = np.random.default_rng(11)
CONFIG = CloudFilterConfig()


@pytest.fixture(scope="module")
def clouds() -> dict:
    return {p.name: read_pcd(p) for p in sorted(REAL_DATA.glob("*.pcd"))}


def test_config_validation():
    assert CONFIG.crop_max[2] == 3.0 and CONFIG.voxel_size == 0.01
    with pytest.raises(ValueError, match="below crop.max"):
        CloudFilterConfig(crop_min=(0.0, 0.0, 2.0), crop_max=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="must exceed voxel_size"):
        CloudFilterConfig(cluster_tolerance=0.01, voxel_size=0.01)
    with pytest.raises(ValueError, match="plane.max_angle"):
        CloudFilterConfig(plane_max_angle=120.0)
    with pytest.raises(ValueError, match="3-vectors"):
        CloudFilterConfig(crop_min=(0.0, 0.0))
    with pytest.raises(ValueError, match="non-zero"):
        CloudFilterConfig(plane_up=(0.0, 0.0, 0.0))


def test_crop_cells_edges_and_bad_values():
    lo, hi = (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)
    pts = np.array(
        [
            [0.5, 0.5, 0.5],
            [-0.004, 0.5, 0.5],
            [0.0, 0.0, 0.0],
            [0.999, 0.5, 0.5],
            [1.0, 0.5, 0.5],
            [np.nan, 0.5, 0.5],
            [np.inf, 0.5, 0.5],
            [0.5, -np.inf, 0.5],
            [1e30, 0.5, 0.5],
            [-1e30, 0.5, 0.5],
            [0.5, 0.5, 3e9],
        ],
        np.float32,
    )
    key, count = crop_cells(columns(pts), lo, hi, 0.01)
    assert count == 3
    np.testing.assert_array_equal(key >= 0, [True, False, True, True] + [False] * 7)
    # keys identify voxels: two points 2 mm apart in one voxel share a key, 1 cm apart do not
    key, _ = crop_cells(
        columns(np.array([[0.501, 0.5, 0.5], [0.503, 0.5, 0.5], [0.513, 0.5, 0.5]], np.float32)), lo, hi, 0.01
    )
    assert key[0] == key[1] != key[2]


def _reference_voxels(points: np.ndarray, voxel: float) -> np.ndarray:
    """np.unique over Open3D's voxel indices, computed in float64."""
    origin = points.min(axis=0).astype(np.float64) - voxel / 2
    ijk = np.floor((points - origin) / voxel).astype(np.int64)
    _, inv = np.unique(ijk, axis=0, return_inverse=True)
    sums = np.stack([np.bincount(inv.ravel(), points[:, i].astype(np.float64)) for i in range(3)], 1)
    return sums / np.bincount(inv.ravel())[:, None]


def _match(a: np.ndarray, b: np.ndarray, tol: float) -> float:
    """Fraction of the rows of a with a row of b within tol."""
    return float(np.mean(cKDTree(b).query(a)[0] < tol))


def test_voxel_grid_matches_reference_in_any_order():
    pts = RNG.uniform(-0.5, 0.5, size=(20000, 3)).astype(np.float32)
    ours = voxel_grid(pts, 0.05)
    ref = _reference_voxels(pts, 0.05)
    assert len(ours) == len(ref)
    assert _match(ours, ref, 1e-5) == 1.0
    shuffled = voxel_grid(pts[RNG.permutation(len(pts))], 0.05)
    np.testing.assert_allclose(np.sort(shuffled, axis=0), np.sort(ours, axis=0), atol=1e-6)


def test_voxel_centroids_are_numpys_bincount_means_to_the_bit_and_seeds_select_voxels(clouds):
    xyz = clouds["milk_cartoon_all_small_clorox.pcd"].xyz(finite=False).reshape(480, 640, 3)
    cols = columns(xyz)
    key, _ = crop_cells(cols, CONFIG.crop_min, CONFIG.crop_max, CONFIG.voxel_size)
    inside = key >= 0
    voxels, inverse = np.unique(key[inside], return_inverse=True)
    counts = np.bincount(inverse)
    ref = np.stack([np.bincount(inverse, weights=col[inside]) / counts for col in cols], axis=1)
    np.testing.assert_array_equal(voxel_centroids(cols, key), ref.astype(np.float32))
    seed = RNG.random(len(key)) < 0.01  # the voxels of 1% of the pixels, with all their points
    held = np.isin(voxels, key[seed & inside])
    np.testing.assert_array_equal(voxel_centroids(cols, key, seed), ref[held].astype(np.float32))
    assert 0 < held.sum() < len(voxels)
    assert voxel_centroids(cols, key, np.zeros(len(key), bool)).shape == (0, 3)
    # keys too large to pack with their index in one int64 (grids of 2^46 cells): argsort
    huge = np.where(inside, key.astype(np.int64) * 2**30, -1)
    np.testing.assert_array_equal(voxel_centroids(cols, huge), ref.astype(np.float32))
    with pytest.raises(ValueError, match="seed"):
        voxel_centroids(cols, key, seed[:-1])


def test_organized_voxel_grid_matches_open3d(clouds):
    o3d = pytest.importorskip("open3d")
    xyz = clouds["milk_cartoon_all_small_clorox.pcd"].xyz(finite=False).reshape(480, 640, 3)
    cols = columns(xyz)
    key, count = crop_cells(cols, CONFIG.crop_min, CONFIG.crop_max, CONFIG.voxel_size)
    ours = voxel_centroids(cols, key)
    pts = xyz.reshape(-1, 3)[key >= 0]
    assert count == len(pts) == 241407
    ref = np.asarray(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
        .voxel_down_sample(CONFIG.voxel_size)
        .points
    )
    # the same grid; but the Kinect's depth is quantized (1 mm steps here), so many points sit
    # exactly on a voxel boundary, and float32 (ours) and float64 (Open3D) rounding send some
    # of them to either side: a few percent of the centroids move, by less than half a voxel
    assert abs(len(ours) - len(ref)) <= 0.005 * len(ref)
    assert _match(ours, ref, 1e-4) > 0.9
    assert _match(ours, ref, 0.5 * CONFIG.voxel_size) > 0.98


def _scene(n_floor=6000, n_wall=9000, n_box=4000, noise=0.003):
    """A camera 1 m above a floor pitched 30 deg down, a larger wall behind, a box on the floor
    (20 cm cube, filled)."""
    rng = np.random.default_rng(5)
    pitch = np.radians(30.0)
    up = np.array([0.0, -np.cos(pitch), -np.sin(pitch)])  # world up in the optical frame
    ahead = np.array([0.0, -np.sin(pitch), np.cos(pitch)])  # horizontal, forward
    right = np.array([1.0, 0.0, 0.0])
    floor = -1.0 * up + rng.uniform(-1, 1, (n_floor, 1)) * right + rng.uniform(1.0, 2.5, (n_floor, 1)) * ahead
    wall = (
        2.6 * ahead + rng.uniform(-1.5, 1.5, (n_wall, 1)) * right + rng.uniform(-1.0, 1.5, (n_wall, 1)) * up
    )
    box = (
        -1.0 * up
        + 1.6 * ahead
        + rng.uniform(-0.1, 0.1, (n_box, 1)) * right
        + rng.uniform(0.0, 0.2, (n_box, 1)) * up
        + rng.uniform(-0.1, 0.1, (n_box, 1)) * ahead
    )
    pts = np.vstack([floor, wall, box]) + rng.normal(0, noise, (n_floor + n_wall + n_box, 3))
    return pts.astype(np.float32), up, ahead


def test_fit_plane_picks_the_support_not_the_larger_wall():
    pts, up, ahead = _scene()
    plane, inliers = fit_plane(pts, 0.015, 200, np.random.default_rng(0), CONFIG.plane_up, 45.0)
    assert abs(plane[:3] @ up) > 0.999
    assert plane[:3] @ up > 0 and plane[3] > 0  # up, towards the camera at the origin
    assert abs(plane[3] - 1.0) < 0.005  # the floor is 1 m below the camera
    assert inliers[:6000].mean() > 0.95 and inliers[6000:15000].mean() < 0.05
    wall, _ = fit_plane(pts, 0.015, 200, np.random.default_rng(0), CONFIG.plane_up, 90.0)
    assert abs(wall[:3] @ ahead) > 0.999  # any plane: the wall has more points
    with pytest.raises(ValueError, match="no plane within"):
        fit_plane(pts[6000:15000], 0.015, 100, np.random.default_rng(0), (1.0, 0.0, 0.0), 5.0)
    with pytest.raises(ValueError, match="needs 3 points"):
        fit_plane(pts[:2], 0.015, 10, np.random.default_rng(0))


def _tree_pairs(pts: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    pairs = cKDTree(pts.astype(np.float64)).query_pairs(radius, output_type="ndarray")
    pairs = pairs[np.lexsort(pairs.T[::-1])]
    return pairs, np.linalg.norm(pts[pairs[:, 0]].astype(float) - pts[pairs[:, 1]], axis=1)


@pytest.mark.parametrize("scene", ["uniform", "lattice", "blobs", "duplicates", "far", "one", "none"])
def test_radius_graph_equals_the_kd_tree_pairs(scene):
    # the C hash grid against scipy's kd-tree: the same pairs (first < second), the same distances
    pts = {
        "uniform": RNG.uniform(-0.5, 0.3, (3000, 3)),
        "lattice": np.stack(np.meshgrid(*[np.arange(-10, 10) * 0.0101] * 3), -1).reshape(-1, 3)
        + RNG.normal(0, 1e-3, (8000, 3)),  # voxel centroids: cells one radius wide hold several
        "blobs": np.vstack([RNG.normal(c, 0.01, (700, 3)) for c in ((0, 0, 1), (0.05, 0, 1), (2, -3, 9))]),
        "duplicates": np.repeat(RNG.uniform(0, 0.05, (200, 3)), 3, axis=0),
        "far": np.array([[-90.0, 0, 0], [90.0, 0, 0], [90.01, 0, 0], [0, 0, 0]]),
        "one": np.zeros((1, 3)),
        "none": np.zeros((0, 3)),
    }[scene].astype(np.float32)
    graph = radius_graph(pts, 0.02)
    assert graph.pairs.shape[0] == 2 and graph.pairs.dtype == np.int32
    order = np.lexsort(graph.pairs[::-1])
    want, distance = _tree_pairs(pts, 0.02)
    np.testing.assert_array_equal(graph.pairs.T[order], want)
    np.testing.assert_allclose(graph.distance[order], distance, atol=1e-7)
    if scene != "none":
        assert len(want) or scene == "one"


def test_radius_graph_includes_pairs_at_the_radius():
    pts = np.array([[0, 0, 0], [0.5, 0, 0], [0, 0, 0.75]], np.float32)  # exact in binary
    graph = radius_graph(pts, 0.5)
    assert graph.pairs.T.tolist() == [[0, 1]] and graph.distance.tolist() == [0.5]


def test_radius_graph_rejects_what_its_grid_cannot_hold():
    pts = RNG.uniform(0, 1, (100, 3)).astype(np.float32)
    bad = pts.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        radius_graph(bad, 0.02)
    with pytest.raises(ValueError, match="radius must be > 0"):
        radius_graph(pts, 0.0)
    with pytest.raises(ValueError, match="2\\^21"):
        radius_graph(np.array([[0, 0, 0], [100, 0, 0]], np.float32), 1e-5)
    with pytest.raises(ValueError, match="\\(N, 3\\)"):
        radius_graph(pts[:, :2], 0.02)


def test_neighbour_kernels_check_their_edges():
    from loadshare_ros.core import _target

    first, second = np.array([0, 1], np.int32), np.array([1, 5], np.int32)
    dist = np.ones(2, np.float32)
    with pytest.raises(IndexError):
        _target.nearest_sums(3, first, second, dist, 2)
    with pytest.raises(IndexError):
        _target.components(first, second, np.ones(3, bool))
    with pytest.raises(ValueError):
        _target.components(first, second[:1], np.ones(6, bool))
    with pytest.raises(ValueError):
        _target.nearest_sums(6, first, second, dist[:1], 2)
    with pytest.raises(ValueError, match="2\\^31"):  # sizes that would overflow the allocations
        _target.nearest_sums(2**62, first[:0], second[:0], dist[:0], 1)
    with pytest.raises(ValueError, match="4096"):
        _target.nearest_sums(6, first, second, dist, 2**40)
    with pytest.raises(IndexError):
        _target.neighbour_sums(first, second, np.ones((3, 2)), 2)
    with pytest.raises(ValueError, match="rows of k"):
        _target.neighbour_sums(first, second, np.ones((5, 2)), 4)


def test_kernels_refuse_buffers_of_another_type():
    """An array of another dtype is refused, not read as the kernel's (int64 edges would be read
    as twice as many int32 ones; float64 points as garbage float32s)."""
    from loadshare_ros.core import _target

    first, second = np.array([0, 1], np.int32), np.array([1, 2], np.int32)
    dist, keep = np.ones(2, np.float32), np.ones(3, bool)
    cols, key = [np.zeros(3, np.float32)] * 3, np.zeros(3, np.int64)
    with pytest.raises(TypeError, match="int32"):
        _target.nearest_sums(3, first.astype(np.int64), second, dist, 2)
    with pytest.raises(TypeError, match="float32"):
        _target.nearest_sums(3, first, second, dist.astype(np.float64), 2)
    with pytest.raises(TypeError, match="bool"):
        _target.components(first, second, keep.astype(np.uint8))
    with pytest.raises(TypeError, match="float64"):
        _target.neighbour_sums(first, second, np.ones((3, 2), np.float32), 2)
    with pytest.raises(TypeError, match="float32"):
        _target.radius_pairs(np.zeros((3, 3)), 0.1)
    with pytest.raises(TypeError, match="int64"):
        _target.voxel_centroids(*cols, key.astype(np.int32), keep)
    with pytest.raises(TypeError, match="bool"):
        _target.voxel_centroids(*cols, key, b"")
    with pytest.raises(TypeError, match="int32"):
        _target.components(b"\0" * 8, second, keep)
    with pytest.raises(ValueError, match="contiguous"):  # a strided view is not read as if it were
        _target.radius_pairs(np.zeros((3, 6), np.float32)[:, ::2], 0.1)
    with pytest.raises(ValueError, match="\\(N, 3\\)"):  # as the wrapper, the kernel checks the shape
        _target.radius_pairs(np.zeros((6, 2), np.float32), 0.1)
    # the accepted types still give the same results
    labels = np.frombuffer(_target.components(first, second, keep), np.int32)
    np.testing.assert_array_equal(labels, [0, 0, 0])


def test_neighbour_sums_are_the_adjacency_matrix_product():
    from loadshare_ros.core import _target

    graph = radius_graph(RNG.uniform(0, 0.1, (400, 3)).astype(np.float32), 0.02)
    values = RNG.normal(size=(400, 3))
    adjacency = coo_matrix((np.ones(graph.pairs.shape[1]), tuple(graph.pairs)), shape=(400, 400))
    sums = np.frombuffer(_target.neighbour_sums(graph.pairs[0], graph.pairs[1], values, 3)).reshape(400, 3)
    np.testing.assert_allclose(sums, (adjacency + adjacency.T) @ values, rtol=1e-12, atol=1e-12)


def test_mean_knn_distance_beyond_the_graphs_neighbours_is_the_trees():
    pts = RNG.normal(0, 0.02, (600, 3)).astype(np.float32)
    full = np.sort(np.linalg.norm(pts[:, None].astype(float) - pts[None], axis=2), axis=1)
    np.testing.assert_allclose(
        mean_knn_distance(radius_graph(pts, 0.02), 100), full[:, :100].mean(axis=1), atol=1e-7
    )


def test_outlier_mask_is_open3d_statistical_outlier_removal():
    pts = np.vstack([RNG.normal(0, 0.05, (2000, 3)), RNG.uniform(-1, 1, (40, 3))]).astype(np.float32)
    keep = outlier_mask(mean_knn_distance(radius_graph(pts, 0.02), 20), 1.0)
    # brute force: mean distance to the 20 nearest (the point itself included), mean + 1 std
    full = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    mean = np.sort(full, axis=1)[:, :20].mean(axis=1)
    np.testing.assert_array_equal(keep, mean < mean.mean() + mean.std(ddof=1))
    assert keep[:2000].mean() > 0.95 and keep[2000:].mean() < 0.2


def test_mean_knn_distance_from_the_graph_and_from_the_tree():
    # a dense blob (neighbours read from the graph's edges) and sparse points (kd-tree queries)
    pts = np.vstack([RNG.normal(0, 0.03, (1500, 3)), RNG.uniform(-1, 1, (50, 3))]).astype(np.float32)
    full = np.sort(np.linalg.norm(pts[:, None].astype(float) - pts[None], axis=2), axis=1)
    for radius, k in ((0.02, 10), (0.02, 1), (1e-6, 10), (1e-6, 5)):
        graph = radius_graph(pts, radius)
        np.testing.assert_allclose(mean_knn_distance(graph, k), full[:, :k].mean(axis=1), atol=1e-7)
    degree = np.bincount(radius_graph(pts, 0.02).pairs.reshape(-1), minlength=len(pts))
    assert (degree >= 9).sum() > 500 and (degree < 9).sum() > 50  # both paths ran
    few = pts[:4]  # k larger than the cloud: the mean over all of it
    np.testing.assert_allclose(
        mean_knn_distance(radius_graph(few, 1.0), 10),
        np.linalg.norm(few[:, None] - few[None], axis=2).mean(axis=1),
        atol=1e-7,
    )


def test_open3d_outlier_removal_agrees():
    o3d = pytest.importorskip("open3d")
    pts = np.vstack([RNG.normal(0, 0.05, (3000, 3)), RNG.uniform(-1, 1, (60, 3))])
    _, ind = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).remove_statistical_outlier(20, 1.0)
    keep = outlier_mask(mean_knn_distance(radius_graph(pts.astype(np.float32), 0.02), 20), 1.0)
    np.testing.assert_array_equal(np.flatnonzero(keep), np.sort(ind))


def _brute_clusters(pts, tol, keep):
    idx = np.flatnonzero(keep)
    dist = np.linalg.norm(pts[idx][:, None] - pts[idx][None], axis=2)
    pairs = np.argwhere(np.triu(dist <= tol, 1))
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(idx),) * 2)
    return idx, connected_components(g, directed=False)[1]


def test_euclidean_clusters_equal_radius_graph_components():
    # dense blobs, a chain of points 1.5 cm apart bridging two of them, scattered points
    blobs = [RNG.normal(c, 0.01, (400, 3)) for c in ((0, 0, 0), (0.3, 0, 0), (0, 0.5, 0))]
    chain = np.column_stack([np.arange(0.03, 0.28, 0.015), np.zeros(17), np.zeros(17)])
    pts = np.vstack(blobs + [chain, RNG.uniform(-1, 1, (100, 3))]).astype(np.float32)
    keep = RNG.random(len(pts)) > 0.02
    keep[1200:1217] = True  # the bridge stays
    labels = euclidean_clusters(radius_graph(pts, 0.02), 30, keep)
    idx, comp = _brute_clusters(pts, 0.02, keep)
    sizes = np.bincount(comp)
    assert np.all(labels[~keep] == -1)
    assert labels.max() + 1 == np.sum(sizes >= 30) == 2  # the bridged pair, and the third blob
    for c in np.flatnonzero(sizes >= 30):
        members = idx[comp == c]
        assert len(set(labels[members])) == 1 and labels[members[0]] >= 0
    assert np.sum(labels == 0) == np.sort(sizes)[-1] > 700  # label 0 is the largest: the pair
    assert np.all(labels[idx[sizes[comp] < 30]] == -1)
    keep[1205] = False  # cut the bridge: three clusters
    assert euclidean_clusters(radius_graph(pts, 0.02), 30, keep).max() == 2


def test_euclidean_clusters_of_one_size_rank_by_their_lowest_point():
    blob = RNG.normal(0, 0.005, (60, 3))
    pts = np.vstack([blob + (1, 0, 0), blob, blob + (0, 1, 0)]).astype(np.float32)
    order = RNG.permutation(len(pts))  # the cluster holding point 0 first, whatever the order
    labels = euclidean_clusters(radius_graph(pts[order], 0.02), 30)
    firsts = [np.flatnonzero(labels == label)[0] for label in range(3)]
    assert labels[0] == 0 and set(labels) == {0, 1, 2} and firsts == sorted(firsts)


def test_extract_target_on_a_synthetic_scene():
    pts, up, ahead = _scene()
    target = extract_target(pts, CONFIG)
    centre = target.points.mean(axis=0)
    truth = -1.0 * up + 1.6 * ahead + 0.1 * up
    assert np.linalg.norm(centre - truth) < 0.02
    assert 1000 < len(target.points) < 4000
    assert abs(target.plane[:3] @ target.foot + target.plane[3]) < 1e-9  # the foot is on the plane
    assert abs((centre - target.foot) @ target.plane[:3] - 0.1) < 0.02  # 10 cm below the centre
    assert set(target.timings) == {"crop", "voxel", "plane", "outliers", "cluster", "unstack", "total"}
    in_box = np.all((pts >= CONFIG.crop_min) & (pts < CONFIG.crop_max), axis=1)
    assert target.counts["crop"] == in_box.sum()
    counts = target.counts
    assert 0.25 * counts["crop"] < counts["plane_inliers"] < counts["crop"]  # the floor, not the wall
    # the band: every point a voxel above the plane can hold, far fewer than the cropped ones
    assert counts["above_plane"] <= counts["voxel"] <= counts["band"] < 0.8 * counts["crop"]
    again = extract_target(pts, CONFIG)
    np.testing.assert_array_equal(again.points, target.points)  # seeded: reproducible


def test_extract_target_errors():
    nan = np.full((48, 64, 3), np.nan, np.float32)
    with pytest.raises(TargetError, match="0 finite points") as info:
        extract_target(nan, CONFIG)
    assert info.value.stage == "crop" and info.value.counts["input"] == 48 * 64
    with pytest.raises(TargetError) as info:
        extract_target(np.zeros((0, 3), np.float32), CONFIG)
    assert info.value.stage == "crop"
    wall = _scene()[0][6000:15000]  # only a wall in view: no support plane
    with pytest.raises(TargetError, match="no support plane") as info:
        extract_target(wall, CONFIG)
    assert info.value.stage == "plane" and info.value.counts["crop"] > 0
    floor = _scene()[0][:6000]  # a floor and nothing on it
    with pytest.raises(TargetError, match="above the support plane") as info:
        extract_target(floor, CONFIG)
    assert info.value.stage == "cluster"


# office1 is left out: 1.8-5.4 m deep, its floor and desk lie beyond the crop box of a Kinect
# working at 1-3 m (test/data/real/README.md).
REAL = [
    "frame_20121214T142256.332395.pcd",
    "milk_cartoon_all_small_clorox.pcd",
    "mosd_test5.pcd",
    "mosd_test35.pcd",
    "table_scene_mug_stereo_textured.pcd",
]


@pytest.mark.parametrize("name", REAL)
def test_real_cloud_support_and_target(clouds, name):
    xyz = clouds[name].xyz(finite=False).reshape(480, 640, 3)
    target = extract_target(xyz, CONFIG)
    normal = target.plane[:3]
    # the table or floor: the camera looks down on it (SOURCES.md: normal about (0, -0.8, -0.6)),
    # and it holds most of the points (table 59-90%, floor 73-82% of the finite points)
    assert normal[1] < -0.65 and normal[2] < -0.5 and target.plane[3] > 0.3
    pts = clouds[name].xyz()
    assert np.mean(np.abs(pts @ normal + target.plane[3]) < CONFIG.plane_distance) > 0.5
    extent = target.points.max(axis=0) - target.points.min(axis=0)
    assert np.all(extent > 0.05) and np.all(extent < 0.7), extent  # object-sized
    height = target.points @ normal + target.plane[3]
    assert height.min() < 0.05  # it stands on the support


@pytest.mark.parametrize("range_m", [10.0, 30.0, 90.0])
def test_voxels_above_are_exact_for_centroids_at_the_cut_far_away(range_m):
    # a layer of points within 1 um of the cut height under the default plane.up, range_m ahead:
    # their float32 heights round by up to ~ulp(range), so a centroid can be above the cut while
    # its points compute below it; the seeds' margin must keep every such voxel
    rng = np.random.default_rng(5)
    n, distance = 20000, 0.015
    normal = np.array([0.0, -0.866, -0.5]) / np.linalg.norm([0.0, -0.866, -0.5])
    on_plane = np.array([0.0, 0.0, range_m])
    plane = np.append(normal, -normal @ on_plane)
    across = np.cross(normal, [1.0, 0.0, 0.0])
    offsets = rng.uniform(-0.3, 0.3, (n, 2))
    xyz = (
        on_plane
        + offsets[:, :1] * [1.0, 0.0, 0.0]
        + offsets[:, 1:] * across
        + (distance + rng.uniform(-1e-6, 1e-6, (n, 1))) * normal
    ).astype(np.float32)
    lo, hi = (-1.0, -60.0, 0.3), (1.0, 60.0, 100.0)
    cols = columns(xyz)
    inside = in_box(cols, lo, hi)
    grid = VoxelGrid.over(cols, inside, hi, 0.01)
    above, *_ = voxels_above(cols, inside, heights(cols, plane), plane, grid, distance)
    every = voxel_centroids(cols, np.where(inside, grid.keys(cols), -1))
    want = every[every @ plane[:3].astype(np.float32) + np.float32(plane[3]) >= distance]
    assert len(want) > 100
    np.testing.assert_array_equal(above, want)


def test_office1_with_its_cell_finds_the_floor_and_the_chair(clouds):
    # a room seen by a level camera: the cell's crop box and plane.up (config/office1.params.yaml)
    cell = yaml.safe_load((ROOT / "config" / "office1.params.yaml").read_text())
    config = from_params(CloudFilterConfig, cell["/**/cloud_filter"]["ros__parameters"])
    xyz = clouds["office1.pcd"].xyz(finite=False).reshape(480, 640, 3)
    target = extract_target(xyz, config)
    normal, offset = target.plane[:3], target.plane[3]
    assert normal @ (0.0, -1.0, 0.0) > np.cos(np.radians(10)) and 1.25 < offset < 1.45  # the floor
    extent = target.points.max(axis=0) - target.points.min(axis=0)
    assert np.all(extent > 0.05) and np.all(extent < 0.7), extent
    height = target.points @ normal + offset
    assert 0.3 < height.min() and height.max() < 1.0  # the office chair's seat and back (its base is black)
    finite = np.isfinite(xyz).all(axis=-1)
    near, _ = cKDTree(target.points).query(xyz[finite], distance_upper_bound=0.01)
    rows, cols = np.nonzero(finite)
    rows, cols = rows[near < 0.01], cols[near < 0.01]
    assert 380 < np.median(rows) < 440 and 170 < np.median(cols) < 230  # where the chair is in the image


def test_from_params_rejects_unknown_names():
    assert from_params(CloudFilterConfig, {"crop.max": [1.0, 1.0, 2.0]}).crop_max == (1.0, 1.0, 2.0)
    with pytest.raises(ValueError, match="unknown CloudFilterConfig parameters: crop.maxx"):
        from_params(CloudFilterConfig, {"crop.maxx": [1.0, 1.0, 2.0]})


def _labels_of(cloud, points: np.ndarray) -> np.ndarray:
    flat = cloud.data.reshape(-1)
    xyz = cloud.xyz(finite=False)
    finite = np.isfinite(xyz).all(axis=1)
    return flat["label"][finite][cKDTree(xyz[finite]).query(points)[1]]


@pytest.mark.parametrize("name", ["mosd_test5.pcd", "mosd_test35.pcd"])
def test_mosd_plane_inliers_are_the_table(clouds, name):
    cloud = clouds[name]
    target = extract_target(cloud.xyz(finite=False).reshape(480, 640, 3), CONFIG)
    xyz, labels = cloud.xyz(finite=False), cloud.data.reshape(-1)["label"]
    inside = (xyz >= CONFIG.crop_min).all(axis=1) & (xyz < CONFIG.crop_max).all(axis=1)
    on_plane = inside & (np.abs(xyz @ target.plane[:3] + target.plane[3]) < CONFIG.plane_distance)
    table = (labels >= 1) & (labels <= 9)
    assert table[on_plane].mean() >= 0.95
    assert on_plane[table & inside].mean() > 0.9  # and the table is on the plane


def test_mosd_test5_target_is_one_object(clouds):
    cloud = clouds["mosd_test5.pcd"]
    target = extract_target(cloud.xyz(finite=False).reshape(480, 640, 3), CONFIG)
    objects = _labels_of(cloud, target.points) // 10  # 20-29: object 2, 30-39: object 3...
    assert np.bincount(objects).max() >= 0.9 * len(objects)
    assert np.bincount(objects).argmax() == 2  # the larger cereal box


def test_mosd_test35_target_with_the_defaults_is_the_stack(clouds):
    # objects 2 (label 20) and 3 (label 30) touch (1.3 mm apart) and object 4 (label 40) is 1.4 cm
    # from object 3, within the default cluster.tolerance: one cluster; on the default 1 cm grid
    # the can and the jar together reach within 2 cm of the tin's outline, so unstack keeps it too
    cloud = clouds["mosd_test35.pcd"]
    target = extract_target(cloud.xyz(finite=False).reshape(480, 640, 3), CONFIG)
    unstacked = extract_target(
        cloud.xyz(finite=False).reshape(480, 640, 3), dataclasses.replace(CONFIG, cluster_unstack=True)
    )
    np.testing.assert_array_equal(unstacked.points, target.points)
    objects = _labels_of(cloud, target.points) // 10
    assert np.isin(objects, [2, 3, 4]).mean() > 0.98 and len(np.unique(objects)) == 3


SMALL = from_params(
    CloudFilterConfig,
    yaml.safe_load((ROOT / "config" / "small_objects.params.yaml").read_text())["/**/cloud_filter"][
        "ros__parameters"
    ],
)


@pytest.mark.parametrize(
    ("name", "label", "unstacked"), [("mosd_test5.pcd", 2, False), ("mosd_test35.pcd", 2, True)]
)
def test_mosd_target_with_the_small_objects_cell_is_one_object(clouds, name, label, unstacked):
    """config/small_objects.params.yaml: the target is >= 90% one object (the acceptance's
    threshold), on mosd_test35 the tin under the can (unstacked), and the plane is the table."""
    cloud = clouds[name]
    xyz = cloud.xyz(finite=False).reshape(480, 640, 3)
    target = extract_target(xyz, SMALL)
    objects = _labels_of(cloud, target.points) // 10
    assert np.bincount(objects).max() >= 0.9 * len(objects) and np.bincount(objects).argmax() == label
    whole = extract_target(xyz, dataclasses.replace(SMALL, cluster_unstack=False))
    if unstacked:
        assert len(whole.points) > 1.3 * len(target.points)
    else:
        np.testing.assert_array_equal(whole.points, target.points)
    np.testing.assert_allclose(whole.plane, target.plane)
    flat, labels = cloud.xyz(finite=False), cloud.data.reshape(-1)["label"]
    on_plane = np.abs(flat @ target.plane[:3] + target.plane[3]) < SMALL.plane_distance
    assert ((labels >= 1) & (labels <= 9))[on_plane].mean() >= 0.95


def _cylinder(radius: float, bottom: float, top: float, centre=(0.0, 0.0), step: float = 0.005) -> np.ndarray:
    """The side and the top of an upright cylinder, as points ``step`` apart (z up) [m]."""
    angles = np.arange(0, 2 * np.pi, step / radius)
    z = np.arange(bottom, top, step)
    side = np.stack(
        np.broadcast_arrays(radius * np.cos(angles)[:, None], radius * np.sin(angles)[:, None], z[None, :]),
        axis=-1,
    ).reshape(-1, 3)
    u, v = np.meshgrid(np.arange(-radius, radius, step), np.arange(-radius, radius, step))
    inside = u * u + v * v < radius * radius
    cap = np.stack([u[inside], v[inside], np.full(inside.sum(), top)], axis=1)
    return (np.concatenate([side, cap]) + [*centre, 0.0]).astype(np.float32)


def _box(lo, hi, step: float = 0.005) -> np.ndarray:
    """The faces of an axis-aligned box but its bottom, as points ``step`` apart [m]."""
    axes = [np.arange(a, b + step / 2, step) for a, b in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    on_face = np.isclose(grid, lo, atol=step / 4) | np.isclose(grid, hi, atol=step / 4)
    return grid[on_face[:, :2].any(axis=1) | on_face[:, 2] & np.isclose(grid[:, 2], hi[2])].astype(np.float32)


UP_Z = np.array([0.0, 0.0, 1.0, 0.0])
STACK = dataclasses.replace(CONFIG, voxel_size=0.005, cluster_tolerance=0.01)


def _unstacked(*objects: np.ndarray) -> list[int]:
    """How many points of each object the target keeps."""
    points = np.concatenate(objects)
    keep = unstack(radius_graph(points, STACK.cluster_tolerance), UP_Z, STACK)
    owner = np.repeat(np.arange(len(objects)), [len(o) for o in objects])
    return [int(np.count_nonzero(keep & (owner == i))) for i in range(len(objects))]


def test_unstack_separates_a_can_standing_on_a_tin():
    tin = _cylinder(0.09, 0.0, 0.05)
    can = _cylinder(0.04, 0.0525, 0.18, centre=(0.01, 0.0))  # 2.5 mm above: within the face's layer
    kept = _unstacked(tin, can)
    assert kept[0] == len(tin) and kept[1] < 0.05 * len(can)  # the tin, and the can's bottom ring
    # a taller can is the larger object: it becomes the target
    tall = _cylinder(0.04, 0.0525, 0.40, centre=(0.01, 0.0))
    kept = _unstacked(tin, tall)
    assert kept[0] == 0 and kept[1] > 0.97 * len(tall)
    # two cans on it: both stand on it
    left, right = (_cylinder(0.025, 0.0525, 0.15, centre=(c, 0.0)) for c in (-0.04, 0.04))
    kept = _unstacked(tin, left, right)
    assert kept[0] == len(tin) and kept[1] < 0.05 * len(left) and kept[2] < 0.05 * len(right)
    # a tin, a small can on it and a tall jar on the can: the can and the jar together outweigh the
    # tin, each alone does not: the target is the tin, the largest of the three
    small = _cylinder(0.045, 0.0525, 0.09)
    jar = _cylinder(0.02, 0.0925, 0.43)
    kept = _unstacked(tin, small, jar)
    assert len(small) + len(jar) > len(tin) > len(jar) > len(small)
    assert kept[0] == len(tin) and kept[1] < 0.2 * len(small) and kept[2] == 0
    # and a hand resting on the middle of a box's top (why cluster.unstack is off by default)
    box = _box((0.0, 0.0, 0.0), (0.3, 0.2, 0.15))
    hand = _box((0.11, 0.06, 0.1525), (0.19, 0.14, 0.19))
    kept = _unstacked(box, hand)
    assert kept[0] == len(box) and kept[1] < 0.2 * len(hand)


@pytest.mark.parametrize("tilt", [0.0, 3.0, 6.0, 15.0])
@pytest.mark.parametrize("lift", [0.0, 0.0012, 0.0025, 0.0037])
def test_unstack_whatever_the_lid_s_height_and_tilt(lift, tilt):
    # the lid anywhere between the grid's levels (a face is a patch, not a height bin), and the
    # stack tilted against the support (each face has its own plane)
    tin = _cylinder(0.09, 0.0, 0.05 + lift)
    can = _cylinder(0.04, 0.0525 + lift, 0.18, centre=(0.01, 0.0))
    a = np.radians(tilt)
    turn = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    kept = _unstacked((tin @ turn.T).astype(np.float32), (can @ turn.T).astype(np.float32))
    assert kept[0] == len(tin) and kept[1] < 0.05 * len(can)


def test_unstack_keeps_a_dome_whole():
    # a curved level face rises above its fitted plane: its crown is the face, not an object on it
    u, v = np.meshgrid(np.arange(-0.2, 0.2, 0.005), np.arange(-0.2, 0.2, 0.005))
    inside = u * u + v * v < 0.2**2
    dome = np.stack([u[inside], v[inside], np.sqrt(0.5**2 - u[inside] ** 2 - v[inside] ** 2) - 0.35], axis=1)
    assert _unstacked(dome.astype(np.float32)) == [len(dome)]


def test_unstack_keeps_an_object_standing_between_two_others():
    # a tall can on the table between two boxes, 1 cm from each: the boxes' tops are two faces,
    # and the can lies inside neither
    left, right = _box((-0.16, -0.08, 0.0), (-0.05, 0.08, 0.10)), _box((0.05, -0.08, 0.0), (0.16, 0.08, 0.10))
    can = _cylinder(0.04, 0.0, 0.30)
    assert _unstacked(left, right, can) == [len(left), len(right), len(can)]


def test_unstack_keeps_what_rises_from_a_face_s_edge():
    # a can flush with the tin's rim, a chair's back at the rear of its seat, a box's own top
    tin = _cylinder(0.09, 0.0, 0.05)
    flush = _cylinder(0.04, 0.0525, 0.18, centre=(0.05, 0.0))
    assert _unstacked(tin, flush) == [len(tin), len(flush)]
    seat = _box((-0.2, -0.2, 0.0), (0.2, 0.2, 0.08))
    back = _box((-0.2, 0.17, 0.085), (0.2, 0.2, 0.45))
    assert _unstacked(seat, back) == [len(seat), len(back)]
    box = _box((0.0, 0.0, 0.0), (0.3, 0.2, 0.15))
    assert _unstacked(box) == [len(box)]


@pytest.mark.parametrize(("tilt", "level"), [(0.0, True), (12.0, True), (30.0, False), (90.0, False)])
def test_level_points_by_their_surface_s_tilt(tilt, level):
    u, v = np.meshgrid(np.arange(-0.1, 0.1, 0.005), np.arange(-0.1, 0.1, 0.005))
    a = np.radians(tilt)
    patch = np.stack([u.ravel() * np.cos(a), v.ravel(), u.ravel() * np.sin(a)], axis=1)
    patch += RNG.normal(0.0, 0.0005, patch.shape)  # a Kinect's noise at 1 m, on voxel centroids
    found = level_points(radius_graph(patch.astype(np.float32), 0.012), UP_Z[:3], 20.0)
    inner = np.all(np.abs(np.c_[u.ravel(), v.ravel()]) < 0.08, axis=1)  # not the patch's border
    assert found[inner].all() if level else not found[inner].any()


@pytest.mark.parametrize("name", ["milk_cartoon_all_small_clorox.pcd", "frame_20121214T142256.332395.pcd"])
def test_voxels_above_equal_the_whole_grid_above_the_plane(clouds, name):
    """Voxelizing only the band that can hold a voxel above the plane gives the voxels above it
    that voxelizing every cropped point gives, for the plane found and for tilted ones."""
    xyz = clouds[name].xyz(finite=False).reshape(480, 640, 3)
    config = dataclasses.replace(CONFIG, crop_max=(1.5, 1.5, 2.0))
    cols = columns(xyz)
    key, _ = crop_cells(cols, config.crop_min, config.crop_max, config.voxel_size)
    every = voxel_centroids(cols, key)
    inside = in_box(cols, config.crop_min, config.crop_max)
    grid = VoxelGrid.over(cols, inside, config.crop_max, config.voxel_size)
    found = extract_target(xyz, config).plane
    for tilt in (0.0, 0.2, 0.5):
        normal = found[:3] + tilt * np.array([1.0, 0.0, 0.0])
        normal /= np.linalg.norm(normal)
        plane = np.append(normal, found[3])
        above, band, voxels = voxels_above(
            cols, inside, heights(cols, plane), plane, grid, config.plane_distance
        )
        expected = every[every @ plane[:3].astype(np.float32) + np.float32(plane[3]) >= config.plane_distance]
        assert len(above) == len(expected) > 100
        np.testing.assert_allclose(np.unique(above, axis=0), np.unique(expected, axis=0), atol=1e-6)
        assert band < 0.8 * inside.sum() and voxels < len(every)


def test_surface_sample_is_not_taken_over_by_far_points(clouds):
    """A crop box of +-100 m and a few hundred points pushed 20-60x farther along their rays: the
    sample keeps its size, the far points stay a small part of it, the plane stays the table."""
    xyz = clouds["milk_cartoon_all_small_clorox.pcd"].xyz(finite=False).reshape(-1, 3).copy()
    reference = extract_target(xyz.reshape(480, 640, 3), CONFIG)
    finite = np.flatnonzero(np.isfinite(xyz).all(axis=1))
    far = RNG.choice(finite, 300, replace=False)
    xyz[far] *= RNG.uniform(20, 60, (300, 1)).astype(np.float32)
    config = dataclasses.replace(CONFIG, crop_min=(-100.0, -100.0, 0.3), crop_max=(100.0, 100.0, 100.0))
    cols = columns(xyz)
    inside = in_box(cols, config.crop_min, config.crop_max)
    sample = surface_sample(cols, inside, 4096, np.random.default_rng(0))
    assert 0.4 * 4096 <= len(sample) <= 4096
    assert np.mean(np.linalg.norm(sample, axis=1) > 5.0) < 0.05
    target = extract_target(xyz.reshape(480, 640, 3), config)
    assert abs(target.plane[:3] @ reference.plane[:3]) > np.cos(np.radians(1.0))
    assert abs(target.plane[3] - reference.plane[3]) < 0.005
    assert abs(len(target.points) - len(reference.points)) < 0.05 * len(reference.points)


def test_surface_sample_spreads_over_the_floor_more_evenly_than_the_pixels():
    # a camera 1 m above a floor, looking 30 deg down: its pixels crowd the near floor
    f, pitch = 525.0, np.radians(30.0)
    u, v = np.meshgrid(np.arange(640) - 319.5, np.arange(480) - 239.5)
    rays = np.stack([u / f, v / f, np.ones_like(u)], axis=-1)
    up = np.array([0.0, -np.cos(pitch), -np.sin(pitch)])
    with np.errstate(divide="ignore"):
        t = 1.0 / -(rays @ up)  # floor: up . p = -1
    floor = np.where((t > 0)[..., None], rays * t[..., None], np.nan).astype(np.float32)
    cols = columns(floor)
    inside = in_box(cols, CONFIG.crop_min, CONFIG.crop_max)
    ahead = np.array([0.0, -np.sin(pitch), np.cos(pitch)])  # along the floor, away from the camera
    reach = floor.reshape(-1, 3)[inside] @ ahead
    middle = 0.5 * (reach.min() + reach.max())
    weighted = surface_sample(cols, inside, 4096, np.random.default_rng(1)) @ ahead
    assert np.mean(reach > middle) < 0.3  # the far half of the floor: a quarter of the pixels
    assert np.mean(weighted > middle) > 1.5 * np.mean(reach > middle)


def test_tiny_and_degenerate_clouds_raise_target_errors_only():
    """Random clouds of a few points on and above a floor, with any min_points: a TargetError
    or a target, never another exception (two points at one distance once emptied the clusters)."""
    rng = np.random.default_rng(7)
    floor = np.column_stack([rng.uniform(-0.5, 0.5, 400), np.full(400, 0.8), rng.uniform(1, 2, 400)])
    for trial in range(300):
        above = rng.uniform([-0.3, 0.5, 1.2], [0.3, 0.78, 1.8], (rng.integers(0, 6), 3))
        pts = np.vstack([floor, above]).astype(np.float32)
        config = dataclasses.replace(
            CONFIG, cluster_min_points=int(rng.integers(1, 4)), outlier_neighbors=int(rng.integers(2, 6))
        )
        try:
            extract_target(pts, config, seed=trial)
        except TargetError:
            pass
    two = np.vstack([floor, [[0.0, 0.7, 1.5], [0.0, 0.68, 1.5]]]).astype(np.float32)
    with pytest.raises(TargetError, match="no cluster"):
        extract_target(two, dataclasses.replace(CONFIG, cluster_min_points=2))


def test_depth_compressed_keeps_near_points_and_shrinks_far_depth_steps():
    tol, step = CONFIG.cluster_tolerance, CONFIG.cluster_depth_step
    z0 = np.sqrt(tol / (1.5 * step))
    near = np.array([[0.1, -0.2, 0.5], [0.3, 0.1, z0 - 1e-3]], np.float32)
    np.testing.assert_array_equal(depth_compressed(near, tol, step), near)
    for z in (2.2, 2.5, 3.0):
        q = step * z * z  # one depth step at z
        pair = np.array([[0.2, -0.1, z], [0.2, -0.1, z + q]], np.float32)
        out = depth_compressed(pair, tol, step)
        np.testing.assert_array_equal(out[:, :2], pair[:, :2])  # lateral distances unchanged
        assert (out[1, 2] - out[0, 2]) * 1.5 == pytest.approx(tol, rel=0.05)  # 1.5 steps: tol
    zs = np.linspace(0.5, 4.0, 50, dtype=np.float32)
    g = depth_compressed(np.column_stack([np.zeros_like(zs), np.zeros_like(zs), zs]), tol, step)[:, 2]
    assert np.all(np.diff(g) > 0)  # the order along a ray is kept
    np.testing.assert_array_equal(depth_compressed(near * 5, tol, 0.0), near * 5)


def slab(lo, hi, spacing: float = 0.01) -> np.ndarray:
    axes = [np.arange(a, b + 1e-9, spacing) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def test_beneath_takes_legs_under_the_top_not_what_stands_beside_or_above():
    # world z up = the support normal; a 0.6 x 0.4 top at 0.5 m, legs inset and cut from it
    top = slab((-0.3, -0.2, 0.49), (0.3, 0.2, 0.5))
    legs = [
        slab((sx * 0.24 - 0.02, sy * 0.14 - 0.02, 0.0), (sx * 0.24 + 0.02, sy * 0.14 + 0.02, 0.44))
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    beside = slab((0.45, -0.1, 0.0), (0.6, 0.1, 0.3))  # a box standing next to the table
    above = slab((-0.05, -0.05, 0.56), (0.05, 0.05, 0.62))  # floating above the top
    parts = [top, *legs, beside, above]
    points = np.concatenate(parts)
    labels = np.concatenate([np.full(len(part), i) for i, part in enumerate(parts)])
    plane = np.array([0.0, 0.0, 1.0, 0.0])
    kept = beneath(points, labels, plane, 0.02)
    assert np.all(kept[labels <= 4]) and not np.any(kept[labels >= 5])
    assert np.array_equal(beneath(points, np.where(labels == 0, 0, -1), plane, 0.02), labels == 0)


def test_a_far_table_keeps_its_legs_in_every_frame():
    """At 2.2 m the depth steps (1.5 cm) cut the top into bands and the legs from it: the target
    changed by 15-30% from frame to frame, the object never latched. Now it is the whole table."""
    from loadshare_ros.sim.scenes import FrameLayout, make_scene
    from loadshare_ros.sim.sequence import KINECT, ground_truth, simulate

    scene = make_scene("table_pose1", FrameLayout(3, 1, 1), ((0.0, -2.2, 1.3), (0.0, 0.0, 0.3)))
    model = dataclasses.replace(KINECT, noise_persistence=0.0)
    truth = ground_truth(scene, model, 1)
    frames = [f.xyz for f in simulate(scene, model, 1, range(3))]
    textbook = dataclasses.replace(
        CONFIG, cluster_depth_step=0.0, cluster_beneath=False, cluster_join_distance=0.0
    )
    for config, spread in ((CONFIG, 0.02), (textbook, None)):
        sizes = np.array([len(extract_target(xyz, config).points) for xyz in frames])
        if spread is None:
            assert sizes.max() > 1.1 * sizes.min()  # the failure this guards against
        else:
            assert sizes.max() <= (1 + spread) * sizes.min()
    target = extract_target(frames[0], CONFIG)
    top = next(p for p in truth["object"]["parts"] if p["name"] == "top")
    size = np.sort(np.ptp(target.points @ np.linalg.svd(target.points - target.points.mean(0))[2].T, axis=0))
    assert size[-1] == pytest.approx(top["size"][0], abs=0.03)  # the whole top, far side included
    assert size[-2] >= 0.45  # the legs' height (the top's width 0.55 lies across the view)


def test_touching_takes_a_hand_resting_on_the_target_not_a_neighbour():
    top = slab((-0.2, -0.15, 0.29), (0.2, 0.15, 0.3))
    hand = slab((-0.25, -0.04, 0.33), (-0.15, 0.04, 0.335))  # a palm's back 3 cm above the top
    neighbour = slab((0.45, -0.1, 0.0), (0.6, 0.1, 0.3))  # 25 cm away
    points = np.concatenate([top, hand, neighbour])
    labels = np.concatenate([np.full(len(top), 0), np.full(len(hand), 1), np.full(len(neighbour), 2)])
    joined = touching(points, labels, labels == 0, 0.05)
    assert np.all(joined[labels == 1]) and not np.any(joined[labels != 1])
    assert not touching(points, labels, labels == 0, 0.0).any()


def test_crop_box_and_up_in_the_arm_base_frame_give_the_same_target():
    """crop.frame base: one calibration (base_pose) instead of the camera-frame numbers. A box
    seen by the default camera, the base where bags/box.params.yaml puts it: the base frame's
    up (0, 0, 1) and a crop box around the work space in it give the camera-frame target."""
    from loadshare_ros.core.frames import pose_matrix
    from loadshare_ros.sim.scenes import make_scene
    from loadshare_ros.sim.sequence import KINECT, simulate

    cell = yaml.safe_load((ROOT / "bags" / "box.params.yaml").read_text())
    base_pose = tuple(cell["/**/arm_executor"]["ros__parameters"]["base_pose"])
    xyz = next(simulate(make_scene("box"), KINECT, 0, range(1))).xyz
    camera = extract_target(xyz, CloudFilterConfig())
    base = CloudFilterConfig(
        crop_frame="base",
        base_pose=base_pose,
        plane_up=(0.0, 0.0, 1.0),
        crop_min=(-2.0, -2.0, -0.2),
        crop_max=(2.0, 2.0, 1.5),
    )
    target = extract_target(xyz, base)
    assert abs(len(target.points) - len(camera.points)) <= 0.02 * len(camera.points)
    np.testing.assert_allclose(target.points.mean(axis=0), camera.points.mean(axis=0), atol=0.005)
    # the crop is in the base frame: a box below the object's top keeps only the floor
    pose = pose_matrix(base_pose)
    top = (camera.points @ pose[:3, :3] - pose[:3, :3].T @ pose[:3, 3])[:, 2].max()
    low = dataclasses.replace(base, crop_max=(2.0, 2.0, float(top) - 0.15))
    assert len(extract_target(xyz, low).points) < 0.5 * len(camera.points)
    with pytest.raises(ValueError, match="base_pose"):
        CloudFilterConfig(crop_frame="base", base_pose=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
