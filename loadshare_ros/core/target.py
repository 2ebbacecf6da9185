"""Target extraction from a depth cloud: the paper's filter chain, one function per stage.

crop box -> voxel grid -> RANSAC support plane (removed with everything beneath it) ->
statistical outlier removal -> Euclidean clustering -> the largest cluster is the target, with
the clusters that stand beneath it (``beneath``: legs cut from a top) and, with
``cluster.unstack``, the largest of the objects stacked in it (``unstack``).

Speed (a VGA Kinect frame at 30 Hz, one core) comes from choices that keep the result of the
textbook chain:

- the support plane is found before the voxel grid, on a sample of the cropped points drawn
  with probability growing as the squared range (``surface_sample``: a depth camera's points
  thin out as 1/range^2), close to but not bit-equal to a plane fitted to the voxels. The grid is
  then computed only where a voxel can lie above that plane (``voxels_above``), on the same grid:
  for a given plane the voxels above it are exactly the whole grid's, and most of the floor or
  table below is never voxelized;
- the voxel grid sums the points per voxel key in a hash table (``_target.c``), and only the
  occupied voxels are sorted by key; the centroids are those of numpy's bincount, to the bit;
- the columns x, y, z are made contiguous once, every later pass runs on contiguous memory;
- RANSAC scores every hypothesis at once on a random subsample and refines the best plane by
  least squares on its inliers;
- the outlier filter and the clustering share one radius graph: the clustering's edges hold the
  nearest neighbours of almost every point, a kd-tree is queried only for the sparse rest. The
  graph's pairs, each point's nearest edges and the components come from the same C kernels
  (a hash grid one radius wide over the voxel centroids, a union-find), which give the same
  graph as a kd-tree's pair query in a tenth of its time.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from loadshare_ros.core import _target
from loadshare_ros.core.errors import ConfigError, LoadshareError
from loadshare_ros.core.frames import base_frame_param, base_pose_param, frame_from_z, pca_plane, pose_matrix
from loadshare_ros.core.params import check_ranges, param

PLANE_SAMPLE = 4096  # cropped points the support plane is fitted to: RANSAC scores on 512 of them
# beyond this many nearest neighbours, reading them from the radius graph's edges (k per edge)
# costs more than the kd-tree, and few points have that many within the clustering tolerance
MAX_GRAPH_NEIGHBOURS = 32
STACK_FACE_TILT = 20.0  # [deg] a face an object stands on: its normals this close to the support's
CROP_FRAMES = ("cloud", "base")
DEPTH_STEPS = 1.5  # depth steps that must fit in cluster.tolerance (see depth_compressed)
BENEATH_SHARE = 0.9  # a cluster with this share of its points under the target's footprint joins it


class PlaneError(LoadshareError):
    """No support plane among the points (``fit_plane``)."""


class TargetError(LoadshareError):
    """A cloud in which no target can be found; carries the stage counts reached so far.

    Attributes:
        stage: the stage that came up empty (``crop``, ``plane``, ``cluster``).
        counts: points left after each stage run.
        timings: milliseconds per stage run.
    """

    def __init__(self, stage: str, message: str, counts: dict, timings: dict) -> None:
        self.stage, self.counts, self.timings = stage, dict(counts), dict(timings)
        super().__init__(message)


@dataclasses.dataclass(frozen=True)
class CloudFilterConfig:
    """Parameters of the filter chain (``cloud_filter`` node, ``config/loadshare.yaml``)."""

    crop_min: tuple = param((-1.5, -1.5, 0.3), "crop.min", "crop box lower corner in crop.frame "
                            "(cloud: camera optical, x right, y down, z forward) [m]", -100.0, 100.0)
    crop_max: tuple = param((1.5, 1.5, 3.0), "crop.max", "crop box upper corner in crop.frame [m]",
                            -100.0, 100.0)
    crop_frame: str = param("cloud", "crop.frame", "frame of crop.min, crop.max and plane.up: "
                            "'cloud' (the camera's optical frame) or 'base' (the arm base, placed by "
                            "base_frame or base_pose: one calibration for the cell)", choices=CROP_FRAMES)
    base_pose: tuple = base_pose_param()
    base_frame: str = base_frame_param()
    voxel_size: float = param(0.01, "voxel_size", "voxel grid edge [m]", 1e-3, 0.5)
    plane_distance: float = param(0.015, "plane.distance", "RANSAC inlier distance to the support "
                                  "plane [m]", 1e-4, 0.5)
    plane_iterations: int = param(200, "plane.iterations", "RANSAC hypotheses", 1, 100000)
    plane_up: tuple = param((0.0, -0.866, -0.5), "plane.up", "expected up direction in crop.frame "
                            "(the optical frame of a camera pitched 30 deg down: (0, -cos 30, "
                            "-sin 30); the base frame: (0, 0, 1)); only planes within "
                            "plane.max_angle of it can be the support", -1.0, 1.0)
    plane_max_angle: float = param(45.0, "plane.max_angle", "largest angle between the support "
                                   "normal and plane.up [deg]: 45 takes floors and tables seen from "
                                   "a camera pitched 0-75 deg down, not walls; 90 accepts any plane",
                                   0.0, 90.0)
    outlier_neighbors: int = param(10, "outlier.neighbors", "neighbours of the statistical outlier "
                                   "filter (the point itself included, as Open3D)", 2, 500)
    outlier_std_ratio: float = param(1.0, "outlier.std_ratio", "a point is an outlier when its mean "
                                     "neighbour distance exceeds the mean by this many std. dev.",
                                     0.0, 100.0)
    cluster_tolerance: float = param(0.02, "cluster.tolerance", "Euclidean clustering distance [m]; "
                                     "> voxel_size", 1e-3, 1.0)
    cluster_min_points: int = param(50, "cluster.min_points", "smallest cluster that can be the "
                                    "target [points]", 1, 1000000)
    cluster_unstack: bool = param(False, "cluster.unstack", "split the largest cluster into "
                                  "objects standing on each other, the target being the largest "
                                  "of them (a can on a tin; see target.unstack)")
    cluster_depth_step: float = param(0.0032, "cluster.depth_step", "the camera's depth step at 1 m "
                                      "[m]; it grows as range^2 (a Kinect v1: z^2 / (8 f b), 3.2 mm "
                                      "at 1 m, 2 cm at 2.5 m). Where 1.5 steps exceed "
                                      "cluster.tolerance, depth differences count as that many "
                                      "tolerances; 0: a metric tolerance at every range", 0.0, 0.1)
    cluster_join_distance: float = param(0.05, "cluster.join_distance", "a cluster that comes this "
                                         "close to the target joins it [m] (a hand resting on the "
                                         "object, seen from above: its back lies a hand's thickness "
                                         "above the surface); 0: only the clusters beneath", 0.0, 1.0)
    cluster_beneath: bool = param(True, "cluster.beneath", "the target also takes the clusters "
                                  "that stand beneath it, seen from above (a table's or a stool's "
                                  "legs that a far camera's depth steps cut from the top)")

    def __post_init__(self) -> None:
        check_ranges(self)
        if len(self.crop_min) != 3 or len(self.crop_max) != 3 or len(self.plane_up) != 3:
            raise ConfigError("crop.min, crop.max and plane.up must be 3-vectors")
        if not all(lo < hi for lo, hi in zip(self.crop_min, self.crop_max)):
            raise ConfigError(f"crop.min {self.crop_min} must be below crop.max {self.crop_max} on "
                             "every axis")
        if np.linalg.norm(self.plane_up) < 1e-6:
            raise ConfigError("plane.up must be a non-zero direction")
        pose_matrix(self.base_pose, "base_pose")
        if self.cluster_tolerance <= self.voxel_size:
            raise ConfigError(f"cluster.tolerance {self.cluster_tolerance} must exceed voxel_size "
                             f"{self.voxel_size}, or neighbouring voxels never connect")


@dataclasses.dataclass(frozen=True)
class Target:
    """The result of the chain on one cloud.

    Attributes:
        points: (M, 3) float32 voxel centroids of the largest cluster [m].
        plane: (4,) float64 support plane (n, d): n . p + d = 0, unit n pointing up, away from
            the support, towards the camera side (d > 0 for a camera at the origin).
        foot: (3,) the foot of the target's centroid on the plane [m].
        clusters: number of clusters of at least ``cluster.min_points``.
        counts: points after each stage: ``input``, ``crop`` (points in the box),
            ``plane_inliers`` (points within plane.distance of it), ``band`` (points that can
            belong to a voxel above it: voxelized), ``voxel`` (their voxels), ``above_plane``,
            ``outliers_kept``, ``target`` (voxels).
        timings: milliseconds per stage (``crop``, ``plane``, ``voxel``, ``outliers``, ``cluster``,
            ``unstack``, ``total``).
    """

    points: np.ndarray
    plane: np.ndarray
    foot: np.ndarray
    clusters: int
    counts: dict
    timings: dict


def columns(xyz: np.ndarray) -> list[np.ndarray]:
    """The x, y, z coordinates of (..., 3) points as three contiguous (N,) float32 arrays.

    One strided read each: the stages after it run on contiguous memory (about ten times
    faster than on the interleaved layout of a PointCloud2).
    """
    return [np.ascontiguousarray(xyz[..., axis], dtype=np.float32).reshape(-1) for axis in range(3)]


def in_frame(cols: list[np.ndarray], pose: np.ndarray) -> list[np.ndarray]:
    """The columns of the points in a frame whose (4, 4) ``pose`` in the cloud frame is given:
    R^T (p - t), float32."""
    rot, t = pose[:3, :3].astype(np.float32), pose[:3, 3].astype(np.float32)
    shifted = [col - o for col, o in zip(cols, t)]
    return [sum(rot[k, j] * shifted[k] for k in range(3)) for j in range(3)]


def in_box(cols: list[np.ndarray], lo, hi) -> np.ndarray:
    """(N,) bool: lo <= p < hi on every axis (NaN compares false: outside)."""
    inside = None
    for col, low, high in zip(cols, lo, hi):
        ok = col >= np.float32(low)
        ok &= col < np.float32(high)
        inside = ok if inside is None else inside & ok
    return inside


@dataclasses.dataclass(frozen=True)
class VoxelGrid:
    """Open3D's voxel grid (voxel_down_sample) over a crop box: anchored half a voxel below the
    smallest coordinates of the points inside, so both give the same voxels.

    Attributes:
        origins: (3,) float32 grid origin [m].
        dims: (3,) cells per axis, up to the box's upper corner.
        voxel_size: cell edge [m].
    """

    origins: tuple
    dims: tuple
    voxel_size: float

    @classmethod
    def over(cls, cols: list[np.ndarray], inside: np.ndarray, hi, voxel_size: float) -> VoxelGrid:
        """The grid of the points ``inside`` (at least one) of a box whose upper corner is hi."""
        origins = tuple(np.float32(col.min(where=inside, initial=np.inf) - 0.5 * voxel_size)
                        for col in cols)
        scale = np.float32(1.0 / voxel_size)
        return cls(origins, tuple(int((np.float32(high) - o) * scale) + 2 for o, high in zip(origins, hi)),
                   voxel_size)

    def keys(self, cols: list[np.ndarray]) -> np.ndarray:
        """(N,) int32 (int64 for grids of 2^31 cells or more) voxel keys of points in the box;
        points outside get meaningless keys."""
        key_type = np.int32 if np.prod([float(d) for d in self.dims]) < 2**31 else np.int64
        scale = np.float32(1.0 / self.voxel_size)
        key = None
        for col, origin, dim in zip(cols, self.origins, self.dims):
            cell = col - origin
            cell *= scale
            with np.errstate(invalid="ignore"):  # NaN, inf outside the box cast to garbage
                q = cell.astype(key_type)
            key = q if key is None else key * dim + q
        return key


def crop_cells(cols: list[np.ndarray], lo, hi, voxel_size: float) -> tuple[np.ndarray, int]:
    """Crop box and voxel indices: the voxel key (``VoxelGrid``) of every point, -1 outside.

    A point is inside when lo <= p < hi; NaN, +-inf and huge values never are.

    Args:
        cols: ``columns(xyz)`` of N points [m] (raster order for an organized cloud).
        lo, hi: (3,) box corners [m].
        voxel_size: voxel edge [m].
    Returns:
        key: (N,) voxel keys, -1 outside the box; the number of points inside.
    """
    inside = in_box(cols, lo, hi)
    count = int(np.count_nonzero(inside))
    if not count:
        return np.full(len(inside), -1, dtype=np.int32), 0
    key = VoxelGrid.over(cols, inside, hi, voxel_size).keys(cols)
    key[~inside] = -1
    return key, count


def surface_sample(cols: list[np.ndarray], inside: np.ndarray, size: int,
                   rng: np.random.Generator) -> np.ndarray:
    """(M, 3) float32 points inside, M <= size (all of them when there are fewer), drawn with
    probability growing as their squared range from the origin, the camera of a cloud in its
    optical frame (as ``crop.*`` and ``plane.up`` assume): a depth camera's points thin out as
    1/range^2, so the sample spreads over the surfaces more evenly than the pixels do, closer to
    what the voxel grid's centroids would give (the incidence angle's thinning is not undone).

    Rejection sampling from a uniform pre-sample of 4 x size points, with the weights capped at
    its 90th percentile: a few points far beyond the rest (a large crop box, stray returns) cannot
    take the sample over, and at least 10% of the pre-sample (0.4 x size points) is accepted.
    """
    index = np.flatnonzero(inside)
    if len(index) > size:
        drawn = index.take(rng.integers(0, len(index), 4 * size))
        weight = sum(np.square(col.take(drawn)) for col in cols)
        cap = np.partition(weight, int(0.9 * len(weight)))[int(0.9 * len(weight))]
        index = drawn[rng.random(len(drawn), dtype=np.float32) * cap <= weight][:size]
    return np.stack([col.take(index) for col in cols], axis=1)


def voxel_centroids(cols: list[np.ndarray], key: np.ndarray, seed: np.ndarray | None = None) -> np.ndarray:
    """Centroids of the occupied voxels (sums per key in a hash table: ``_target.c``).

    Args:
        cols: ``columns(xyz)`` of N points [m].
        key: (N,) voxel keys of ``crop_cells``, -1 for points to leave out.
        seed: (N,) bool; only the voxels holding a seed point, with all their points. Default: all.
    Returns:
        (V, 3) float32 centroids, in the order of their voxel key.
    """
    seed = np.ascontiguousarray(() if seed is None else seed, dtype=bool)  # empty: every voxel
    keys, centroids = _target.voxel_centroids(*cols, key.astype(np.int64, copy=False), seed)
    keys = np.frombuffer(keys, np.int64)
    centroids = np.frombuffer(centroids, np.float32).reshape(-1, 3)
    bits = len(keys).bit_length()
    if len(keys) and keys.max() < 2 ** (63 - bits):
        # sort (key, voxel) pairs packed in one int64: a plain sort, several times faster than argsort
        packed = (keys << bits) | np.arange(len(keys))
        packed.sort()
        order = packed & ((1 << bits) - 1)
    else:
        order = np.argsort(keys)
    return centroids[order]


def voxel_grid(points: np.ndarray, voxel_size: float, lo=None, hi=None) -> np.ndarray:
    """Voxel grid filter: (V, 3) float32 centroids of the points in each occupied voxel.

    Args:
        points: (..., 3) float32 [m].
        voxel_size: voxel edge [m].
        lo, hi: crop box [m]; default: all finite points. The grid is anchored half a voxel
            below the smallest coordinates of the points kept.
    """
    cols = columns(np.asarray(points, dtype=np.float32))
    finite = np.isfinite(cols[0]) & np.isfinite(cols[1]) & np.isfinite(cols[2])
    if not finite.any():
        return np.zeros((0, 3), np.float32)
    # margins of a voxel: no point on the box's edges
    lo = [c[finite].min() - voxel_size for c in cols] if lo is None else lo
    hi = [c[finite].max() + voxel_size for c in cols] if hi is None else hi
    return voxel_centroids(cols, crop_cells(cols, lo, hi, voxel_size)[0])


def fit_plane(points: np.ndarray, distance: float, iterations: int, rng: np.random.Generator,
              up=(0.0, -1.0, 0.0), max_angle: float = 90.0,
              sample: int = 512, refine: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """RANSAC support plane, refined by least squares, oriented towards the camera side.

    Args:
        points: (N, 3) float32 [m].
        distance: inlier distance [m].
        iterations: hypotheses (three random points each), scored together on ``sample`` points.
        refine: inliers (evenly spread) of the least-squares refinement.
        rng: random generator (seeded by the caller for reproducible results).
        up: (3,) expected up direction; hypotheses tilted more than ``max_angle`` [deg] from it
            are rejected (90: any plane).
    Returns:
        plane (4,) float64 (n, d) with n . p + d = 0, |n| = 1, d >= 0 (the origin, where the
        camera is, on the positive side); inliers (N,) bool.
    Raises:
        PlaneError: fewer than 3 points, or no hypothesis within ``max_angle`` of ``up``.
    """
    n = len(points)
    if n < 3:
        raise PlaneError(f"a plane needs 3 points, the cloud has {n}")
    p = points.astype(np.float64, copy=False)
    tri = p.take(rng.integers(0, n, size=(iterations, 3)), axis=0)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    up = np.asarray(up, dtype=float) / np.linalg.norm(up)
    with np.errstate(invalid="ignore", divide="ignore"):
        normals /= norms[:, None]
        ok = (norms > 1e-12) & (np.abs(normals @ up) >= np.cos(np.radians(max_angle)) - 1e-9)
    if not ok.any():
        raise PlaneError(f"no plane within {max_angle} deg of up {up.round(3).tolist()} among "
                         f"{iterations} hypotheses")
    normals = normals[ok]
    offsets = -np.einsum("ij,ij->i", normals, tri[ok, 0])
    sub = (points if n <= sample else points.take(rng.integers(0, n, sample), axis=0)).astype(np.float32)
    # (sample, hypotheses) distances by broadcasting in float32: a BLAS product would start
    # threads, float64 temporaries would fault in fresh pages
    h = normals.astype(np.float32)
    dist = sub[:, :1] * h[:, 0] + offsets.astype(np.float32)
    dist += sub[:, 1:2] * h[:, 1]
    dist += sub[:, 2:] * h[:, 2]
    scores = (np.abs(dist, out=dist) < distance).sum(axis=0)
    normal, offset = normals[np.argmax(scores)], offsets[np.argmax(scores)]
    inliers = np.abs(p @ normal + offset) < distance
    for _ in range(2):  # least squares on (a few thousand of) the inliers, then re-select them
        index = np.flatnonzero(inliers)
        q = p.take(index[::max(1, len(index) // refine)], axis=0)
        centre = q.mean(axis=0)
        q -= centre
        normal = np.linalg.eigh(np.einsum("ij,ik->jk", q, q))[1][:, 0]
        offset = -normal @ centre
        if abs(normal @ up) < np.cos(np.radians(max_angle)) - 1e-9:
            raise PlaneError(f"the best plane within {max_angle} deg of up is tilted "
                             f"{np.degrees(np.arccos(abs(normal @ up))):.0f} deg once fitted to its "
                             f"{int(inliers.sum())} inliers")
        inliers = np.abs(p @ normal + offset) < distance
    if offset < 0 or (offset == 0 and normal @ up < 0):
        normal, offset = -normal, -offset
    return np.append(normal, offset), inliers


def heights(cols: list[np.ndarray], plane: np.ndarray) -> np.ndarray:
    """(N,) float32 signed distances [m] of ``columns`` points to a plane (n, d): n . p + d."""
    normal = plane[:3].astype(np.float32)
    height = cols[0] * normal[0]
    height += cols[1] * normal[1]
    height += cols[2] * normal[2]
    height += np.float32(plane[3])
    return height


def voxels_above(cols: list[np.ndarray], inside: np.ndarray, height: np.ndarray, plane: np.ndarray,
                 grid: VoxelGrid, distance: float) -> tuple[np.ndarray, int, int]:
    """The voxels of the points inside whose centroid lies at least ``distance`` above the plane:
    the same as voxelizing every point inside and keeping those, at a fraction of the cost.

    A voxel's points span at most ``voxel_size * (|nx| + |ny| + |nz|)`` along the normal, so
    all the points of such a voxel lie at least ``distance`` minus that span above the plane, and
    a voxel with a point lower than that has its centroid below ``distance``: only the points of
    that band are voxelized, and only the voxels holding a point at least ``distance`` high (the
    mean of heights is at most their maximum).

    Args:
        cols: ``columns`` of N points [m]; inside: (N,) bool, the points to voxelize.
        height: (N,) ``heights`` of the points; plane: (4,) (n, d) with unit n.
        grid: the voxel grid of the points inside; distance: least height of a centroid [m].
    Returns:
        (V, 3) float32 centroids above; the number of points of the band; the number of voxels
        computed (those holding a point at least ``distance`` high).
    """
    span = grid.voxel_size * float(np.abs(plane[:3]).sum())
    band = np.flatnonzero(inside & (height >= np.float32(distance - span)))
    band_cols = [col.take(band) for col in cols]
    # a centroid at least distance high needs a point at least that high (0.1 mm: float32
    # heights of points 100 m away round by 10 um); the exact test is the centroids' below
    voxels = voxel_centroids(band_cols, grid.keys(band_cols), height.take(band) >= distance - 1e-4)
    return (voxels[voxels @ plane[:3].astype(np.float32) + np.float32(plane[3]) >= distance],
            len(band), len(voxels))


@dataclasses.dataclass(frozen=True)
class RadiusGraph:
    """The pairs of points at most ``radius`` apart: the edges of Euclidean clustering, and the
    nearest neighbours of the outlier filter for every point with enough of them that close.

    Attributes:
        points: (N, 3) float32 [m].
        pairs: (2, P) int32 point indices, row 0 < row 1.
        distance: (P,) float32 pair distances [m].
    """

    points: np.ndarray
    pairs: np.ndarray
    distance: np.ndarray


def radius_graph(points: np.ndarray, radius: float) -> RadiusGraph:
    """Every pair of (N, 3) finite points [m] at most ``radius`` [m] apart, with its distance
    (computed in float64 from the float32 coordinates).

    Raises:
        ValueError: not (N, 3), non-finite points, or points spanning about 2^21 radii on an axis.
    """
    points = np.ascontiguousarray(points, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), not {points.shape}")
    first, second, distance = _target.radius_pairs(points, float(radius))
    pairs = np.stack([np.frombuffer(first, np.int32), np.frombuffer(second, np.int32)])
    return RadiusGraph(points, pairs, np.frombuffer(distance, np.float32))


def depth_compressed(points: np.ndarray, tolerance: float, depth_step: float) -> np.ndarray:
    """(N, 3) float32 points with their depth z mapped so that a depth step spans at most
    1 / DEPTH_STEPS of ``tolerance``: the clustering's space.

    A depth camera reports depth in steps of q(z) = depth_step z^2 (disparity quantisation);
    beyond z0, where DEPTH_STEPS q(z0) = tolerance, a surface seen at a grazing angle breaks into
    bands more than the tolerance apart. g(z) = z up to z0 and 2 z0 - z0^2 / z beyond (g' =
    z0^2 / z^2 = tolerance / (DEPTH_STEPS q)) keeps lateral distances and compresses depth.
    """
    points = np.ascontiguousarray(points, dtype=np.float32)
    if depth_step <= 0.0:
        return points
    z0 = np.float32(np.sqrt(tolerance / (DEPTH_STEPS * depth_step)))
    z = points[:, 2]
    far = z > z0
    if not far.any():
        return points
    out = points.copy()
    out[far, 2] = 2 * z0 - z0 * z0 / z[far]
    return out


def mean_knn_distance(graph: RadiusGraph, k: int) -> np.ndarray:
    """Mean distance of every point to its k nearest neighbours, itself included (Open3D's).

    A point with at least k - 1 neighbours within the graph's radius has its k - 1 nearest among
    them (any other point is farther than the radius): they are kept while its edges are read.
    The other points (sparse ones: outliers, thin parts) are queried in a kd-tree.

    Returns:
        (N,) float64 [m].
    """
    n = len(graph.points)
    if k < 2 or n < 2:  # only the point itself
        return np.zeros(n)
    if k - 1 <= MAX_GRAPH_NEIGHBOURS:
        sums, degree = _target.nearest_sums(n, graph.pairs[0], graph.pairs[1], graph.distance, k - 1)
        near = np.frombuffer(sums) / k
        sparse = np.flatnonzero(np.frombuffer(degree, np.int32) < k - 1)
    else:
        near, sparse = np.zeros(n), np.arange(n)
    if len(sparse):
        tree = cKDTree(graph.points, balanced_tree=False, compact_nodes=False)
        dist, _ = tree.query(graph.points[sparse], k=min(k, n))
        near[sparse] = dist.mean(axis=1)
    return near


def outlier_mask(mean_distance: np.ndarray, std_ratio: float) -> np.ndarray:
    """Statistical outlier removal (as Open3D's remove_statistical_outlier).

    Args:
        mean_distance: (N,) mean distance of each point to its k nearest neighbours [m]
            (``mean_knn_distance``).
        std_ratio: threshold in standard deviations above the mean of the mean distances.
    Returns:
        (N,) bool, True for the points kept (mean distance below mean + std_ratio * std).
    """
    if len(mean_distance) < 2:
        return np.ones(len(mean_distance), dtype=bool)
    return mean_distance < mean_distance.mean() + std_ratio * mean_distance.std(ddof=1)


def euclidean_clusters(graph: RadiusGraph, min_points: int, keep: np.ndarray | None = None) -> np.ndarray:
    """Connected components of the radius graph (points joined when at most its radius apart).

    Args:
        graph: ``radius_graph`` of the N points at the clustering tolerance.
        min_points: clusters smaller than this get label -1.
        keep: (N,) bool, the points to cluster (others get -1); default all.
    Returns:
        (N,) int labels: 0 for the largest cluster, 1 for the next... -1 for none; clusters of
        one size rank by their lowest point index.
    """
    n = len(graph.points)
    keep = np.ones(n, dtype=bool) if keep is None else np.ascontiguousarray(keep, dtype=bool)
    comp = np.frombuffer(_target.components(graph.pairs[0], graph.pairs[1], keep), np.int32)
    sizes = np.bincount(comp[keep], minlength=1)
    ranked = np.argsort(-sizes, kind="stable")
    rank = np.full(len(sizes), -1)
    big = sizes[ranked] >= min_points
    rank[ranked[big]] = np.arange(big.sum())
    return np.where(keep, rank[np.maximum(comp, 0)], -1)


def level_points(graph: RadiusGraph, up: np.ndarray, max_tilt: float) -> np.ndarray:
    """The points on surfaces within ``max_tilt`` [deg] of level (normal along ``up``).

    A point's neighbourhood (itself and its neighbours in the radius graph) spreads over a
    surface tilted by theta from level: its variance along ``up`` is sin^2 theta times half its
    total variance (an isotropic patch; a level edge counts as level). Seven sums per point, no
    eigen-decomposition: a cluster of a few thousand points takes a fraction of a millisecond.

    Returns:
        (N,) bool; False for points with fewer than two neighbours.
    """
    p = graph.points.astype(np.float64)
    p -= p.mean(axis=0)  # small coordinates: the variances below are differences of squares
    h = p @ up
    values = np.column_stack([np.ones(len(p)), h, h * h, p, np.einsum("ij,ij->i", p, p)])
    sums = np.frombuffer(_target.neighbour_sums(graph.pairs[0], graph.pairs[1], values, 7),
                         np.float64).reshape(-1, 7) + values  # the neighbourhood holds the point
    count = sums[:, 0]
    mean = sums[:, 1:] / count[:, None]
    var_up = mean[:, 1] - mean[:, 0] ** 2
    var_all = mean[:, 5] - np.einsum("ij,ij->i", mean[:, 2:5], mean[:, 2:5])
    return (count >= 3) & (var_up < np.sin(np.radians(max_tilt)) ** 2 * var_all / 2)


def beneath(points: np.ndarray, labels: np.ndarray, plane: np.ndarray, cell: float) -> np.ndarray:
    """The clusters that stand beneath the largest one, seen from above: a table's legs.

    Far from a depth camera, the gap between a table top and the legs set in under it exceeds the
    clustering distance (the depth step grows as range^2), so a leg joins the top's cluster in
    one frame and not in the next. A cluster whose points lie, seen along the support normal,
    within the largest cluster's footprint (cells ``cell`` wide, grown by one) and no higher
    than its top is part of the same object.

    Args:
        points: (N, 3) points [m]; labels: (N,) their clusters (0 the largest, -1 none).
        plane: (4,) the support plane (unit normal up).
    Returns:
        (N,) bool: the largest cluster and those beneath it (BENEATH_SHARE of their points).
    """
    target = labels == 0
    if labels.max(initial=-1) < 1:
        return target
    n = plane[:3]
    uv = points @ frame_from_z(n)[:, :2]
    cells = np.floor(uv / cell).astype(np.int64)
    key = (cells[:, 0] << 32) + cells[:, 1]  # |cells| < 2^31: a footprint is never 2^31 cells wide
    shifts = np.array([(i << 32) + j for i in (-1, 0, 1) for j in (-1, 0, 1)], dtype=np.int64)
    footprint = np.unique((np.unique(key[target])[:, None] + shifts).ravel())
    under = np.isin(key, footprint, assume_unique=False)
    height = points @ n
    lower = height <= height[target].max()
    others = labels >= 1
    size = np.bincount(labels[others], minlength=labels.max() + 1)
    inside = np.bincount(labels[others & under & lower], minlength=len(size))
    # nearly all its points: a leg's noise may stray a cell past the top's edge
    whole = np.flatnonzero((size > 0) & (inside >= BENEATH_SHARE * size))  # size[0] = 0: never 0
    return target | np.isin(labels, whole)


def touching(points: np.ndarray, labels: np.ndarray, target: np.ndarray, distance: float) -> np.ndarray:
    """(N,) bool: the points of the clusters (labels >= 0) outside ``target`` that come within
    ``distance`` [m] of it: a hand on the object whose back, seen from above, is its own cluster."""
    others = (labels >= 0) & ~target
    if distance <= 0.0 or not others.any() or not target.any():
        return np.zeros(len(points), dtype=bool)
    near, _ = cKDTree(points[target]).query(points[others], distance_upper_bound=distance)
    close = np.unique(labels[others][np.isfinite(near)])
    return others & np.isin(labels, close)


def _inside_margin(outline: np.ndarray, uv: np.ndarray) -> float:
    """How far the (M, 2) points lie inside the convex hull of the (K, 2) outline points at the
    least [m]: negative when one lies outside."""
    try:
        edges = ConvexHull(outline).equations  # e . x + c <= 0 inside
    except QhullError:  # a flat or tiny outline holds nothing
        return -np.inf
    return float(-(uv @ edges[:, :2].T + edges[:, 2]).max())


def unstack(graph: RadiusGraph, plane: np.ndarray, config: CloudFilterConfig) -> np.ndarray:
    """The largest object of a cluster that may be a stack of objects standing on each other.

    A face is a connected patch of at least ``cluster.min_points`` level points (``level_points``:
    surfaces within ``STACK_FACE_TILT`` of the support's plane), with its own fitted plane. An
    object stands on a face when it is a connected piece above that plane and lies, seen from
    above, at least ``cluster.tolerance`` inside the face's outline: a can on a tin, not a
    chair's back rising from the edge of its seat, nor an object standing on the table between
    two others. Such pieces and what lies beneath are told apart, and each part again, until no
    object stands on another: the largest of those objects is the target.

    Args:
        graph: the radius graph of the cluster's points at ``cluster.tolerance``.
        plane: (4,) the support plane.
    Returns:
        (N,) bool: the points of the largest object.
    """
    n, v, margin = plane[:3], config.voxel_size, config.cluster_tolerance
    p = graph.points.astype(np.float64)
    flat = level_points(graph, n, STACK_FACE_TILT)

    def parts(keep: np.ndarray) -> list[np.ndarray]:
        """The points of ``keep`` split at the first face something stands on (or all of it)."""
        faces = euclidean_clusters(graph, max(config.cluster_min_points, 3), keep & flat)
        for k in range(faces.max(initial=-1) + 1):
            face = faces == k
            centre, normal = pca_plane(p[face].T)  # the face's own plane
            normal = normal if normal @ n > 0 else -normal
            if normal @ n < np.cos(np.radians(STACK_FACE_TILT)):  # a level edge, not a face
                continue
            # heights and the view from above in the face's frame: what stands on a tilted
            # face leans with it
            height, uv = (p - centre) @ normal, (p - centre) @ frame_from_z(normal)[:, :2]
            labels = euclidean_clusters(graph, config.cluster_min_points, keep & ~face & (height > v))
            lo, hi = uv[face].min(axis=0) + margin, uv[face].max(axis=0) - margin
            pieces = [labels == j for j in range(labels.max() + 1)]
            # what is not within the face's bounds cannot be within its outline (the hull costs more)
            pieces = [m for m in pieces if np.all((uv[m].min(axis=0) >= lo) & (uv[m].max(axis=0) <= hi))]
            standing = [m for m in pieces if _inside_margin(uv[face], uv[m]) >= margin]
            if standing:
                return [keep & ~np.any(standing, axis=0), *standing]
        return [keep]

    objects, todo = [], [np.ones(len(p), dtype=bool)]
    while todo:  # each split leaves smaller parts (a face stays with what lies beneath)
        split = parts(todo.pop())
        if len(split) == 1:
            objects += split
        else:
            todo += split
    return max(objects, key=np.count_nonzero)


def extract_target(xyz: np.ndarray, config: CloudFilterConfig, seed: int = 0) -> Target:
    """The whole chain on one cloud.

    Args:
        xyz: (H, W, 3) organized or (N, 3) float32 coordinates [m]; NaN/inf allowed (dropped).
        config: the chain's parameters.
        seed: seed of the RANSAC generator (the same cloud gives the same target).
    Returns:
        the target, its support plane and per-stage counts and timings.
    Raises:
        TargetError: no point in the crop box, no support plane, or no cluster big enough.
    """
    counts, timings = {"input": int(np.prod(xyz.shape[:-1]))}, {}
    clock = [time.perf_counter()]

    def lap(stage: str) -> None:
        clock.append(time.perf_counter())
        timings[stage] = 1000.0 * (clock[-1] - clock[-2])

    cols = columns(xyz)
    up = np.asarray(config.plane_up, dtype=float)
    if config.crop_frame == "base":
        base = pose_matrix(config.base_pose)
        up = base[:3, :3] @ up
        inside = in_box(in_frame(cols, base), config.crop_min, config.crop_max)
        top = [col.max(where=inside, initial=-np.inf) for col in cols]  # the grid's upper corner
    else:
        inside = in_box(cols, config.crop_min, config.crop_max)
        top = config.crop_max
    counts["crop"] = int(np.count_nonzero(inside))
    lap("crop")
    if counts["crop"] < 3:
        raise TargetError("crop", f"{counts['crop']} finite points in the crop box "
                          f"{config.crop_min}..{config.crop_max}", counts, timings)
    rng = np.random.default_rng(seed)
    try:
        plane, _ = fit_plane(surface_sample(cols, inside, PLANE_SAMPLE, rng), config.plane_distance,
                             config.plane_iterations, rng, up, config.plane_max_angle)
    except PlaneError as exc:
        raise TargetError("plane", f"no support plane: {exc}", counts, timings) from None
    height = heights(cols, plane)
    counts["plane_inliers"] = int(np.count_nonzero(inside & (np.abs(height) < config.plane_distance)))
    lap("plane")
    grid = VoxelGrid.over(cols, inside, top, config.voxel_size)
    # the support and what lies beneath it (seen past its edge) cannot be the target
    above, counts["band"], counts["voxel"] = voxels_above(cols, inside, height, plane, grid,
                                                          config.plane_distance)
    counts["above_plane"] = len(above)
    lap("voxel")
    if len(above) < config.cluster_min_points:
        raise TargetError("cluster", f"{len(above)} voxels above the support plane, fewer than "
                          f"cluster.min_points {config.cluster_min_points}", counts, timings)
    # the outlier filter and the clustering see depth compressed beyond the range where the
    # camera's depth steps approach the tolerance
    graph = radius_graph(depth_compressed(above, config.cluster_tolerance, config.cluster_depth_step),
                         config.cluster_tolerance)
    keep = outlier_mask(mean_knn_distance(graph, config.outlier_neighbors), config.outlier_std_ratio)
    counts["outliers_kept"] = int(keep.sum())
    lap("outliers")
    labels = euclidean_clusters(graph, config.cluster_min_points, keep)
    target = (beneath(above, labels, plane, config.cluster_tolerance) if config.cluster_beneath
              else labels == 0)
    points = above[target | touching(above, labels, target, config.cluster_join_distance)]
    lap("cluster")
    if config.cluster_unstack and len(points):
        # the cluster's own graph: cheaper than picking its pairs from the whole scene's
        points = points[unstack(radius_graph(points, config.cluster_tolerance), plane, config)]
    counts["target"] = len(points)
    lap("unstack")
    timings["total"] = 1000.0 * (clock[-1] - clock[0])
    if not len(points):
        raise TargetError("cluster", f"no cluster of at least {config.cluster_min_points} points "
                          f"among {counts['outliers_kept']}", counts, timings)
    centre = points.mean(axis=0, dtype=np.float64)
    foot = centre - (plane[:3] @ centre + plane[3]) * plane[:3]
    return Target(points, plane, foot, int(labels.max()) + 1, counts, timings)
