"""The hand swept along one closing side of a face (``grasps``): its boxes, the candidates spread
along the side, the openings tried and what each candidate collides with."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from loadshare_ros.core.faces import Face
from loadshare_ros.core.frames import cross

if TYPE_CHECKING:
    from loadshare_ros.core.grasps import PrePlannerConfig

# The reasons a single candidate is rejected, in the order they are checked.
CANDIDATE_REJECTIONS = ("no_surface", "support_collision", "human_collision", "object_collision")
NO_SURFACE, SUPPORT, HUMAN, OBJECT = range(1, len(CANDIDATE_REJECTIONS) + 1)

# (8, 3) the corners of a box as indices (0: min, 1: max) per axis.
_CORNERS = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(-1, 3)


def hand_boxes(config: PrePlannerConfig, opening: float, swept: float = 0.0) -> np.ndarray:
    """The hand's boxes in the grasp frame when opened to ``opening``.

    Args:
        opening: distance between the opposed fingers' inner faces [m].
        swept: extend every box this far back along -z (the approach sweep) [m].
    Returns:
        (4, 2, 3) boxes (min, max corners): palm, the two fingers on +y, the finger on -y [m].
    """
    c = config
    half_palm = c.gripper_palm_width / 2
    inner = opening / 2
    outer = inner + c.gripper_finger_thickness
    hw, sx = c.gripper_finger_width / 2, c.gripper_finger_spread / 2
    z0 = -c.gripper_palm_depth - swept
    zf = c.gripper_finger_depth
    return np.array(
        [
            [[-half_palm, -half_palm, z0], [half_palm, half_palm, 0.0]],
            [[-sx - hw, inner, z0], [-sx + hw, outer, zf]],
            [[sx - hw, inner, z0], [sx + hw, outer, zf]],
            [[-hw, -outer, z0], [hw, -inner, zf]],
        ]
    )


def side_candidates(
    face: Face,
    j: int,
    loc: np.ndarray,
    obstacles: np.ndarray,
    s_point: np.ndarray,
    s_normal: np.ndarray,
    human: np.ndarray | None,
    config: PrePlannerConfig,
    margin: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The candidates closing across ``face.axes[j]``, spread along the other side.

    A candidate with no point of the face under the palm's centre, a finger wide each way,
    presses on nothing (``no_surface``): the rectangle fitted to a face seen in part (a seat's
    corner beyond its visible outline, a leg's border where the seat hides it) reaches past the
    object, and a crate's wall has its handle's hole. An edge's points are the rows along its
    borders, not its middle: there, a finger wide anywhere across it.

    Args:
        loc: (3, N) the object's points in the face frame (rows along axes[0], axes[1],
            normal; ``Face.local_rows``) [m].
        obstacles: (3, M) the points the swept hand can reach, in the face frame [m].
        margin: the hand's boxes grow by this much against the obstacles [m].
    Returns:
        rot: (3, 3) the candidates' common rotation; positions: (K, 3) [m]; opening: (K,) the
        narrowest free opening of each, 0 where none is [m]; first: (K,) the reasons
        (``CANDIDATE_REJECTIONS``: ``no_surface``, else ``collisions`` of the first opening tried).
    """
    c = config
    # the palm's contact: the face's own noisy points in front of it are the surface it presses on
    contact = face.noise(c.face_plane_distance)
    width, length = face.lengths[j], face.lengths[1 - j]
    y = face.axes[j]
    z = -face.normal
    rot = np.column_stack([cross(y, z), y, z])
    n = int(np.floor((length - c.gripper_finger_width) / c.candidate_spacing + 1e-9)) + 1
    offsets = (np.arange(n) - (n - 1) / 2) * c.candidate_spacing
    positions = face.centre + offsets[:, None] * rot[:, 0]
    to_face = np.vstack([face.axes, face.normal])  # rows: the face frame's axes
    local_obstacles = (to_face @ rot).T @ obstacles
    half = c.gripper_finger_width / 2
    if face.lengths[1] <= c.thin:
        surface, across = loc[:, face.indices], np.inf
    else:  # on its plane: a face seen in depth layers has the other layers' points
        surface, across = loc[:, np.abs(loc[2]) <= face.noise(c.face_plane_distance)], half
    surface_x, surface_y = (to_face @ rot)[:, :2].T @ surface
    along = np.sort(surface_x[np.abs(surface_y) <= across])
    touching = np.searchsorted(along, offsets + half, side="right") > np.searchsorted(along, offsets - half)
    # The narrowest opening that is free: the fingers open wider where the faces they close on
    # are noisier than the clearance (a crate's wall seen from 2 m).
    opening, pending = np.zeros(n), np.flatnonzero(touching)
    first = np.where(touching, 0, NO_SURFACE)
    for k, clearance in enumerate(clearances(c, width)):  # each wider one for the candidates still hit
        reason = collisions(
            rot,
            face.centre,
            offsets[pending],
            width + 2 * clearance,
            local_obstacles,
            s_point,
            s_normal,
            human,
            c,
            margin,
            contact,
        )
        if k == 0:  # the rejections counted are the first opening's
            first[pending] = reason
        opening[pending[reason == 0]] = width + 2 * clearance
        pending = pending[reason != 0]
        if not len(pending):
            break
    return rot, positions, opening, first


