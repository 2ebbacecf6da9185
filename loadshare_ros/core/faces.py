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
with a radius under 0.5 m: spheres, cylinders) or is the support plane. Last, the pieces of one
plane (a top seen at a slant from far, sampled in rows that the rounds fit apart) and then the
depth layers of one face (a far face looking at the camera, its points on two or three depth
levels) are fitted again as one (``_merged``).

Frames: everything in the cloud's frame (camera optical frame: the camera at the origin).

Layout: internally the points are (3, N) rows x, y, z (``as_rows``). Numpy applies a (3,)
vector to (N, 3) points (``pts - centre``, reductions over the points, gathers of points) one
3-element row at a time, up to ten times slower than a scalar to a (N,) row.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError, cKDTree

from loadshare_ros.core.errors import LoadshareError
from loadshare_ros.core.frames import cross, pca_plane

# Rejection reasons of patches, in the order they are tested (diagnostics count each).
FACE_REJECTIONS = ("too_few_points", "curved", "degenerate", "poorly_filled", "support_plane")
Support = tuple[np.ndarray, np.ndarray]  # the support plane: point (3,), unit normal (3,) up

_SUPPORT_ANGLE_COS = np.cos(np.radians(15.0))  # a patch this parallel to the support and...
_SUPPORT_OFFSET = 2.0  # ...within this many plane_distance of it is the support
_NEIGHBOURS = 16  # neighbours of an anchor point for its local normal
_SCORE_POINTS = 512  # hypotheses are scored on a random subset of this many remaining points
_ANCHORS = 384  # points whose local planes are RANSAC hypotheses
# Cells of a plane's patch grid at most: an object's face at twice the point spacing needs far
# fewer; points of one plane spread wider are not one object (the grid would not fit in memory).
MAX_GRID_CELLS = 1 << 24
_MIN_RADIUS = 0.5  # [m] a patch whose quadric bends tighter than this radius is curved
_FIT_POINTS = 800
_TRIM = 0.005  # fraction of a face's points beyond each side of its rectangle
# A face this far from level (its normal at least 60 deg from the support's) has its sides along
# and across the support's up projected into it: an object standing on the support has upright
# sides, while the calipers tilt a side seen in part (a bench's end slab by 23 deg).
_UPRIGHT_MIN = np.sin(np.radians(60.0))
_LAYER_COS = np.cos(np.radians(10.0))  # faces this parallel...
_LAYER_OFFSET = 3.0  # ...and within this many plane_distance of each other may be layers of one
_EYE3 = np.eye(3)  # the constants of the small per-face helpers, built once: they cost as much
_RIDGE = 1e-9 * np.eye(6)  # as the helpers' arithmetic (the ridge keeps _sag's solve regular)


