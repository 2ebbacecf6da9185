"""The crop box and the voxel grid of cloud_filter's chain (``core.target``).

Points are handled as three contiguous columns x, y, z (``columns``), read once from the
interleaved layout of a PointCloud2: every later pass runs on contiguous memory. The voxel grid
sums the points per voxel key in a hash table (``_target.c``), and only the occupied voxels are
sorted by key; the centroids are those of numpy's bincount, to the bit. ``voxels_above`` computes
the grid only where a voxel can lie above the support plane, on the same grid: for a given plane
the voxels above it are exactly the whole grid's, and most of the floor or table below is never
voxelized.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from loadshare_ros.core import _target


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
    inside: np.ndarray | None = None
    for col, low, high in zip(cols, lo, hi):
        ok = col >= np.float32(low)
        ok &= col < np.float32(high)
        inside = ok if inside is None else inside & ok
    if inside is None:
        raise ValueError("in_box needs at least one column")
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
        origins = tuple(np.float32(col.min(where=inside, initial=np.inf) - 0.5 * voxel_size) for col in cols)
        scale = np.float32(1.0 / voxel_size)
        return cls(
            origins,
            tuple(int((np.float32(high) - o) * scale) + 2 for o, high in zip(origins, hi)),
            voxel_size,
        )

    def keys(self, cols: list[np.ndarray]) -> np.ndarray:
        """(N,) int32 (int64 for grids of 2^31 cells or more) voxel keys of points in the box;
        points outside get meaningless keys."""
        key_type = np.int32 if np.prod([float(d) for d in self.dims]) < 2**31 else np.int64
        scale = np.float32(1.0 / self.voxel_size)
        key: np.ndarray | None = None
        for col, origin, dim in zip(cols, self.origins, self.dims):
            cell = col - origin
            cell *= scale
            with np.errstate(invalid="ignore"):  # NaN, inf outside the box cast to garbage
                q = cell.astype(key_type)
            key = q if key is None else key * dim + q
        if key is None:
            raise ValueError("a voxel key needs at least one column")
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
    x, y, z = cols
    key_bytes, centroid_bytes = _target.voxel_centroids(x, y, z, key.astype(np.int64, copy=False), seed)
    keys = np.frombuffer(key_bytes, np.int64)
    centroids = np.frombuffer(centroid_bytes, np.float32).reshape(-1, 3)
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


def voxels_above(
    cols: list[np.ndarray],
    inside: np.ndarray,
    height: np.ndarray,
    plane: np.ndarray,
    grid: VoxelGrid,
    distance: float,
) -> tuple[np.ndarray, int, int]:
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
    return (
        voxels[voxels @ plane[:3].astype(np.float32) + np.float32(plane[3]) >= distance],
        len(band),
        len(voxels),
    )
