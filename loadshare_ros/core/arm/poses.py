"""Grasp poses and wrenches between the messages' form and the arm's grasp frames."""

from __future__ import annotations

import numpy as np

from loadshare_ros.core.arm.config import ArmError
from loadshare_ros.core.errors import FrameError
from loadshare_ros.core.frames import quat_to_matrix


def grasp_transforms(positions: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """(N, 4, 4) transforms of N grasp poses: positions (N, 3) [m], quaternions (N, 4) x y z w.

    Raises:
        ArmError: a position or quaternion is not finite, or a quaternion is zero.
    """
    positions, quats = np.asarray(positions, dtype=float), np.asarray(quats, dtype=float)
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(quats))):
        raise ArmError("grasp poses contain NaN or inf")
    try:
        rot = quat_to_matrix(quats)
    except FrameError as exc:
        raise ArmError(f"grasp poses: {exc}") from exc
    t = np.tile(np.eye(4), (len(positions), 1, 1))
    t[:, :3, :3], t[:, :3, 3] = rot, positions
    return t


def wrench_in_grasp_frame(
    force: np.ndarray, torque: np.ndarray, about: np.ndarray, grasp: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A wrench (cloud-frame axes, torque about the point ``about``) at the grasp frame.

    The torque is moved to the grasp frame's origin (tau' = tau + (about - origin) x f, the same
    wrench on the object) and both vectors are expressed in the grasp frame's axes.

    Args:
        force, torque: (3,) [N], [N m]; about: (3,) [m]; grasp: (4, 4) grasp pose, cloud frame.
    Returns:
        (force (3,), torque (3,)) in the grasp frame.
    """
    r, origin = grasp[:3, :3], grasp[:3, 3]
    moved = np.asarray(torque) + np.cross(np.asarray(about) - origin, force)
    return r.T @ np.asarray(force), r.T @ moved
