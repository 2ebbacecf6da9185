"""Rotations and frames: quaternions (x, y, z, w as in ROS) and skew matrices, batched; the
plane of a set of points; a tree of static transforms (what ``/tf_static`` carries)."""

from __future__ import annotations

import numpy as np

from loadshare_ros.core.errors import FrameError
from loadshare_ros.core.params import param

# The default pose of the arm base (panda_link0) in the cloud frame, shared by cloud_filter
# (crop.frame base) and arm_executor, x y z [m] qx qy qz qw.
# The simulated scenes (sim/scenes.py): the Kinect at (0, -1.45, 1.15) m in the world looking at
# (0, 0, 0.2), the object near the world origin, the human on its -x side in three scenes; the
# pre-planner's candidates lie on the faces the camera sees (front and top). The arm base stands
# on the floor at world (0.50, -0.55, 0), in front of the object on the side away from the human,
# its y axis towards the object (yaw 42.3 deg) so that the home configuration (hand in front of
# the base, along +x) is beside the object, not over it. Expressed in camera_depth_optical_frame.
# From here the selected grasp is the best one for the box and table_pose1; no single base reaches
# the best grasps of every scene, so each recording carries its cell's base pose beside it
# (bags/<bag>.params.yaml: table_pose2 from the table's other end, the chair from a pedestal).
DEFAULT_BASE_POSE = (0.5, 0.4687, 1.383, 0.82059, -0.317246, 0.171421, 0.443398)


def base_pose_param():
    """The ``base_pose`` field of the configs that place the arm base (one calibration)."""
    return param(
        DEFAULT_BASE_POSE,
        "base_pose",
        "pose of the arm base (panda_link0) in the cloud "
        "frame: x y z [m] qx qy qz qw; used while base_frame is empty",
    )


def base_frame_param():
    """The ``base_frame`` field: the arm base's pose read from /tf_static instead."""
    return param(
        "",
        "base_frame",
        "the arm base's frame in /tf_static (e.g. panda_link0): when "
        "set, its pose in the cloud frame is looked up there and base_pose is not used; "
        "empty: base_pose",
    )


def transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(4, 4) homogeneous transform of a (3, 3) rotation and a (3,) translation [m]."""
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rotation, translation
    return t


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (3,) vectors or component-major (3, N) columns, either broadcasting as
    (3, 1): on arrays this small np.cross costs ten times more."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices: ``skew(v) @ u == cross(v, u)``.

    Args:
        v: (..., 3) vectors.
    Returns:
        (..., 3, 3) skew-symmetric matrices.
    """
    v = np.asarray(v, dtype=float)
    s = np.zeros(v.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -v[..., 2], v[..., 1]
    s[..., 1, 0], s[..., 1, 2] = v[..., 2], -v[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -v[..., 1], v[..., 0]
    return s


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions.

    Args:
        q: (..., 4) quaternions (x, y, z, w); normalised here.
    Returns:
        (..., 3, 3) rotation matrices whose columns are the rotated frame's axes.
    Raises:
        FrameError: a quaternion has zero or non-finite norm.
    """
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n)) or np.any(n < 1e-12):
        raise FrameError("quaternion with zero or non-finite norm")
    x, y, z, w = np.moveaxis(q / n, -1, 0)
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w, with w >= 0) of rotation matrices (..., 3, 3)."""
    r = np.asarray(r, dtype=float)
    m = r.reshape(-1, 3, 3)
    # Shepperd's method: pick the largest of (w, x, y, z) per matrix for numerical stability.
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    trace = diag.sum(axis=1)
    cand = np.stack([trace, diag[:, 0], diag[:, 1], diag[:, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((len(m), 4))
    for case in range(4):
        sel = k == case
        if not np.any(sel):
            continue
        a = m[sel]
        if case == 0:
            s = 2 * np.sqrt(1 + trace[sel])
            q[sel] = np.stack(
                [
                    (a[:, 2, 1] - a[:, 1, 2]) / s,
                    (a[:, 0, 2] - a[:, 2, 0]) / s,
                    (a[:, 1, 0] - a[:, 0, 1]) / s,
                    s / 4,
                ],
                axis=1,
            )
        elif case == 1:
            s = 2 * np.sqrt(1 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2])
            q[sel] = np.stack(
                [
                    s / 4,
                    (a[:, 0, 1] + a[:, 1, 0]) / s,
                    (a[:, 0, 2] + a[:, 2, 0]) / s,
                    (a[:, 2, 1] - a[:, 1, 2]) / s,
                ],
                axis=1,
            )
        elif case == 2:
            s = 2 * np.sqrt(1 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2])
            q[sel] = np.stack(
                [
                    (a[:, 0, 1] + a[:, 1, 0]) / s,
                    s / 4,
                    (a[:, 1, 2] + a[:, 2, 1]) / s,
                    (a[:, 0, 2] - a[:, 2, 0]) / s,
                ],
                axis=1,
            )
        else:
            s = 2 * np.sqrt(1 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1])
            q[sel] = np.stack(
                [
                    (a[:, 0, 2] + a[:, 2, 0]) / s,
                    (a[:, 1, 2] + a[:, 2, 1]) / s,
                    s / 4,
                    (a[:, 1, 0] - a[:, 0, 1]) / s,
                ],
                axis=1,
            )
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(r.shape[:-2] + (4,))


def frame_from_z(z: np.ndarray, x_hint: np.ndarray | None = None) -> np.ndarray:
    """A right-handed rotation whose z axis is ``z`` and whose x axis is closest to ``x_hint``.

    Args:
        z: (3,) direction (normalised here).
        x_hint: (3,) preferred x direction; any direction not parallel to z (default: the one of
            the unit axes least aligned with z).
    Returns:
        (3, 3) rotation matrix with columns x, y, z.
    """
    z = np.asarray(z, dtype=float)
    z = z / np.linalg.norm(z)
    if x_hint is None:
        x_hint = np.eye(3)[np.argmin(np.abs(z))]
    x = np.asarray(x_hint, dtype=float) - np.dot(x_hint, z) * z
    if np.linalg.norm(x) < 1e-9:
        x = np.eye(3)[np.argmin(np.abs(z))] - z[np.argmin(np.abs(z))] * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def pca_plane(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centroid (3,), unit normal (3,)) of the total-least-squares plane of (3, N) points."""
    centre = pts.sum(axis=1) / pts.shape[1]
    d = pts - centre[:, None]
    _, vecs = np.linalg.eigh(d @ d.T)
    return centre, vecs[:, 0]


def pose_matrix(pose, name: str = "a pose") -> np.ndarray:
    """(4, 4) transform of a pose given as x y z [m] qx qy qz qw (a ROS parameter's order).

    Raises:
        FrameError: not 7 finite numbers, or a zero quaternion (the message names ``name``).
    """
    values = np.asarray(pose, dtype=float)
    if values.shape != (7,) or not np.all(np.isfinite(values)) or np.linalg.norm(values[3:]) < 1e-9:
        raise FrameError(
            f"{name} must be 7 finite numbers x y z qx qy qz qw with a non-zero quaternion, got {list(pose)}"
        )
    return transform(quat_to_matrix(values[3:]), values[:3])


def pose_tuple(matrix: np.ndarray) -> tuple[float, ...]:
    """A (4, 4) transform as x y z [m] qx qy qz qw, the inverse of ``pose_matrix``."""
    return tuple(float(v) for v in np.concatenate([matrix[:3, 3], matrix_to_quat(matrix[:3, :3])]))


class TransformTree:
    """Static transforms, one per child frame, as ``/tf_static`` carries them.

    ``set(parent, child, matrix)`` stores the pose of ``child`` in ``parent``
    (``p_parent = matrix @ p_child``); ``lookup(frame, target)`` composes the edges through the
    two frames' common root. Frame names are compared without a leading slash, as tf2 does.
    """

    def __init__(self) -> None:
        self._edges: dict[str, tuple[str, np.ndarray]] = {}

    def set(self, parent: str, child: str, matrix: np.ndarray) -> None:
        """Store (or replace) ``child``'s pose in ``parent``.

        Raises:
            FrameError: an empty frame name, a non-finite transform, or an edge that would
                close a loop (the tree keeps its edges).
        """
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if not parent or not child:
            raise FrameError(f"a transform needs two frame names, got {parent!r} -> {child!r}")
        matrix = np.asarray(matrix, dtype=float)
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise FrameError(f"the transform {parent} -> {child} is not a finite (4, 4) matrix")
        if child in self._chain(parent):
            raise FrameError(f"{parent} -> {child} would close a loop in the tree")
        self._edges[child] = (parent, matrix)

    def lookup(self, frame: str, target: str) -> np.ndarray | None:
        """(4, 4) pose of ``target`` in ``frame``; None when the two are not connected."""
        root_a, a = self._root(frame.lstrip("/"))
        root_b, b = self._root(target.lstrip("/"))
        if root_a != root_b:
            return None
        return np.linalg.solve(a, b)

    def _chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to the root."""
        chain = [frame]
        while chain[-1] in self._edges:
            chain.append(self._edges[chain[-1]][0])
        return chain

    def _root(self, frame: str) -> tuple[str, np.ndarray]:
        """The root above ``frame`` and ``frame``'s pose in it."""
        pose = np.eye(4)
        while frame in self._edges:
            frame, edge = self._edges[frame]
            pose = edge @ pose
        return frame, pose
