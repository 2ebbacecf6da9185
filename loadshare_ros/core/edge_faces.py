"""The thin faces along the borders of a large face, for the pre-planner (``core.grasps``).

A table top's or a seat's 2-3 cm edge holds two or three rows of voxels that RANSAC
(``core.faces``) cannot fit well; it is read instead from the points just behind each border of
the top (``edge_faces``): its thickness is what the hand closes across.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from loadshare_ros.core.faces import Face
from loadshare_ros.core.frames import cross

if TYPE_CHECKING:  # grasps imports this module
    from loadshare_ros.core.grasps import PrePlannerConfig


def same_place(f: Face, g: Face, distance: float, angle: float = 30.0) -> bool:
    """Two faces facing the same way (within ``angle`` degrees) with centres within their thickness."""
    return (
        np.dot(f.normal, g.normal) > np.cos(np.radians(angle))
        and np.linalg.norm(f.centre - g.centre) < max(f.lengths[1], g.lengths[1]) / 2 + 2 * distance
    )


def edge_faces(
    face: Face, loc: np.ndarray, known: list[Face], thin: float, config: PrePlannerConfig
) -> list[Face]:
    """Thin faces along the sides of a face, from the points just behind its borders.

    A table top's 2-3 cm edge holds only two or three rows of voxels: too few for a plane of its
    own, or taken by the top's band. Its thickness is read instead from the points within a band
    of the top's border that lie behind the top: per 2 cm slot along the border the deepest
    point still attached to the face (``_attached_depth``: a crate's far wall, seen across the
    open crate behind its near wall's rim, is not the rim), and the median over the slots (so
    that a leg flush with the edge does not count).
    A side gives a face when that thickness is at most ``thin``, the slots along the side are
    filled (``face.min_fill``) and no face is already there.

    Returns:
        The new faces (``indices``: the band's points down to the thickness, so they are not
        obstacles of the edge's own grasps).
    """
    c, d = config, config.face_plane_distance
    depth = -loc[2]
    behind = (depth > d / 2) & (depth <= c.gripper_max_opening)
    found: list[Face] = []
    for b in (0, 1):  # the sides at +-lengths[b]/2 along axes[b] run along axes[a]
        a = 1 - b
        along = np.abs(loc[a]) <= face.lengths[a] / 2
        for sign in (-1.0, 1.0):
            band = np.flatnonzero(behind & along & (np.abs(loc[b] - sign * face.lengths[b] / 2) <= 2 * d))
            if len(band) < max(c.face_min_points // 2, 3):
                continue
            slot = np.floor((loc[a, band] + face.lengths[a] / 2) / 0.02).astype(np.int64)
            deepest = _attached_depth(slot, depth[band], 2 * d)
            filled = np.sort(deepest[deepest > 0])
            if not len(filled):  # nothing behind the border is attached to the face
                continue
            thickness = float(filled[(len(filled) - 1) // 2] + filled[len(filled) // 2]) / 2  # the median
            fill = np.count_nonzero(deepest > 0) / len(deepest)
            if not max(d, 3 * face.rms) <= thickness <= thin or fill < c.face_min_fill:
                continue
            normal = sign * face.axes[b]
            axes = np.vstack([face.axes[a], cross(normal, face.axes[a])])
            lengths = np.array([face.lengths[a], thickness])
            if lengths[1] > lengths[0]:
                axes, lengths = np.vstack([axes[1], -axes[0]]), lengths[::-1]
            region = band[depth[band] <= thickness + d]  # deeper points (a flush leg) stay obstacles
            edge = Face(
                face.centre + normal * face.lengths[b] / 2 - face.normal * thickness / 2,
                normal,
                axes,
                lengths,
                fill,
                0.0,
                region,
            )
            if not any(same_place(edge, f, d) for f in known + found):
                found.append(edge)
    return found


def _attached_depth(slot: np.ndarray, depth: np.ndarray, gap: float) -> np.ndarray:
    """Per slot, the depth [m] where the points behind a border first stop (a gap > ``gap``).

    Args:
        slot: (N,) int slot index of each point (>= 0).
        depth: (N,) depth of each point behind the face [m], > 0.
    Returns:
        (slot.max() + 1,) the deepest depth of each slot's first run of points that starts
        within ``gap`` of the face; 0 where a slot has none.
    """
    order = np.lexsort((depth, slot))
    s, z = slot[order], depth[order]
    first = np.r_[True, s[1:] != s[:-1]]
    run = np.cumsum(first | np.r_[True, np.diff(z) > gap]) - 1  # run id of each point
    run_end = np.r_[np.flatnonzero(np.diff(run)), len(run) - 1]  # last point of each run
    out = np.zeros(s.max() + 1)
    starts = np.flatnonzero(first)
    attached = z[starts] <= gap
    out[s[starts[attached]]] = z[run_end[run[starts[attached]]]]
    return out
