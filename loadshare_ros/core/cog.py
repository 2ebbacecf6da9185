"""Centre of gravity of an unknown object from one view of it.

Three estimators (``HumanGraspConfig.cog_method``, ``COG_METHODS``):

- ``aabb``: the paper's, the axis-aligned box of the visible points in the camera frame. A single
  view sees the front and the top of the object, so the box misses the hidden back and bottom and
  is tilted with the camera: its centre is off by several cm in the support plane.
- ``support_box``: a box aligned with the support plane (z along its normal, yaw from the
  footprint: the minimum-area rectangle of the points projected on the plane) and closed down to
  the plane (the object stands on it). From a camera above the object the top faces cover the
  whole footprint, so the footprint rectangle holds the hidden back side too, and the hidden
  bottom is the plane itself. Its centre is the CoG of a uniform box-like object.
- ``mirrored``: the centroid of the object's surface, completed where the camera cannot see it.
  Objects like a box, a table or a chair are mirror-symmetric about the vertical planes through
  their footprint's centre, at least about one of them. Each visible point is mirrored about each
  of the two planes of the footprint box; a mirrored point is added when the view says it is
  hidden (something of the object lies in front of it along its ray), and dropped when the camera
  would have seen it (nothing there, or a surface behind it), which keeps asymmetric parts such as a
  chair's backrest where they are. The centroid of the completed, voxelised surface weighs parts
  by their area (plates of similar thickness and density). Its cells are at least the camera's
  depth step at the object's range: from 2 m a surface seen at a slant is sampled in rows a
  depth step apart, and finer cells would weigh the near end, sampled densely, over the far end.

Every estimator needs the points in the camera frame (the sensor at the origin, as the cloud's
``camera_depth_optical_frame``): the support-box ones for the plane, ``mirrored`` for the rays.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from loadshare_ros.core.errors import LoadshareError
from loadshare_ros.core.faces import min_area_rectangle
from loadshare_ros.core.frames import frame_from_z

COG_METHODS = ("mirrored", "support_box", "aabb")
# Fraction of the points left out at each extreme of the box: sensor outliers must not set it.
TRIM = 0.002


class CogError(LoadshareError):
    """The points or the support plane cannot give a centre of gravity.

    Attributes:
        n_points: number of finite points given.
    """

    def __init__(self, message: str, n_points: int = 0) -> None:
        super().__init__(message)
        self.n_points = n_points


@dataclasses.dataclass(frozen=True)
class SupportBox:
    """A box standing on the support plane.

    Attributes:
        centre: (3,) centre of the box [m], input frame.
        axes: (3, 3) columns x, y, z of the box; z = the support normal, x along the longer side
            of the footprint.
        size: (3,) side lengths along x, y, z [m]; z is the height above the plane.
    """

    centre: np.ndarray
    axes: np.ndarray
    size: np.ndarray


def _finite(points: np.ndarray, minimum: int = 4) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise CogError(f"points must be (N, 3), got shape {points.shape}")
    finite = points[np.all(np.isfinite(points), axis=1)]
    if len(finite) < minimum:
        raise CogError(f"need at least {minimum} finite points, got {len(finite)}", len(finite))
    return finite


def aabb_centre(points: np.ndarray) -> np.ndarray:
    """Centre of the axis-aligned bounding box in the points' own frame (the paper's CoG).

    Args:
        points: (N, 3) points [m]; non-finite rows are ignored.
    Returns:
        (3,) centre [m].
    Raises:
        CogError: fewer than 4 finite points.
    """
    p = _finite(points)
    lo, hi = np.quantile(p, [TRIM, 1.0 - TRIM], axis=0)
    return (lo + hi) / 2.0


def footprint_yaw(uv: np.ndarray) -> float:
    """Orientation of the minimum-area rectangle enclosing 2-D points.

    Args:
        uv: (N, 2) points.
    Returns:
        The angle [rad] in [0, pi/2) of one side of the rectangle from the u axis.
    Raises:
        CogError: the points span no area (fewer than 3, or all on a line).
    """
    try:
        hull = uv[ConvexHull(uv).vertices]
    except (QhullError, ValueError) as exc:
        raise CogError(f"the footprint spans no area: {exc}", len(uv)) from exc
    axes, _, _ = min_area_rectangle(hull)
    return float(np.mod(np.arctan2(axes[0, 1], axes[0, 0]), np.pi / 2))


def support_box(points: np.ndarray, plane_point: np.ndarray, plane_normal: np.ndarray) -> SupportBox:
    """The box standing on the support plane that bounds the object (see the module docstring).

    Args:
        points: (N, 3) object points [m]; non-finite rows are ignored.
        plane_point: (3,) a point of the support plane [m].
        plane_normal: (3,) the plane's normal pointing up, away from the support (normalised here).
    Returns:
        The box; its height runs from the plane to the top of the points.
    Raises:
        CogError: too few points, a bad plane, the points below the plane, or a footprint with no
            area.
    """
    p = _finite(points)
    n = np.asarray(plane_normal, dtype=float)
    o = np.asarray(plane_point, dtype=float)
    norm = np.linalg.norm(n)
    if not (np.all(np.isfinite(n)) and np.all(np.isfinite(o)) and norm > 1e-9):
        raise CogError(f"bad support plane: point {o}, normal {n}", len(p))
    frame = frame_from_z(n / norm)
    local = (p - o) @ frame  # columns u, v, h in the plane frame
    h = local[:, 2]
    height = float(np.quantile(h, 1.0 - TRIM))
    if height <= 0.0:
        raise CogError(f"the object lies below its support plane (top at {height:.3f} m)", len(p))
    yaw = footprint_yaw(local[:, :2])
    c, s = np.cos(yaw), np.sin(yaw)
    a = local[:, 0] * c + local[:, 1] * s
    b = -local[:, 0] * s + local[:, 1] * c
    (a_lo, b_lo), (a_hi, b_hi) = np.quantile(np.column_stack([a, b]), [TRIM, 1.0 - TRIM], axis=0)
    z_axis = frame[:, 2]
    x_axis = frame[:, 0] * c + frame[:, 1] * s  # the rectangle's sides in the input frame
    y_axis = np.cross(z_axis, x_axis)
    centre = o + x_axis * (a_lo + a_hi) / 2 + y_axis * (b_lo + b_hi) / 2 + z_axis * height / 2
    size = np.array([a_hi - a_lo, b_hi - b_lo, height])
    if size[1] > size[0]:
        x_axis, y_axis, size = y_axis, -x_axis, size[[1, 0, 2]]
    return SupportBox(centre=centre, axes=np.column_stack([x_axis, y_axis, z_axis]), size=size)


def mirrored_centroid(
    points: np.ndarray,
    plane_point: np.ndarray,
    plane_normal: np.ndarray,
    voxel: float = 0.01,
    depth_step: float = 0.0,
) -> np.ndarray:
    """Centroid of the visible surface completed by the footprint's mirror symmetry where hidden.

    Args:
        points: (N, 3) object points [m], camera frame (the sensor at the origin, z forward).
        plane_point, plane_normal: (3,) the support plane (normal up).
        voxel: surface sampling [m]: the rays are binned at twice that at the object's range, and
            the completed surface is voxelised at it or at the depth step, whichever is larger,
            before its centroid.
        depth_step: the camera's depth step at 1 m [m], growing as range^2; 0: ``voxel`` only.
    Returns:
        (3,) centroid [m].
    Raises:
        CogError: see ``support_box``; points behind the camera.
    """
    completed = mirror_completed(points, plane_point, plane_normal, voxel)
    cell = max(voxel, depth_step * float(np.median(completed[:, 2])) ** 2)
    _, first = np.unique(np.floor(completed / cell).astype(np.int64), axis=0, return_index=True)
    return completed[first].mean(axis=0)


def mirror_completed(
    points: np.ndarray, plane_point: np.ndarray, plane_normal: np.ndarray, voxel: float = 0.01
) -> np.ndarray:
    """The finite points, then their mirror images about the footprint box's two vertical planes
    that the view says are hidden (see the module docstring; arguments as ``mirrored_centroid``).

    Returns:
        (M, 3) float64: the N finite input points first, in order, then the hidden images [m].
    """
    p = _finite(points)
    if np.any(p[:, 2] <= 0.0):
        raise CogError("mirrored CoG needs points in front of the camera (z > 0)", len(p))
    box = support_box(p, plane_point, plane_normal)
    rays = _RayMap(p, 2.0 * voxel / float(np.median(p[:, 2])))
    tolerance = 2.0 * voxel
    completed = p
    for axis in (0, 1):
        local = (completed - box.centre) @ box.axes
        local[:, axis] *= -1.0
        mirrored = local @ box.axes.T + box.centre
        nearest = rays.nearest_range(mirrored)
        hidden = np.linalg.norm(mirrored, axis=1) > nearest + tolerance
        completed = np.concatenate([completed, mirrored[hidden]])
    return completed


class _RayMap:
    """The nearest range seen along each ray bin (x/z, y/z) of a cloud; inf where nothing was seen."""

    def __init__(self, points: np.ndarray, angle: float) -> None:
        self._angle = angle
        keys = self._keys(points)
        self._keys_sorted, inverse = np.unique(keys, return_inverse=True)
        self._range = np.full(len(self._keys_sorted), np.inf)
        np.minimum.at(self._range, inverse.ravel(), np.linalg.norm(points, axis=1))

    def _keys(self, points: np.ndarray) -> np.ndarray:
        cell = np.floor(points[:, :2] / points[:, 2:3] / self._angle).astype(np.int64)
        return cell[:, 0] * 1_000_003 + cell[:, 1]

    def nearest_range(self, points: np.ndarray) -> np.ndarray:
        out = np.full(len(points), np.inf)
        ahead = points[:, 2] > 0.0
        keys = self._keys(points[ahead])
        i = np.clip(np.searchsorted(self._keys_sorted, keys), 0, len(self._keys_sorted) - 1)
        found = self._keys_sorted[i] == keys
        out[np.flatnonzero(ahead)[found]] = self._range[i[found]]
        return out


def estimate_cog(
    points: np.ndarray,
    method: str,
    plane_point: np.ndarray | None = None,
    plane_normal: np.ndarray | None = None,
    depth_step: float = 0.0,
) -> np.ndarray:
    """The object's centre of gravity by one of ``COG_METHODS``.

    Args:
        points: (N, 3) object points [m].
        method: one of ``COG_METHODS``; all but ``aabb`` need the plane.
        plane_point, plane_normal: (3,) the support plane (normal up).
        depth_step: the camera's depth step at 1 m [m], for ``mirrored`` (``mirrored_centroid``).
    Returns:
        (3,) centre of gravity [m], the points' frame.
    Raises:
        CogError: see ``support_box``; ``support_box`` without a plane; an unknown method.
    """
    if method == "aabb":
        return aabb_centre(points)
    if method not in COG_METHODS:
        raise CogError(f"unknown CoG method {method!r}, expected one of {list(COG_METHODS)}")
    if plane_point is None or plane_normal is None:
        raise CogError(f"the {method} CoG needs the support plane")
    if method == "mirrored":
        return mirrored_centroid(points, plane_point, plane_normal, depth_step=depth_step)
    return support_box(points, plane_point, plane_normal).centre