class FaceError(LoadshareError):
    """A cloud the face fitting cannot work on (too few finite points, or spread too wide).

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
        reach: how far off the plane its points lie [m]: 3 times their RMS distance, and for
            a face seen in depth layers (``_merged``) its farthest layer's offset plus
            that layer's reach.
        indices: (M,) indices (into the input points) of the points in the face's region.
    """

    centre: np.ndarray
    normal: np.ndarray
    axes: np.ndarray
    lengths: np.ndarray
    fill: float
    reach: float
    indices: np.ndarray

    def noise(self, plane_distance: float) -> float:
        """How far [m] off its plane the face's own points reach: ``plane_distance`` or ``reach``,
        whichever is larger (an edge 2-2.6 m away reaches 1-3 cm)."""
        return max(plane_distance, self.reach)

    def local(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) coordinates of points (N, 3) along (axes[0], axes[1], normal) from the centre."""
        return self.local_rows(as_rows(points)).T

    def local_rows(self, rows: np.ndarray) -> np.ndarray:
        """``local`` on (3, N) rows x, y, z: (3, N) rows along axes[0], axes[1], normal."""
        return np.array([*self.axes, self.normal]) @ (rows - self.centre[:, None])

    def corners(self) -> np.ndarray:
        """(4, 3) rectangle corners, counter-clockwise seen from outside [m]."""
        half = self.axes * (self.lengths[:, None] / 2)
        return self.centre + np.array(
            [-half[0] - half[1], half[0] - half[1], half[0] + half[1], -half[0] + half[1]]
        )


def as_rows(points: np.ndarray) -> np.ndarray:
    """(3, N) float64 C-contiguous rows x, y, z of (N, 3) points (see the module docstring)."""
    return np.array(np.asarray(points).reshape(-1, 3).T, dtype=float, order="C")


@dataclasses.dataclass(frozen=True)
class FaceFit:
    """The faces of one cloud and what was rejected.

    Attributes:
        faces: accepted faces, largest first, a face seen in depth layers as one.
        rejected: count of rejected patches by reason (keys: ``FACE_REJECTIONS``).
        planes: RANSAC planes extracted.
        spacing: the cloud's typical point spacing [m] (median nearest-neighbour distance).
        layers: the faces before the depth layers were merged (the pieces of one plane
            already one), largest first. Borders are read on
            these: a layer lies flat to the sensor's noise, which telling the points behind a
            border from the face's own needs (a merged face's points are a depth step apart).
    """

    faces: tuple[Face, ...]
    rejected: dict[str, int]
    planes: int
    spacing: float
    layers: tuple[Face, ...]


def fit_faces(
    points: np.ndarray,
    plane_distance: float = 0.01,
    min_points: int = 50,
    min_fill: float = 0.6,
    max_planes: int = 16,
    iterations: int = 128,
    support: Support | None = None,
    viewpoint: tuple[float, float, float] = (0.0, 0.0, 0.0),
    seed: int = 0,
) -> FaceFit:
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
        FaceError: fewer than ``min_points`` finite points (above the support), or a plane's
            points spread beyond ``MAX_GRID_CELLS`` cells.
    """
    index, pts, support = _fitted_points(points, support, plane_distance)
    n_pts = pts.shape[1]
    if n_pts < max(min_points, 3):
        raise FaceError(f"too few points for face fitting (need {max(min_points, 3)})", n_pts)
    rng = np.random.default_rng(seed)
    anchors, anchor_normals, spacing = _anchor_normals(pts, rng)
    # Cells of twice the point spacing keep a patch connected through sensor noise and holes
    # of one missing point, yet separate parts a few centimetres apart.
    cell = max(2.0 * spacing, 0.5 * plane_distance)

    remaining = np.ones(n_pts, dtype=bool)
    rejected = dict.fromkeys(FACE_REJECTIONS, 0)
    faces: list[Face] = []
    sparse: list[Face] = []  # patches that fill too little alone (``_coplanar``)
    planes = 0
    while planes < max_planes and remaining.sum() >= min_points:
        plane = _ransac_plane(pts, remaining, anchors, anchor_normals, plane_distance, iterations, rng)
        if plane is None:
            break
        dist = np.abs(plane[1] @ (pts - plane[0][:, None]))
        inliers = np.flatnonzero(remaining & (dist <= plane_distance))
        if len(inliers) < min_points:
            break
        planes += 1
        remaining[inliers] = False
        near_index = np.flatnonzero(dist <= 2 * plane_distance)  # assigned or not: the faces' bands
        near = (near_index, pts.take(near_index, axis=1))  # gathered once for all the plane's patches
        plane_pts = pts.take(inliers, axis=1)
        todo = [(patch, False) for patch in _patches(plane_pts, plane, cell)]
        while todo:
            patch, opened = todo.pop()
            if len(patch) < min_points:
                if len(patch) >= min_points // 4:  # slivers of noise are not worth a count
                    rejected["too_few_points"] += 1
                continue
            face, reason = _face(
                pts, inliers[patch], near, plane_distance, cell, min_fill, support, viewpoint
            )
            if face is not None:
                faces.append(face)
                continue
            if reason in ("poorly_filled", "curved") and not opened:
                # An adjacent face crossing the band draws a thin line of points that can join
                # two faces into one sparse (or, fitted as one, bent) patch: split once more
                # with that line opened away.
                split = _patches(plane_pts.take(patch, axis=1), plane, cell, opening=True)
                todo += [(patch[p], True) for p in split]
            else:
                rejected[reason] += 1
            if reason == "poorly_filled":  # a strip of rows of a top: with its other strips it may fill one
                piece, _ = _face(pts, inliers[patch], near, plane_distance, cell, 0.0, support, viewpoint)
                if piece is not None:
                    sparse.append(piece)
    fitting = (pts, plane_distance, cell, min_fill, support, viewpoint)
    pieces = _merged(faces + sparse, lambda f, g: _coplanar(f, g, plane_distance, min_fill), *fitting)
    pieces = [f for f in pieces if f.fill >= min_fill]  # the sparse pieces that joined no face
    layered = _merged(pieces, lambda f, g: _layers(f, g, pts, plane_distance), *fitting)
    return FaceFit(_largest_first(layered, index), rejected, planes, spacing, _largest_first(pieces, index))


