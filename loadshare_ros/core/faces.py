"""Rectangular faces of a partial object cloud (the first half of the EGA pre-planner).

The object's cloud is cut into planes by repeated RANSAC: each round fits the plane with the most
points within ``plane_distance`` among the points not yet assigned, refines it by PCA (total
least squares) and removes its points. A plane's points are split into connected patches on a
grid in the plane (co-planar faces of different parts, e.g. two table legs, are separate faces).
Each patch is refined by PCA again, its points (plus the points of the whole cloud within the
band over the patch, which earlier planes took at the shared edges) projected onto the plane and
enclosed by the minimum-area rectangle: one side of that rectangle is collinear with an edge of
the 2-D convex hull (Freeman & Shapira 1975), so the rotating-calipers sweep over the hull edges
finds it. A patch is rejected when it has fewer than ``min_points``, fills too little of its
rectangle, bends (the quadric fitted to it sags by more than ``plane_distance``, or curves
with a radius under 0.5 m: spheres, cylinders) or is the support plane.

Frames: everything in the cloud's frame (camera optical frame: the camera at the origin).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError, cKDTree

# Rejection reasons of patches, in the order they are tested (diagnostics count each).
FACE_REJECTIONS = ("too_few_points", "curved", "degenerate", "poorly_filled", "support_plane")

_SUPPORT_ANGLE_COS = np.cos(np.radians(15.0))  # a patch this parallel to the support and...
_SUPPORT_OFFSET = 2.0                          # ...within this many plane_distance of it is the support
_NEIGHBOURS = 16  # neighbours of an anchor point for its local normal
_SCORE_POINTS = 512  # hypotheses are scored on a random subset of this many remaining points
_ANCHORS = 384  # points whose local planes are RANSAC hypotheses
_MIN_RADIUS = 0.5  # [m] a patch whose quadric bends tighter than this radius is curved
_FIT_POINTS = 800
_TRIM = 0.005  # fraction of a face's points beyond each side of its rectangle


class FaceError(ValueError):
    """A cloud the face fitting cannot work on (too few finite points).

    Attributes:
        reason: what is wrong.
        n_points: finite points received.
    """

    def __init__(self, reason: str, n_points: int) -> None:
        self.reason = reason
        self.n_points = n_points
        super().__init__(f"{reason} ({n_points} finite points)")


@dataclasses.dataclass(frozen=True)
class Face:
    """A rectangular face of the object.

    Attributes:
        centre: (3,) centre of the rectangle, on the fitted plane [m].
        normal: (3,) outward unit normal, pointing to the camera's side of the plane.
        axes: (2, 3) unit side directions, ``axes[0]`` along the longer side,
            ``cross(axes[0], axes[1]) == normal``.
        lengths: (2,) side lengths along ``axes`` [m], ``lengths[0] >= lengths[1]``.
        fill: fraction of the rectangle's grid cells that hold points, in [0, 1].
        rms: RMS distance of the patch's points to the plane [m].
        indices: (M,) indices (into the input points) of the points in the face's region.
    """

    centre: np.ndarray
    normal: np.ndarray
    axes: np.ndarray
    lengths: np.ndarray
    fill: float
    rms: float
    indices: np.ndarray

    def local(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) coordinates of points (N, 3) along (axes[0], axes[1], normal) from the centre."""
        return (np.asarray(points, dtype=float) - self.centre) @ np.vstack([self.axes, self.normal]).T

    def corners(self) -> np.ndarray:
        """(4, 3) rectangle corners, counter-clockwise seen from outside [m]."""
        half = self.axes * (self.lengths[:, None] / 2)
        return self.centre + np.array([-half[0] - half[1], half[0] - half[1], half[0] + half[1],
                                       -half[0] + half[1]])


@dataclasses.dataclass(frozen=True)
class FaceFit:
    """The faces of one cloud and what was rejected.

    Attributes:
        faces: accepted faces, largest first.
        rejected: count of rejected patches by reason (keys: ``FACE_REJECTIONS``).
        planes: RANSAC planes extracted.
        spacing: the cloud's typical point spacing [m] (median nearest-neighbour distance).
    """

    faces: tuple[Face, ...]
    rejected: dict[str, int]
    planes: int
    spacing: float