def clearances(config: PrePlannerConfig, width: float) -> list[float]:
    """The clearances tried around a face of ``width``: ``gripper.clearance``, then doubled up to
    ``gripper.max_clearance`` while the opening fits ``gripper.max_opening``."""
    c = config
    out = [c.gripper_clearance]
    while 0 < 2 * out[-1] <= c.gripper_max_clearance + 1e-12 and width + 4 * out[-1] <= c.gripper_max_opening:
        out.append(2 * out[-1])
    return out


def collisions(
    rot: np.ndarray,
    centre: np.ndarray,
    offsets: np.ndarray,
    opening: float,
    obstacles: np.ndarray,
    s_point: np.ndarray,
    s_normal: np.ndarray,
    human: np.ndarray | None,
    config: PrePlannerConfig,
    margin: float,
    contact: float,
) -> np.ndarray:
    """First failing check of each candidate of one face and closing side (0 = none).

    The candidates differ only by their offset along x, so the obstacles are expressed once in
    the frame at the face's centre and each box test becomes an interval test along x: sorted
    x coordinates and two binary searches per box and candidate.

    Args:
        rot: (3, 3) the candidates' common rotation (columns x, y, z).
        centre: (3,) the face's centre; candidate k sits at centre + offsets[k] * x [m].
        offsets: (K,) candidate offsets along x [m].
        opening: the hand's opening (``hand_boxes``) [m].
        obstacles: (3, M) object points outside the grasped face's region, in the frame of
            ``rot`` at ``centre`` (rows x, y, z) [m].
        margin: the boxes grow by this much against the obstacle points [m].
        contact: the palm stops this far in front of the contact against the obstacles: the
            points nearer are the noise of the face and of the faces adjacent to it [m].
    Returns:
        (K,) int: 0 free, else 1 + the index of the reason in ``CANDIDATE_REJECTIONS``
        (``SUPPORT``, ``HUMAN``, ``OBJECT``).
    """
    boxes = hand_boxes(config, opening, swept=config.approach_clearance)
    boxes[0, 1, 2] = -contact
    reason = np.zeros(len(offsets), dtype=int)
    # Support: the lowest corner of every box (a box's height is linear in its corners).
    local = boxes[:, _CORNERS, [0, 1, 2]]  # (B, 8, 3)
    base = (centre - s_point) @ s_normal + local @ (rot.T @ s_normal)  # (B, 8)
    low = base.min(axis=(0, 1)) + offsets * (rot[:, 0] @ s_normal)  # x-offset shifts every corner
    reason[low < config.support_margin] = SUPPORT
    if human is not None and config.human_radius > 0:
        h = (np.asarray(human, dtype=float) - centre) @ rot  # the human grasp in the face frame
        shift = np.zeros((len(offsets), 1, 3))
        shift[:, 0, 0] = offsets
        lo, hi = boxes[:, 0] + shift, boxes[:, 1] + shift  # (K, B, 3)
        gap = np.linalg.norm(h - np.clip(h, lo, hi), axis=2).min(axis=1)
        reason[(reason == 0) & (gap < config.human_radius)] = HUMAN
    if obstacles.shape[1]:
        x, y, z = obstacles
        # A cloud sampled every `margin` shows a surface up to that far short of its true end.
        grown = boxes + np.array([[-margin], [margin]])[None]
        grown[0, 1, 2] = boxes[0, 1, 2]
        lo, hi = grown[:, 0], grown[:, 1]  # (B, 3)
        # (B, M): the obstacles within each box's y and z extent, every box at once
        inside = (y > lo[:, 1:2]) & (y < hi[:, 1:2]) & (z > lo[:, 2:3]) & (z < hi[:, 2:3])
        hit = np.zeros(len(offsets), dtype=bool)
        for box_lo, box_hi, box_inside in zip(lo[:, 0], hi[:, 0], inside):  # a loop over the hand's parts
            xs = np.sort(x[box_inside])
            hit |= np.searchsorted(xs, offsets + box_hi) > np.searchsorted(xs, offsets + box_lo, side="right")
        reason[(reason == 0) & hit] = OBJECT
    return reason
