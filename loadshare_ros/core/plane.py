"""The RANSAC support plane of cloud_filter's chain (``core.target``).

The plane is found before the voxel grid, on a sample of the cropped points drawn with
probability growing as the squared range (``surface_sample``: a depth camera's points thin out as
1/range^2), close to but not bit-equal to a plane fitted to the voxels. RANSAC scores every
hypothesis at once on a random subsample and refines the best plane by least squares on its
inliers (``fit_plane``).
"""

from __future__ import annotations

import numpy as np

from loadshare_ros.core.errors import LoadshareError

PLANE_SAMPLE = 4096  # cropped points the support plane is fitted to: RANSAC scores on 512 of them


class PlaneError(LoadshareError):
    """No support plane among the points (``fit_plane``)."""


def surface_sample(
    cols: list[np.ndarray], inside: np.ndarray, size: int, rng: np.random.Generator
) -> np.ndarray:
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


def fit_plane(
    points: np.ndarray,
    distance: float,
    iterations: int,
    rng: np.random.Generator,
    up=(0.0, -1.0, 0.0),
    max_angle: float = 90.0,
    sample: int = 512,
    refine: int = 4096,
) -> tuple[np.ndarray, np.ndarray]:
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
        raise PlaneError(
            f"no plane within {max_angle} deg of up {up.round(3).tolist()} among {iterations} hypotheses"
        )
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
        q = p.take(index[:: max(1, len(index) // refine)], axis=0)
        centre = q.mean(axis=0)
        q -= centre
        normal = np.linalg.eigh(np.einsum("ij,ik->jk", q, q))[1][:, 0]
        offset = -normal @ centre
        if abs(normal @ up) < np.cos(np.radians(max_angle)) - 1e-9:
            raise PlaneError(
                f"the best plane within {max_angle} deg of up is tilted "
                f"{np.degrees(np.arccos(abs(normal @ up))):.0f} deg once fitted to its "
                f"{int(inliers.sum())} inliers"
            )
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
