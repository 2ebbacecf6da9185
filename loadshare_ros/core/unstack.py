"""Unstacking for cloud_filter's chain (``core.target``, ``cluster.unstack``): the largest of the
objects standing on each other in one cluster (a can on a tin)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from loadshare_ros.core import _target
from loadshare_ros.core.clusters import RadiusGraph, euclidean_clusters
from loadshare_ros.core.frames import frame_from_z, pca_plane

if TYPE_CHECKING:  # target imports this module
    from loadshare_ros.core.target import CloudFilterConfig

STACK_FACE_TILT = 20.0  # [deg] a face an object stands on: its normals this close to the support's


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
    sums = (
        np.frombuffer(_target.neighbour_sums(graph.pairs[0], graph.pairs[1], values, 7), np.float64).reshape(
            -1, 7
        )
        + values
    )  # the neighbourhood holds the point
    count = sums[:, 0]
    mean = sums[:, 1:] / count[:, None]
    var_up = mean[:, 1] - mean[:, 0] ** 2
    var_all = mean[:, 5] - np.einsum("ij,ij->i", mean[:, 2:5], mean[:, 2:5])
    return (count >= 3) & (var_up < np.sin(np.radians(max_tilt)) ** 2 * var_all / 2)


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
