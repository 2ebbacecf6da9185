"""The radius graph of cloud_filter's chain (``core.target``) and what is read from it: the
statistical outlier filter, the Euclidean clusters, and the clusters that join the largest one
(``beneath`` it, ``touching`` it).

The outlier filter and the clustering share one radius graph over the voxel centroids: the
clustering's edges hold the nearest neighbours of almost every point, a kd-tree is queried only
for the sparse rest. The graph's pairs, each point's nearest edges and the components come from
the C kernels of ``_target.c`` (a hash grid one radius wide, a union-find), which give the same
graph as a kd-tree's pair query in a tenth of its time.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from loadshare_ros.core import _target
from loadshare_ros.core.frames import frame_from_z

# beyond this many nearest neighbours, reading them from the radius graph's edges (k per edge)
# costs more than the kd-tree, and few points have that many within the clustering tolerance
MAX_GRAPH_NEIGHBOURS = 32
DEPTH_STEPS = 1.5  # depth steps that must fit in cluster.tolerance (see depth_compressed)
BENEATH_SHARE = 0.9  # a cluster with this share of its points under the target's footprint joins it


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