def fit_faces(points: np.ndarray, plane_distance: float = 0.01, min_points: int = 50,
              min_fill: float = 0.6, max_planes: int = 16, iterations: int = 128,
              support: tuple[np.ndarray, np.ndarray] | None = None,
              viewpoint: tuple[float, float, float] = (0.0, 0.0, 0.0), seed: int = 0) -> FaceFit:
    """The rectangular faces of an object's partial cloud.

    Args:
        points: (N, 3) float32 object points [m]; non-finite rows are dropped.
        plane_distance: RANSAC inlier band half-width [m].
        min_points: fewest points of an accepted face.
        min_fill: smallest fill ratio of an accepted face.
        max_planes: RANSAC rounds at most.
        iterations: plane hypotheses per round.
        support: (point (3,), unit normal (3,) pointing up) of the support plane, or None. Its
            plane is never a face and points more than ``plane_distance`` below it are ignored.
        viewpoint: (3,) the sensor position (outward normals point to its side) [m].
        seed: seed of the RANSAC sampling (the result is deterministic for one seed).
    Returns:
        The faces, with rejection counts.
    Raises:
        FaceError: fewer than ``min_points`` finite points (above the support).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    keep = np.all(np.isfinite(pts), axis=1)
    if support is not None:
        s_point, s_normal = (np.asarray(v, dtype=float).reshape(3) for v in support)
        support = (s_point, s_normal / np.linalg.norm(s_normal))
        keep &= (pts - s_point) @ support[1] > -plane_distance
    index = np.flatnonzero(keep)
    pts = pts[index]
    if len(pts) < max(min_points, 3):
        raise FaceError(f"too few points for face fitting (need {max(min_points, 3)})", len(pts))
    rng = np.random.default_rng(seed)
    anchors = rng.choice(len(pts), min(len(pts), _ANCHORS), replace=False)
    dist, nbrs = cKDTree(pts, balanced_tree=False, compact_nodes=False).query(
        pts[anchors], k=min(_NEIGHBOURS, len(pts)))
    spacing = float(np.median(dist[:, 1]))
    # Cells of twice the point spacing keep a patch connected through sensor noise and holes
    # of one missing point, yet separate parts a few centimetres apart.
    cell = max(2.0 * spacing, 0.5 * plane_distance)
    local = pts[nbrs] - pts[nbrs].mean(axis=1, keepdims=True)
    anchor_normals = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))[1][:, :, 0]

    remaining = np.ones(len(pts), dtype=bool)
    rejected = dict.fromkeys(FACE_REJECTIONS, 0)
    faces: list[Face] = []
    planes = 0
    while planes < max_planes and remaining.sum() >= min_points:
        plane = _ransac_plane(pts, remaining, anchors, anchor_normals, plane_distance, iterations, rng)
        if plane is None:
            break
        dist = np.abs((pts - plane[0]) @ plane[1])
        inliers = np.flatnonzero(remaining & (dist <= plane_distance))
        if len(inliers) < min_points:
            break
        planes += 1
        remaining[inliers] = False
        near = np.flatnonzero(dist <= 2 * plane_distance)  # assigned or not: the faces' bands
        todo = [(patch, False) for patch in _patches(pts[inliers], plane, cell)]
        while todo:
            patch, opened = todo.pop()
            if len(patch) < min_points:
                if len(patch) >= min_points // 4:  # slivers of noise are not worth a count
                    rejected["too_few_points"] += 1
                continue
            face, reason = _face(pts, inliers[patch], near, plane_distance, cell, min_fill, support,
                                 viewpoint)
            if face is not None:
                faces.append(dataclasses.replace(face, indices=index[face.indices]))
            elif reason in ("poorly_filled", "curved") and not opened:
                # An adjacent face crossing the band draws a thin line of points that can join
                # two faces into one sparse (or, fitted as one, bent) patch: split once more
                # with that line opened away.
                todo += [(patch[p], True) for p in _patches(pts[inliers[patch]], plane, cell, opening=True)]
            else:
                rejected[reason] += 1
    faces.sort(key=lambda f: -f.lengths[0] * f.lengths[1])
    return FaceFit(tuple(faces), rejected, planes, spacing)


def _ransac_plane(pts: np.ndarray, remaining: np.ndarray, anchors: np.ndarray, anchor_normals: np.ndarray,
                  distance: float, iterations: int, rng: np.random.Generator):
    """The best of ``iterations`` plane hypotheses on the remaining points: (point, normal) or None.

    Half the hypotheses are global triplets (large faces), half a remaining anchor point with
    its local PCA normal (small faces such as a table's edge, which triplets almost never hit).
    """
    idx = np.flatnonzero(remaining)
    tri = idx[rng.integers(0, len(idx), (iterations // 2, 3))]
    p0 = pts[tri[:, 0]]
    normals = np.cross(pts[tri[:, 1]] - p0, pts[tri[:, 2]] - p0)
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-9
    p0, normals = p0[ok], normals[ok] / norm[ok, None]
    live = np.flatnonzero(remaining[anchors])
    live = live[rng.permutation(len(live))[:iterations - iterations // 2]]
    p0, normals = np.vstack([p0, pts[anchors[live]]]), np.vstack([normals, anchor_normals[live]])
    if not len(p0):
        return None
    rem = pts[idx]
    score_pts = rem[rng.integers(0, len(idx), min(len(idx), _SCORE_POINTS))]  # a sample suffices
    dist = np.abs(score_pts @ normals.T - np.sum(p0 * normals, axis=1))
    best = int(np.argmax(np.count_nonzero(dist <= distance, axis=0)))
    plane = (p0[best], normals[best])
    for _ in range(2):  # PCA refinement on the inliers of the remaining points
        near = rem[np.abs((rem - plane[0]) @ plane[1]) <= distance]
        if len(near) < 3:
            break
        plane = _pca_plane(near)
    return plane


def _pca_plane(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centroid (3,), unit normal (3,)) of the total-least-squares plane of (N, 3) points."""
    centre = pts.mean(axis=0)
    d = pts - centre
    _, vecs = np.linalg.eigh(d.T @ d)
    return centre, vecs[:, 0]


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two (3,) vectors (np.cross costs ten times more on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _plane_basis(normal: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal in-plane axes of a unit normal."""
    helper = np.eye(3)[np.argmin(np.abs(normal))]
    u = cross3(normal, helper)
    u /= np.linalg.norm(u)
    return np.vstack([u, cross3(normal, u)])


def _patches(pts: np.ndarray, plane: tuple[np.ndarray, np.ndarray], cell: float,
             opening: bool = False) -> list[np.ndarray]:
    """Indices (into pts) of each 8-connected patch of the points on a grid in the plane.

    With ``opening`` the grid is first opened by a 3 x 3 square: structures thinner than three
    cells (bridges between faces) disappear, with their points.
    """
    uv = (pts - plane[0]) @ _plane_basis(plane[1]).T
    ij = np.floor((uv - uv.min(axis=0)) / cell).astype(np.int64) + 1
    grid = np.zeros(ij.max(axis=0) + 2, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    if opening:
        grid = ndimage.binary_opening(grid, structure=np.ones((3, 3)))
    labels, n = ndimage.label(grid, structure=np.ones((3, 3)))
    point_label = labels[ij[:, 0], ij[:, 1]]  # 0: dropped by the opening
    order = np.argsort(point_label, kind="stable")
    bounds = np.searchsorted(point_label[order], np.arange(1, n + 2))
    return [order[bounds[k]:bounds[k + 1]] for k in range(n)]


def _face(pts: np.ndarray, patch: np.ndarray, near: np.ndarray, distance: float, cell: float,
          min_fill: float, support, viewpoint) -> tuple[Face | None, str]:
    """The face of one patch (indices into pts), or (None, rejection reason); ``near``: indices
    of the points within twice ``distance`` of the RANSAC plane the patch came from."""
    # The plane and its bending from at most _FIT_POINTS evenly strided points: as exact for
    # a face, and the cost no longer grows with its size.
    sub = pts[patch[::max(1, len(patch) // _FIT_POINTS)]]
    centre, normal = _pca_plane(sub)
    basis = _plane_basis(normal)
    uv = (pts[patch] - centre) @ basis.T
    h = (sub - centre) @ normal
    sag = _sag((sub - centre) @ basis.T, h)
    if sag > distance or float(np.ptp(uv, axis=0).max()) ** 2 / (8 * sag + 1e-12) < _MIN_RADIUS:
        return None, "curved"
    # The band over the patch, from the whole cloud: points that earlier planes took at the
    # shared edges belong to this face's extent too.
    lo = uv.min(axis=0)
    ij = np.floor((uv - lo) / cell).astype(np.int64)
    grid = np.zeros(ij.max(axis=0) + 1, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    grid = ndimage.binary_dilation(np.pad(grid, 1), structure=np.ones((3, 3)))
    band = near[np.abs((pts[near] - centre) @ normal) <= distance]
    buv = (pts[band] - centre) @ basis.T
    bij = np.floor((buv - lo) / cell).astype(np.int64) + 1
    inside = np.all((bij >= 0) & (bij < grid.shape), axis=1)
    inside[inside] = grid[bij[inside, 0], bij[inside, 1]]
    region, ruv = band[inside], buv[inside]
    try:
        hull = ruv[::max(1, len(ruv) // _FIT_POINTS)]
        hull = hull[ConvexHull(hull).vertices]  # orientation only: the extent comes from all points
    except QhullError:
        return None, "degenerate"
    axes2, lengths, mid = min_area_rectangle(hull)
    # The calipers give the orientation; the extent along it is taken without the outermost
    # 0.5 % of the points per side, which sensor noise pushes out beyond the true edges.
    r = np.sort(ruv @ axes2.T, axis=0)
    k = int(_TRIM * (len(r) - 1))
    lo_r, hi_r = r[k], r[len(r) - 1 - k]
    lengths, mid = hi_r - lo_r, ((lo_r + hi_r) / 2) @ axes2
    if lengths[1] < 1e-6:
        return None, "degenerate"
    fill = _fill(ruv, mid, axes2, lengths, cell)
    if fill < min_fill:
        return None, "poorly_filled"
    face_centre = centre + mid @ basis
    if np.dot(normal, np.asarray(viewpoint, dtype=float) - face_centre) < 0:
        normal = -normal
    if support is not None:
        s_point, s_normal = support
        if (abs(np.dot(normal, s_normal)) > _SUPPORT_ANGLE_COS
                and abs(np.dot(face_centre - s_point, s_normal)) < _SUPPORT_OFFSET * distance):
            return None, "support_plane"
    axes = axes2 @ basis
    if np.dot(cross3(axes[0], axes[1]), normal) < 0:
        axes[1] = -axes[1]
    return Face(face_centre, normal, axes, lengths, fill, float(np.sqrt(np.mean(h * h))), region), ""


def _sag(uv: np.ndarray, h: np.ndarray) -> float:
    """Peak-to-peak height [m] of the quadratic part of a least-squares quadric h(u, v)."""
    scale = max(float(np.abs(uv).max()), 1e-9)
    u, v = uv[:, 0] / scale, uv[:, 1] / scale
    design = np.column_stack([np.ones_like(u), u, v, u * u, u * v, v * v])
    # normal equations: a 6 x 6 solve is ten times faster than lstsq's SVD of (N, 6)
    coef = np.linalg.solve(design.T @ design + 1e-9 * np.eye(6), design.T @ h)
    quad = design[:, 3:] @ coef[3:]
    return float(quad.max() - quad.min())


def min_area_rectangle(hull: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The minimum-area rectangle of a convex polygon (H, 2), one side along a hull edge
    (rotating calipers, every edge at once).

    Returns:
        (axes (2, 2) unit side directions, longer first; lengths (2,); centre (2,)).
    """
    edges = np.roll(hull, -1, axis=0) - hull
    edges = edges[np.linalg.norm(edges, axis=1) > 1e-12]
    d = edges / np.linalg.norm(edges, axis=1, keepdims=True)
    perp = np.column_stack([-d[:, 1], d[:, 0]])
    pu, pv = hull @ d.T, hull @ perp.T  # (H, E): every hull vertex on every caliper pair
    lu, lv = np.ptp(pu, axis=0), np.ptp(pv, axis=0)
    k = int(np.argmin(lu * lv))
    mid = d[k] * (pu[:, k].max() + pu[:, k].min()) / 2 + perp[k] * (pv[:, k].max() + pv[:, k].min()) / 2
    if lu[k] >= lv[k]:
        return np.vstack([d[k], perp[k]]), np.array([lu[k], lv[k]]), mid
    return np.vstack([perp[k], d[k]]), np.array([lv[k], lu[k]]), mid


def _fill(uv: np.ndarray, mid: np.ndarray, axes: np.ndarray, lengths: np.ndarray, cell: float) -> float:
    """Fraction of the rectangle's cells (size ``cell``) that hold at least one of the points."""
    shape = np.maximum(np.ceil(lengths / cell).astype(np.int64), 1)
    r = (uv - mid) @ axes.T + lengths / 2
    ij = np.clip(np.floor(r / lengths * shape).astype(np.int64), 0, shape - 1)
    grid = np.zeros(shape, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    return float(grid.mean())