def _largest_first(faces: list[Face], index: np.ndarray) -> tuple[Face, ...]:
    """The faces by decreasing area, their indices into the fitted points mapped by ``index``
    to the input's."""
    out = [dataclasses.replace(f, indices=index[f.indices]) for f in faces]
    return tuple(sorted(out, key=lambda f: -f.lengths[0] * f.lengths[1]))


def _merged(
    faces: list[Face],
    join: Callable[[Face, Face], bool],
    pts: np.ndarray,
    distance: float,
    cell: float,
    min_fill: float,
    support,
    viewpoint,
) -> list[Face]:
    """The faces with each pair that ``join(f, g)`` says is one face fitted again as one
    (``_layered_face``); a union that fails as a face (it bends, it fills too little) stays
    apart. Two passes make one face of what the RANSAC rounds fitted in parts:

    - pieces of one plane (``_coplanar``): a top seen at a slant from 2 m or more is sampled in
      rows a depth step apart along it, and the rounds fit strips of rows apart. A strip's
      rectangle follows the rows, not the top, and the edges read along its ends stood in the
      top or past it. A strip that fills too little to be a face alone (rows crossing its
      rectangle) is kept until this pass: the box top it belongs to was lost with it.
    - depth layers (``_layers``): a face that looks at the camera from 2 m or more has its
      points on two or three depth levels a depth step apart (1.3-1.8 cm at 2.2-2.6 m), each
      level filling the face: a band of ``distance`` takes one level, and a later round fits
      the next as a face of its own. Such twins ranked twice, blocked each other's hands (the
      twin's points stand in front of the face) and broke the edges read along the borders.
    """
    faces = list(faces)
    i = 0
    while i < len(faces):  # a merged face is compared with the rest again: three layers make one
        for j in range(i + 1, len(faces)):
            if join(faces[i], faces[j]):
                merged = _layered_face(faces[i], faces[j], pts, distance, cell, min_fill, support, viewpoint)
                if merged is not None:
                    faces[i] = merged
                    del faces[j]
                    break
        else:
            i += 1
    return faces


def _parallel(f: Face, g: Face, offset: float) -> bool:
    """Whether two faces face the same way (``_LAYER_COS``), their planes within ``offset``."""
    return np.dot(f.normal, g.normal) >= _LAYER_COS and abs(f.normal @ (g.centre - f.centre)) <= offset


def _layers(f: Face, g: Face, pts: np.ndarray, distance: float) -> bool:
    """Whether two faces are layers of one: parallel, their planes within ``_LAYER_OFFSET``
    bands, and half of one's points over the other's rectangle."""
    if not _parallel(f, g, _LAYER_OFFSET * distance):
        return False
    for a, b in ((f, g), (g, f)):
        loc = a.local_rows(pts.take(b.indices, axis=1))
        if np.mean((np.abs(loc[0]) <= a.lengths[0] / 2) & (np.abs(loc[1]) <= a.lengths[1] / 2)) >= 0.5:
            return True
    return False


def _coplanar(f: Face, g: Face, distance: float, min_fill: float) -> bool:
    """Whether two faces lie in one plane (parallel, in one band) and their points could fill
    a rectangle around both: the hull of their corners bounds its area from below. A piece that
    fills too little alone (a strip of rows, its rectangle across them) bounds nothing: the
    union's own fill decides (``_layered_face``)."""
    if not _parallel(f, g, distance):
        return False
    if min(f.fill, g.fill) < min_fill:
        return True
    corners = np.vstack([f.corners(), g.corners()]) @ f.axes.T
    covered = sum(h.fill * h.lengths[0] * h.lengths[1] for h in (f, g))
    return covered >= min_fill * ConvexHull(corners).volume


