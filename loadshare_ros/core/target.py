"""Target extraction from a depth cloud: the paper's filter chain and its parameters.

crop box -> voxel grid -> RANSAC support plane (removed with everything beneath it) ->
statistical outlier removal -> Euclidean clustering -> the largest cluster is the target, with
the clusters that stand beneath it (``beneath``: legs cut from a top) and, with
``cluster.unstack``, the largest of the objects stacked in it (``unstack``).

Each stage has a module of its own: ``core.voxels`` (the crop box and the voxel grid),
``core.plane`` (the support plane), ``core.clusters`` (the radius graph, the outlier filter, the
clusters and those that join the target), ``core.unstack``; their C kernels are ``_target.c``.

Speed (a VGA Kinect frame at 30 Hz, one core) comes from an order of the stages that keeps the
result of the textbook chain: the support plane is found before the voxel grid, on a sample of
the cropped points (close to but not bit-equal to a plane fitted to the voxels); the grid is then
computed only where a voxel can lie above that plane (``voxels_above``), which gives the voxels
the whole grid has above it. The columns x, y, z are made contiguous once (``columns``), and the
outlier filter and the clustering share one radius graph.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np

from loadshare_ros.core.clusters import (
    beneath,
    depth_compressed,
    euclidean_clusters,
    mean_knn_distance,
    outlier_mask,
    radius_graph,
    touching,
)
from loadshare_ros.core.errors import ConfigError, LoadshareError
from loadshare_ros.core.frames import base_frame_param, base_pose_param, pose_matrix
from loadshare_ros.core.params import check_ranges, param
from loadshare_ros.core.plane import PLANE_SAMPLE, PlaneError, fit_plane, heights, surface_sample
from loadshare_ros.core.unstack import unstack
from loadshare_ros.core.voxels import VoxelGrid, columns, in_box, in_frame, voxels_above

CROP_FRAMES = ("cloud", "base")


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

    crop_min: tuple = param(
        (-1.5, -1.5, 0.3),
        "crop.min",
        "crop box lower corner in crop.frame (cloud: camera optical, x right, y down, z forward) [m]",
        -100.0,
        100.0,
    )
    crop_max: tuple = param(
        (1.5, 1.5, 3.0), "crop.max", "crop box upper corner in crop.frame [m]", -100.0, 100.0
    )
    crop_frame: str = param(
        "cloud",
        "crop.frame",
        "frame of crop.min, crop.max and plane.up: "
        "'cloud' (the camera's optical frame) or 'base' (the arm base, placed by "
        "base_frame or base_pose: one calibration for the cell)",
        choices=CROP_FRAMES,
    )
    base_pose: tuple = base_pose_param()
    base_frame: str = base_frame_param()
    voxel_size: float = param(0.01, "voxel_size", "voxel grid edge [m]", 1e-3, 0.5)
    plane_distance: float = param(
        0.015, "plane.distance", "RANSAC inlier distance to the support plane [m]", 1e-4, 0.5
    )
    plane_iterations: int = param(200, "plane.iterations", "RANSAC hypotheses", 1, 100000)
    plane_up: tuple = param(
        (0.0, -0.866, -0.5),
        "plane.up",
        "expected up direction in crop.frame "
        "(the optical frame of a camera pitched 30 deg down: (0, -cos 30, "
        "-sin 30); the base frame: (0, 0, 1)); only planes within "
        "plane.max_angle of it can be the support",
        -1.0,
        1.0,
    )
    plane_max_angle: float = param(
        45.0,
        "plane.max_angle",
        "largest angle between the support "
        "normal and plane.up [deg]: 45 takes floors and tables seen from "
        "a camera pitched 0-75 deg down, not walls; 90 accepts any plane",
        0.0,
        90.0,
    )
    outlier_neighbors: int = param(
        10,
        "outlier.neighbors",
        "neighbours of the statistical outlier filter (the point itself included, as Open3D)",
        2,
        500,
    )
    outlier_std_ratio: float = param(
        1.0,
        "outlier.std_ratio",
        "a point is an outlier when its mean neighbour distance exceeds the mean by this many std. dev.",
        0.0,
        100.0,
    )
    cluster_tolerance: float = param(
        0.02, "cluster.tolerance", "Euclidean clustering distance [m]; > voxel_size", 1e-3, 1.0
    )
    cluster_min_points: int = param(
        50, "cluster.min_points", "smallest cluster that can be the target [points]", 1, 1000000
    )
    cluster_unstack: bool = param(
        False,
        "cluster.unstack",
        "split the largest cluster into "
        "objects standing on each other, the target being the largest "
        "of them (a can on a tin; see core.unstack)",
    )
    cluster_depth_step: float = param(
        0.0032,
        "cluster.depth_step",
        "the camera's depth step at 1 m "
        "[m]; it grows as range^2 (a Kinect v1: z^2 / (8 f b), 3.2 mm "
        "at 1 m, 2 cm at 2.5 m). Where 1.5 steps exceed "
        "cluster.tolerance, depth differences count as that many "
        "tolerances; 0: a metric tolerance at every range",
        0.0,
        0.1,
    )
    cluster_join_distance: float = param(
        0.05,
        "cluster.join_distance",
        "a cluster that comes this "
        "close to the target joins it [m] (a hand resting on the "
        "object, seen from above: its back lies a hand's thickness "
        "above the surface); 0: only the clusters beneath",
        0.0,
        1.0,
    )
    cluster_beneath: bool = param(
        True,
        "cluster.beneath",
        "the target also takes the clusters "
        "that stand beneath it, seen from above (a table's or a stool's "
        "legs that a far camera's depth steps cut from the top)",
    )

    def __post_init__(self) -> None:
        check_ranges(self)
        if len(self.crop_min) != 3 or len(self.crop_max) != 3 or len(self.plane_up) != 3:
            raise ConfigError("crop.min, crop.max and plane.up must be 3-vectors")
        if not all(lo < hi for lo, hi in zip(self.crop_min, self.crop_max)):
            raise ConfigError(
                f"crop.min {self.crop_min} must be below crop.max {self.crop_max} on every axis"
            )
        if np.linalg.norm(self.plane_up) < 1e-6:
            raise ConfigError("plane.up must be a non-zero direction")
        pose_matrix(self.base_pose, "base_pose")
        if self.cluster_tolerance <= self.voxel_size:
            raise ConfigError(
                f"cluster.tolerance {self.cluster_tolerance} must exceed voxel_size "
                f"{self.voxel_size}, or neighbouring voxels never connect"
            )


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


def _support_plane(
    cols: list[np.ndarray],
    inside: np.ndarray,
    up: np.ndarray,
    config: CloudFilterConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """(4,) the support plane: RANSAC on a sample of the cropped points (``plane.fit_plane``).

    Raises:
        PlaneError: no plane within ``plane.max_angle`` of ``up``.
    """
    sample = surface_sample(cols, inside, PLANE_SAMPLE, rng)
    c = config
    plane, _ = fit_plane(sample, c.plane_distance, c.plane_iterations, rng, up, c.plane_max_angle)
    return plane


def _target_mask(
    above: np.ndarray, labels: np.ndarray, plane: np.ndarray, config: CloudFilterConfig
) -> np.ndarray:
    """Which of the voxels ``above`` the support are the target: the largest cluster (label 0),
    or the clusters standing beneath it (``cluster.beneath``), and the clusters touching it."""
    target = (
        beneath(above, labels, plane, config.cluster_tolerance) if config.cluster_beneath else labels == 0
    )
    return target | touching(above, labels, target, config.cluster_join_distance)


def _crop(
    cols: list[np.ndarray], config: CloudFilterConfig
) -> tuple[np.ndarray, np.ndarray, Sequence[float]]:
    """The crop box's mask over ``cols`` (x, y, z columns), ``plane.up`` and the voxel grid's
    upper corner, all in the cloud's frame (the box given in the base frame: ``crop.frame``)."""
    up = np.asarray(config.plane_up, dtype=float)
    if config.crop_frame != "base":
        return in_box(cols, config.crop_min, config.crop_max), up, config.crop_max
    base = pose_matrix(config.base_pose)
    inside = in_box(in_frame(cols, base), config.crop_min, config.crop_max)
    return inside, base[:3, :3] @ up, [col.max(where=inside, initial=-np.inf) for col in cols]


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

    def failed(stage: str, why: str) -> TargetError:  # with the counts and timings so far
        return TargetError(stage, why, counts, timings)

    cols = columns(xyz)
    inside, up, top = _crop(cols, config)
    counts["crop"] = int(np.count_nonzero(inside))
    lap("crop")
    if counts["crop"] < 3:
        raise failed(
            "crop", f"{counts['crop']} finite points in the crop box {config.crop_min}..{config.crop_max}"
        )
    rng = np.random.default_rng(seed)
    try:
        plane = _support_plane(cols, inside, up, config, rng)
    except PlaneError as exc:
        raise failed("plane", f"no support plane: {exc}") from None
    height = heights(cols, plane)
    counts["plane_inliers"] = int(np.count_nonzero(inside & (np.abs(height) < config.plane_distance)))
    lap("plane")
    grid = VoxelGrid.over(cols, inside, top, config.voxel_size)
    # the support and what lies beneath it (seen past its edge) cannot be the target
    above, counts["band"], counts["voxel"] = voxels_above(
        cols, inside, height, plane, grid, config.plane_distance
    )
    counts["above_plane"] = len(above)
    lap("voxel")
    if len(above) < config.cluster_min_points:
        raise failed(
            "cluster",
            f"{len(above)} voxels above the support plane, fewer than "
            f"cluster.min_points {config.cluster_min_points}",
        )
    # the outlier filter and the clustering see depth compressed beyond the range where the
    # camera's depth steps approach the tolerance
    graph = radius_graph(
        depth_compressed(above, config.cluster_tolerance, config.cluster_depth_step), config.cluster_tolerance
    )
    keep = outlier_mask(mean_knn_distance(graph, config.outlier_neighbors), config.outlier_std_ratio)
    counts["outliers_kept"] = int(keep.sum())
    lap("outliers")
    labels = euclidean_clusters(graph, config.cluster_min_points, keep)
    points = above[_target_mask(above, labels, plane, config)]
    lap("cluster")
    if config.cluster_unstack and len(points):
        # the cluster's own graph: cheaper than picking its pairs from the whole scene's
        points = points[unstack(radius_graph(points, config.cluster_tolerance), plane, config)]
    counts["target"] = len(points)
    lap("unstack")
    timings["total"] = 1000.0 * (clock[-1] - clock[0])
    if not len(points):
        raise failed(
            "cluster",
            f"no cluster of at least {config.cluster_min_points} points among {counts['outliers_kept']}",
        )
    centre = points.mean(axis=0, dtype=np.float64)
    foot = centre - (plane[:3] @ centre + plane[3]) * plane[:3]
    return Target(points, plane, foot, int(labels.max()) + 1, counts, timings)