def _layered_face(
    f: Face, g: Face, pts: np.ndarray, distance: float, cell: float, min_fill: float, support, viewpoint
) -> Face | None:
    """The face of two layers' points (``_face``), None when they do not make one. Its band
    (which of the cloud's points are the face's) holds 99% of the layers' points; its reach
    (how far they lie off its plane) is the farthest layer's."""
    patch = np.union1d(f.indices, g.indices)
    centre, normal = pca_plane(pts.take(patch[:: max(1, len(patch) // _FIT_POINTS)], axis=1))
    band = max(
        distance, float(np.quantile(np.abs(normal @ (pts.take(patch, axis=1) - centre[:, None])), 0.99))
    )
    near_index = np.flatnonzero(np.abs(normal @ (pts - centre[:, None])) <= 2 * band)
    face, _ = _face(
        pts, patch, (near_index, pts.take(near_index, axis=1)), band, cell, min_fill, support, viewpoint
    )
    if face is None:
        return None
    # 3 RMS of a union of layers is no bound on its points: the layers are flat, but apart
    reach = max(abs(face.normal @ (layer.centre - face.centre)) + layer.reach for layer in (f, g))
    return dataclasses.replace(face, reach=float(reach))


def _fitted_points(
    points: np.ndarray, support: Support | None, plane_distance: float
) -> tuple[np.ndarray, np.ndarray, Support | None]:
    """The points faces are fitted to: the indices (M,) of the finite ones not more than
    ``plane_distance`` below the support, those points as rows (3, M), and the support with a
    unit normal."""
    xyz = as_rows(points)
    keep = np.isfinite(xyz).all(axis=0)
    if support is not None:
        s_point, s_normal = (np.asarray(v, dtype=float).reshape(3) for v in support)
        support = (s_point, s_normal / np.linalg.norm(s_normal))
        keep &= support[1] @ (xyz - s_point[:, None]) > -plane_distance
    index = np.flatnonzero(keep)
    return index, xyz.take(index, axis=1), support  # take: five times faster than fancy indexing


def _anchor_normals(pts: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """``_ANCHORS`` random points of the (3, N) pts (indices), their local normals (3, anchors) by
    PCA over their ``_NEIGHBOURS`` nearest neighbours, and the cloud's typical point spacing [m]
    (the median distance of an anchor to its nearest neighbour)."""
    n_pts = pts.shape[1]
    anchors = rng.choice(n_pts, min(n_pts, _ANCHORS), replace=False)
    dist, nbrs = cKDTree(pts.T, balanced_tree=False, compact_nodes=False).query(
        pts.T[anchors], k=min(_NEIGHBOURS, n_pts)
    )
    local = pts.take(nbrs, axis=1)  # (3, anchors, neighbours)
    local -= local.mean(axis=2, keepdims=True)
    normals = np.linalg.eigh(np.einsum("ink,jnk->nij", local, local))[1][:, :, 0].T
    return anchors, normals, float(np.median(dist[:, 1]))


def _ransac_plane(
    pts: np.ndarray,
    remaining: np.ndarray,
    anchors: np.ndarray,
    anchor_normals: np.ndarray,
    distance: float,
    iterations: int,
    rng: np.random.Generator,
):
    """The best of ``iterations`` plane hypotheses on the remaining points of the (3, N) pts:
    (point, normal) or None.

    Half the hypotheses are global triplets (large faces), half a remaining anchor point with
    its local PCA normal (small faces such as a table's edge, which triplets almost never hit).
    """
    idx = np.flatnonzero(remaining)
    tri = pts.take(idx[rng.integers(0, len(idx), (iterations // 2, 3))], axis=1)  # (3, hypotheses, 3)
    p0 = tri[:, :, 0]
    normals = cross(tri[:, :, 1] - p0, tri[:, :, 2] - p0)
    norm = np.sqrt(np.einsum("ij,ij->j", normals, normals))
    ok = norm > 1e-9
    p0, normals = p0[:, ok], normals[:, ok] / norm[ok]
    live = np.flatnonzero(remaining[anchors])
    live = live[rng.permutation(len(live))[: iterations - iterations // 2]]
    p0 = np.hstack([p0, pts.take(anchors[live], axis=1)])
    normals = np.hstack([normals, anchor_normals.take(live, axis=1)])
    if not p0.shape[1]:
        return None
    rem = pts.take(idx, axis=1)
    score_pts = rem.take(rng.integers(0, len(idx), min(len(idx), _SCORE_POINTS)), axis=1)  # a sample suffices
    # (hypotheses, samples) distances in place: fresh temporaries of this size cost more than the sums
    dist = normals.T @ score_pts
    dist -= np.einsum("ij,ij->j", p0, normals)[:, None]
    best = int(np.argmax(np.count_nonzero(np.abs(dist, out=dist) <= distance, axis=1)))
    plane = (p0[:, best], normals[:, best])
    for _ in range(2):  # PCA refinement on the inliers of the remaining points
        near = rem.compress(np.abs(plane[1] @ (rem - plane[0][:, None])) <= distance, axis=1)
        if near.shape[1] < 3:
            break
        plane = pca_plane(near)
    return plane


def _plane_basis(normal: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal in-plane axes of a unit normal."""
    helper = _EYE3[np.argmin(np.abs(normal))]
    u = cross(normal, helper)
    u /= np.sqrt(u @ u)
    return np.array([u, cross(normal, u)])


def _patches(
    pts: np.ndarray, plane: tuple[np.ndarray, np.ndarray], cell: float, opening: bool = False
) -> list[np.ndarray]:
    """Indices (into the (3, N) pts) of each 8-connected patch of the points on a grid in the plane.

    With ``opening`` the grid is first opened by a 3 x 3 square: structures thinner than three
    cells (bridges between faces) disappear, with their points.
    """
    uv = _plane_basis(plane[1]) @ (pts - plane[0][:, None])
    span = np.ptp(uv, axis=1)
    if np.prod(span / cell + 3.0) > MAX_GRID_CELLS:
        raise FaceError(
            f"points of one plane spread over {span[0]:.3g} x {span[1]:.3g} m: a grid of "
            f"{cell:.3g} m cells would exceed MAX_GRID_CELLS",
            pts.shape[1],
        )
    ij = np.floor((uv - uv.min(axis=1, keepdims=True)) / cell).astype(np.int64) + 1
    grid = np.zeros(ij.max(axis=1) + 2, dtype=bool)  # an empty border: see _dilate
    grid[ij[0], ij[1]] = True
    if opening:
        grid = _dilate(~_dilate(~grid))
    labels, n = ndimage.label(grid, structure=np.ones((3, 3)))
    point_label = labels[ij[0], ij[1]]  # 0: dropped by the opening
    order = np.argsort(point_label, kind="stable")
    bounds = np.searchsorted(point_label[order], np.arange(1, n + 2))
    return [order[bounds[k] : bounds[k + 1]] for k in range(n)]


def _dilate(grid: np.ndarray) -> np.ndarray:
    """3 x 3 binary dilation of a 2-D grid (as ``ndimage.binary_dilation``, outside = False, and
    its complement gives the erosion wherever the grid's border is empty), by shifted ORs: a
    tenth of ndimage's cost on these small grids."""
    rows = grid.copy()
    rows[1:] |= grid[:-1]
    rows[:-1] |= grid[1:]
    out = rows.copy()
    out[:, 1:] |= rows[:, :-1]
    out[:, :-1] |= rows[:, 1:]
    return out


def _face(
    pts: np.ndarray,
    patch: np.ndarray,
    near: tuple[np.ndarray, np.ndarray],
    distance: float,
    cell: float,
    min_fill: float,
    support,
    viewpoint,
) -> tuple[Face | None, str]:
    """The face of one patch (indices into the (3, N) pts), or (None, rejection reason); ``near``:
    (indices, (3, M) points) of the points within twice ``distance`` of the patch's RANSAC plane."""
    # The plane and its bending from at most _FIT_POINTS evenly strided points: as exact for
    # a face, and the cost no longer grows with its size.
    sub = pts.take(patch[:: max(1, len(patch) // _FIT_POINTS)], axis=1)
    centre, normal = pca_plane(sub)
    basis = _plane_basis(normal)
    c = centre[:, None]
    uv = basis @ (pts.take(patch, axis=1) - c)
    h = normal @ (sub - c)
    sag = _sag(basis @ (sub - c), h)
    lo, hi = uv.min(axis=1), uv.max(axis=1)
    if sag > distance or float((hi - lo).max()) ** 2 / (8 * sag + 1e-12) < _MIN_RADIUS:
        return None, "curved"
    # The band over the patch, from the whole cloud: points that earlier planes took at the
    # shared edges belong to this face's extent too.
    ij = np.floor((uv - lo[:, None]) / cell).astype(np.int64) + 1
    grid = np.zeros(ij.max(axis=1) + 2, dtype=bool)  # one empty cell around the patch
    grid[ij[0], ij[1]] = True
    grid = _dilate(grid)
    near_index, near_pts = near
    in_band = np.abs(normal @ (near_pts - c)) <= distance
    band = near_index[in_band]
    buv = basis @ (near_pts.compress(in_band, axis=1) - c)
    bij = np.floor((buv - lo[:, None]) / cell).astype(np.int64) + 1
    inside = (bij >= 0).all(axis=0) & (bij[0] < grid.shape[0]) & (bij[1] < grid.shape[1])
    inside[inside] = grid[bij[0, inside], bij[1, inside]]
    region, ruv = band[inside], buv.compress(inside, axis=1)
    try:
        hull = ruv[:, :: max(1, ruv.shape[1] // _FIT_POINTS)].T
        hull = hull[ConvexHull(hull).vertices]  # the calipers' orientation: the extent comes from all points
    except QhullError:
        return None, "degenerate"
    axes2 = _upright_axes(basis, support)
    if axes2 is None:
        axes2, _, _ = min_area_rectangle(hull)
    # Up (an upright face) or the calipers give the orientation; the extent along it is taken
    # without the outermost 0.5 % of the points per side, which sensor noise pushes out beyond
    # the true edges.
    r = np.sort(axes2 @ ruv, axis=1)
    k = int(_TRIM * (r.shape[1] - 1))
    lo_r, hi_r = r[:, k], r[:, r.shape[1] - 1 - k]
    lengths, mid = hi_r - lo_r, ((lo_r + hi_r) / 2) @ axes2
    if lengths[1] > lengths[0]:  # the longer side first
        axes2, lengths = axes2[::-1].copy(), lengths[::-1].copy()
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
        if (
            abs(np.dot(normal, s_normal)) > _SUPPORT_ANGLE_COS
            and abs(np.dot(face_centre - s_point, s_normal)) < _SUPPORT_OFFSET * distance
        ):
            return None, "support_plane"
    axes = axes2 @ basis
    if np.dot(cross(axes[0], axes[1]), normal) < 0:
        axes[1] = -axes[1]
    return Face(face_centre, normal, axes, lengths, fill, 3 * float(np.sqrt(h @ h / len(h))), region), ""


def _upright_axes(basis: np.ndarray, support) -> np.ndarray | None:
    """(2, 2) in-plane sides of a plane with in-plane axes ``basis`` (2, 3), along and across the
    support's up projected into it, when the plane is at least 60 deg from level; else None."""
    if support is None:
        return None
    up = basis @ np.asarray(support[1], dtype=float)
    norm = float(np.linalg.norm(up))
    if norm < _UPRIGHT_MIN:
        return None
    up /= norm
    return np.array([up, [-up[1], up[0]]])


def _sag(uv: np.ndarray, h: np.ndarray) -> float:
    """Peak-to-peak height [m] of the quadratic part of a least-squares quadric h(u, v) of
    (2, N) points uv and (N,) heights h."""
    scale = max(float(np.abs(uv).max()), 1e-9)
    u, v = uv / scale
    design = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v])  # (6, N)
    # normal equations: a 6 x 6 solve is ten times faster than lstsq's SVD of (N, 6)
    coef = np.linalg.solve(design @ design.T + _RIDGE, design @ h)
    quad = coef[3:] @ design[3:]
    return float(quad.max() - quad.min())


def min_area_rectangle(hull: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The minimum-area rectangle of a convex polygon (H, 2), one side along a hull edge
    (rotating calipers, every edge at once).

    Returns:
        (axes (2, 2) unit side directions, longer first; lengths (2,); centre (2,)).
    """
    edges = np.diff(hull, axis=0, append=hull[:1])
    norm = np.linalg.norm(edges, axis=1)
    keep = norm > 1e-12
    d = edges[keep] / norm[keep, None]
    e = len(d)
    calipers = np.concatenate([d, np.stack([-d[:, 1], d[:, 0]], axis=1)])  # (2E, 2): d, then perp
    proj = hull @ calipers.T  # (H, 2E): every hull vertex on every caliper pair
    top, bottom = proj.max(axis=0), proj.min(axis=0)
    span = top - bottom
    k = int(np.argmin(span[:e] * span[e:]))
    lu, lv = span[k], span[e + k]
    mid = d[k] * (top[k] + bottom[k]) / 2 + calipers[e + k] * (top[e + k] + bottom[e + k]) / 2
    if lu >= lv:
        return calipers[[k, e + k]], np.array([lu, lv]), mid
    return calipers[[e + k, k]], np.array([lv, lu]), mid


def _fill(uv: np.ndarray, mid: np.ndarray, axes: np.ndarray, lengths: np.ndarray, cell: float) -> float:
    """Fraction of the rectangle's cells (size ``cell``) that hold at least one of the (2, N) points."""
    shape = np.maximum(np.ceil(lengths / cell).astype(np.int64), 1)
    r = axes @ (uv - mid[:, None]) + (lengths / 2)[:, None]
    ij = np.clip(np.floor(r / lengths[:, None] * shape[:, None]).astype(np.int64), 0, (shape - 1)[:, None])
    grid = np.zeros(shape, dtype=bool)
    grid[ij[0], ij[1]] = True
    return float(grid.mean())
