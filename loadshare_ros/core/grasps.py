"""EGA5 surface grasps on the rectangular faces of an object, validated with a simplified hand.

Grasp pose (docs/interface.md "Frames and conventions"): position = the grasp point on the face
(centre of the palm contact); z = approach direction, from the hand into the object (minus the
face's outward normal); y = the fingers' closing direction, along one side of the rectangle;
x = y x z, along the other side.

A face is graspable across a side (y along it) when the side's length plus twice
``gripper.clearance`` fits within ``gripper.max_opening`` and the object reaches at least
``gripper.finger_width`` behind the face for the fingers to close on (measured from the points
behind the face's footprint, e.g. the adjacent faces, and for an upward face from the support).
Candidates are spread along the other side every ``candidate_spacing``, inset by half a finger
width from its ends; one with no point of the face under the palm's centre (a fitted
rectangle's corner beyond what the camera saw of it, a handle's hole) is not a grasp.

Besides the fitted faces (``core.faces``), the thin faces along the borders of a large face (a
table top's or a seat's 2-3 cm edge, two or three rows of voxels that RANSAC cannot fit well)
are read from the points just behind each border (``core.edge_faces``): their thickness is what
the hand closes across.

The hand is a Barrett-style model of boxes in the grasp frame (`hand_sweep.hand_boxes`): a palm behind the
contact and three fingers (two on +y, one on -y) opened to the face's width plus the clearance
on each side (doubled, up to ``gripper.max_clearance``, where that collides), reaching
``gripper.finger_depth`` behind the face. Each box is swept along z from
``approach_clearance`` before the grasp to the grasp pose; a candidate is rejected when the
swept hand goes below the support plane (plus ``support_margin``), contains a point of the
object outside the grasped face's region (against those points the boxes grow by the cloud's
point spacing, at most half the clearance: a sampled surface may end that far beyond its last
point), or reaches into the sphere of ``human_radius`` around the human's grasp.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from loadshare_ros.core.cog import CogError, mirror_completed
from loadshare_ros.core.edge_faces import edge_faces, same_place
from loadshare_ros.core.errors import ConfigError, LoadshareError
from loadshare_ros.core.faces import FACE_REJECTIONS, Face, FaceError, FaceFit, as_rows, fit_faces
from loadshare_ros.core.frames import matrix_to_quat
from loadshare_ros.core.hand_sweep import CANDIDATE_REJECTIONS, side_candidates
from loadshare_ros.core.params import check_ranges, param
from loadshare_ros.core.pointcloud import measured_mask

# Rejection reasons of a (face, closing side) pair (those of single candidates: hand_sweep).
SIDE_REJECTIONS = ("too_wide", "too_narrow", "no_depth")


class GraspError(LoadshareError):
    """Inputs the pre-planner cannot plan on (no usable cloud, a bad support plane).

    Attributes:
        reason: what is wrong.
        n_points: finite object points received.
    """

    def __init__(self, reason: str, n_points: int = 0) -> None:
        self.reason = reason
        self.n_points = n_points
        super().__init__(reason)


@dataclasses.dataclass(frozen=True)
class PrePlannerConfig:
    """Parameters of the pre-planner (``ega_preplanner`` node, ``config/loadshare.yaml``).

    The defaults model a Barrett BH8-282 (palm about 9 cm, fingers 2.5 cm wide, fingertips
    spanning roughly 0.3 m spread out). ``gripper.max_opening`` = 0.36 m between the fingers'
    inner faces is chosen so that the hand closes across the paper's box on its 0.30 m side
    (measured up to ~0.31 m from a Kinect cloud, plus 1.5 cm clearance on each side = 0.34 m)
    and across a table top's 2-3 cm edge, but not across the box's 0.40 m side; the box's
    0.20 m height is never closed across because the lower finger would go under the box.
    """

    gripper_max_opening: float = param(
        0.36,
        "gripper.max_opening",
        "largest distance between the opposed fingers' inner faces [m]",
        0.01,
        2.0,
    )
    gripper_finger_width: float = param(
        0.025,
        "gripper.finger_width",
        "finger width along the face [m]; also the least object depth behind a face",
        0.001,
        0.2,
    )
    gripper_clearance: float = param(
        0.015, "gripper.clearance", "gap between each open finger and the face's edge [m]", 0.0, 0.1
    )
    gripper_max_clearance: float = param(
        0.06, "gripper.max_clearance", "where the clearance collides, it is doubled up to this [m]", 0.0, 0.5
    )
    gripper_finger_depth: float = param(
        0.04,
        "gripper.finger_depth",
        "how far the fingertips reach behind the face when closing [m]",
        0.005,
        0.3,
    )
    gripper_finger_thickness: float = param(
        0.02, "gripper.finger_thickness", "finger thickness along the closing direction [m]", 0.001, 0.1
    )
    gripper_finger_spread: float = param(
        0.05,
        "gripper.finger_spread",
        "distance between the two fingers on one side, centre to centre [m]",
        0.0,
        0.3,
    )
    gripper_palm_width: float = param(0.09, "gripper.palm_width", "palm side (square) [m]", 0.01, 0.5)
    gripper_palm_depth: float = param(
        0.08,
        "gripper.palm_depth",
        "palm (with wrist) length along the approach behind the contact [m]",
        0.01,
        0.5,
    )
    face_plane_distance: float = param(
        0.01, "face.plane_distance", "RANSAC inlier distance of face planes [m]", 0.001, 0.1
    )
    face_min_points: int = param(50, "face.min_points", "fewest points of a face", 3, 1000000)
    face_min_fill: float = param(
        0.6, "face.min_fill", "smallest fraction of a face's rectangle covered by points", 0.0, 1.0
    )
    face_max_planes: int = param(16, "face.max_planes", "RANSAC planes extracted at most", 1, 100)
    face_iterations: int = param(128, "face.iterations", "plane hypotheses per RANSAC round", 8, 100000)
    face_mirror_hidden: bool = param(
        True,
        "face.mirror_hidden",
        "complete the object's hidden side "
        "by its footprint's mirror symmetry (as cog.method mirrored): a "
        "hidden top edge gets candidates, hidden legs are obstacles",
    )
    face_hidden_edges: bool = param(
        True,
        "face.hidden_edges",
        "a top's or a seat's border seen only from above, with nothing behind it, gets an edge "
        "as thick as the face's seen edges (the far side of a top); off: only seen edges",
    )
    candidate_spacing: float = param(
        0.03, "candidate_spacing", "distance between candidates along a face [m]", 0.001, 1.0
    )
    approach_clearance: float = param(
        0.10,
        "approach_clearance",
        "the hand is swept from this far before the grasp pose along the approach [m]",
        0.0,
        1.0,
    )
    support_margin: float = param(
        0.005, "support_margin", "least height of the hand above the support plane [m]", 0.0, 0.1
    )
    human_radius: float = param(
        0.10,
        "human_radius",
        "radius of the sphere around the human grasp the hand must stay out of [m]",
        0.0,
        1.0,
    )

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.gripper_finger_spread + self.gripper_finger_width > self.gripper_palm_width:
            raise ConfigError(
                "gripper.finger_spread + gripper.finger_width must fit the palm "
                f"({self.gripper_finger_spread} + {self.gripper_finger_width} > "
                f"{self.gripper_palm_width})"
            )
        if 2 * self.gripper_clearance >= self.gripper_max_opening:
            raise ConfigError("gripper.max_opening must exceed twice gripper.clearance")

    @property
    def thin(self) -> float:
        """[m] a face this thin is an edge: two or three rows of voxels."""
        return 4 * self.face_plane_distance


@dataclasses.dataclass(frozen=True)
class GraspPlan:
    """Candidate grasps of one object cloud.

    Attributes:
        positions: (K, 3) grasp points on the faces [m].
        rotations: (K, 3, 3) grasp frames (columns x, y, z, see the module docstring).
        quats: (K, 4) the same as quaternions (x, y, z, w).
        face: (K,) index into ``faces`` of each candidate's face.
        opening: (K,) hand opening of each candidate (face width + 2 clearance, the clearance
            widened where needed, see ``gripper.max_clearance``) [m].
        faces: the faces planned on: the fitted large faces, the fitted thin ones, then the edges
            read along the large faces' borders.
        rejected_faces: count of rejected patches by reason (``faces.FACE_REJECTIONS``).
        rejected_sides: count of (face, closing side) pairs rejected by reason (``SIDE_REJECTIONS``).
        rejected_candidates: count of candidates rejected by reason (``CANDIDATE_REJECTIONS``,
            the first failing check in that order).
    """

    positions: np.ndarray
    rotations: np.ndarray
    quats: np.ndarray
    face: np.ndarray
    opening: np.ndarray
    faces: tuple[Face, ...]
    rejected_faces: dict[str, int]
    rejected_sides: dict[str, int]
    rejected_candidates: dict[str, int]

    def __len__(self) -> int:
        return len(self.positions)


def plan_grasps(
    points: np.ndarray,
    support: tuple[np.ndarray, np.ndarray] | None,
    config: PrePlannerConfig,
    human: np.ndarray | None = None,
    viewpoint: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> GraspPlan:
    """EGA5 surface grasps on the faces of an object's partial cloud.

    Args:
        points: (N, 3) float32 object points [m], the support plane removed; rows beyond
            ``pointcloud.MAX_COORDINATE`` (NaN, Inf, a driver's 1e30) and exact duplicates are
            dropped.
        support: (point (3,), unit normal (3,) pointing up) of the support plane [m].
        config: the pre-planner's parameters.
        human: (3,) the human's grasp point [m], or None when not known.
        viewpoint: (3,) the sensor position [m] (outward normals point to its side).
    Returns:
        The candidates (possibly none) with the faces and rejection counts.
    Raises:
        GraspError: no support plane, a non-finite or zero support normal, or too few points.
    """
    s_point, s_normal = _support_plane(support)
    points = np.asarray(points).reshape(-1, 3)
    points = points[measured_mask(points)]
    # a twin adds nothing to a face, and the fitting takes the spacing to the nearest point
    _, first = np.unique(points, axis=0, return_index=True)
    points = points[np.sort(first)]
    c = config
    fit, pts = _fit(points, c, s_point, s_normal, viewpoint)
    rejected_sides = dict.fromkeys(SIDE_REJECTIONS, 0)
    rejected_cands = dict.fromkeys(CANDIDATE_REJECTIONS, 0)
    faces = _planned_faces(fit, pts, c, s_normal, len(points))
    # Against the cloud, the hand grows by the point spacing (at most half the clearance, so the
    # faces the fingers close on stay clear).
    margin = min(fit.spacing, c.gripper_clearance / 2)
    out_pos, out_rot, out_face, out_open = [], [], [], []
    for fi, face in enumerate(faces):
        loc = face.local_rows(pts)  # once per face; non-finite points fail every comparison below
        depth = _depth_behind(face, loc, c.face_plane_distance, s_point, s_normal)
        obstacles = _obstacles(face, loc, c, margin)
        for j in (0, 1):
            side = _side_rejection(face.lengths[j], face.lengths[1 - j], depth, c)
            if side is not None:
                rejected_sides[side] += 1
                continue
            rot, positions, opening, first = side_candidates(
                face, j, loc, obstacles, s_point, s_normal, human, c, margin
            )
            for k, name in enumerate(CANDIDATE_REJECTIONS, start=1):
                rejected_cands[name] += int(np.count_nonzero((first == k) & (opening == 0)))
            ok = opening > 0
            out_pos.append(positions[ok])
            out_rot.append(np.repeat(rot[None], np.count_nonzero(ok), axis=0))
            out_face.append(np.full(np.count_nonzero(ok), fi))
            out_open.append(opening[ok])
    positions = np.vstack(out_pos) if out_pos else np.zeros((0, 3))
    rotations = np.concatenate(out_rot) if out_rot else np.zeros((0, 3, 3))
    quats = matrix_to_quat(rotations) if len(rotations) else np.zeros((0, 4))
    return GraspPlan(
        positions,
        rotations,
        quats,
        np.concatenate(out_face) if out_face else np.zeros(0, dtype=int),
        np.concatenate(out_open) if out_open else np.zeros(0),
        tuple(faces),
        {k: fit.rejected[k] for k in FACE_REJECTIONS},
        rejected_sides,
        rejected_cands,
    )


def _fit(
    points: np.ndarray,
    config: PrePlannerConfig,
    s_point: np.ndarray,
    s_normal: np.ndarray,
    viewpoint: tuple[float, float, float],
) -> tuple[FaceFit, np.ndarray]:
    """The faces fitted to ``points`` (N, 3), and the points as rows (3, N'), followed by the
    hidden side's mirror images when ``face.mirror_hidden`` (after them, so that the faces'
    indices still hold)."""
    c = config
    try:
        fit = fit_faces(
            points,
            c.face_plane_distance,
            c.face_min_points,
            c.face_min_fill,
            c.face_max_planes,
            c.face_iterations,
            (s_point, s_normal),
            viewpoint,
        )
    except FaceError as exc:
        raise GraspError(str(exc), exc.n_points) from exc
    pts = as_rows(points)
    if c.face_mirror_hidden:
        pts = np.hstack([pts, as_rows(_hidden_points(points, pts, s_point, s_normal))])
    return fit, pts


def _obstacles(face: Face, loc: np.ndarray, config: PrePlannerConfig, margin: float) -> np.ndarray:
    """(3, M) the points outside the face's region that the swept hand can reach, in the face
    frame; ``loc`` (3, N) all of them (``Face.local_rows``), the hand grown by ``margin`` [m]."""
    c = config
    reach_z = (-c.gripper_finger_depth - margin, c.gripper_palm_depth + c.approach_clearance + margin)
    reach_xy = (
        max(
            c.gripper_palm_width / 2,
            c.gripper_finger_spread / 2 + c.gripper_finger_width / 2,
            max(c.gripper_clearance, c.gripper_max_clearance) + c.gripper_finger_thickness,
        )
        + margin
    )
    half = face.lengths / 2 + reach_xy
    reach = (
        (loc[2] > reach_z[0])
        & (loc[2] < reach_z[1])
        & (np.abs(loc[0]) < half[0])
        & (np.abs(loc[1]) < half[1])
    )
    reach[face.indices] = False
    return loc.compress(reach, axis=1)


def _support_plane(support: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
    """The support's (point (3,), unit normal (3,)) as float arrays, the normal normalised.

    Raises:
        GraspError: no support plane, or a non-finite point or zero normal.
    """
    if support is None:
        raise GraspError("no support plane: candidates cannot be checked against it")
    s_point, s_normal = (np.asarray(v, dtype=float).reshape(3) for v in support)
    norm = np.linalg.norm(s_normal)
    if not (np.all(np.isfinite(s_point)) and np.isfinite(norm) and norm > 1e-9):
        raise GraspError("support plane with a non-finite point or a zero normal")
    return s_point, s_normal / norm


def _hidden_points(
    points: np.ndarray, pts: np.ndarray, s_point: np.ndarray, s_normal: np.ndarray
) -> np.ndarray:
    """(M, 3) images of the object's hidden side by its footprint's mirror symmetry
    (``cog.mirror_completed``), none when there is nothing to mirror.

    Args:
        points: (N, 3) the object's points; pts: their ``as_rows``.
    """
    finite = np.count_nonzero(np.all(np.isfinite(pts), axis=0))
    try:
        return mirror_completed(points, s_point, s_normal)[finite:]
    except CogError:  # too few points or none above the support: nothing to mirror
        return np.zeros((0, 3))


def _planned_faces(
    fit: FaceFit, pts: np.ndarray, config: PrePlannerConfig, up: np.ndarray, seen: int
) -> list[Face]:
    """The faces to plan on: the fitted large faces, the fitted thin ones, then the edges read
    along the borders of the faces at least a palm wide (``edge_faces``), on each depth layer
    of a face (``FaceFit.layers``).

    Args:
        pts: (3, N) the object's points (rows x, y, z), with the mirrored hidden side if any.
        up: (3,) the support's unit normal.
        seen: how many of ``pts`` the camera saw (the first ones; the rest are mirror images).
    """
    c = config
    thin = c.thin
    big = [f for f in fit.faces if f.lengths[1] > thin]
    edges: list[Face] = []
    for face in fit.layers:
        if face.lengths[1] >= c.gripper_palm_width:
            edges += edge_faces(face, face.local_rows(pts), big + edges, thin, c, up, seen)
    # A fitted thin face where an edge was read is the same edge with a worse normal (PCA
    # across two or three rows of voxels, off by up to 45 degrees): keep the edge's.
    return (
        list(big)
        + [
            f
            for f in fit.faces
            if f.lengths[1] <= thin and not any(same_place(f, e, c.face_plane_distance, 45.0) for e in edges)
        ]
        + edges
    )


def _side_rejection(width: float, length: float, depth: float, config: PrePlannerConfig) -> str | None:
    """Why the hand cannot close across a face's side of ``width`` (``SIDE_REJECTIONS``), the
    face being ``length`` long the other way and the object ``depth`` deep behind it; None if
    it can."""
    c = config
    if width + 2 * c.gripper_clearance > c.gripper_max_opening:
        return "too_wide"
    if length < c.gripper_finger_width:
        return "too_narrow"
    if depth < c.gripper_finger_width:
        return "no_depth"
    return None


def _depth_behind(
    face: Face, loc: np.ndarray, distance: float, s_point: np.ndarray, s_normal: np.ndarray
) -> float:
    """How far the object reaches behind a face [m]: the deepest point over its footprint, and
    for a face looking up, its height above the support (the object stands on it).

    Args:
        loc: (3, N) the object's points in the face frame (``Face.local_rows``).
    """
    half = face.lengths / 2 + distance
    over = (np.abs(loc[0]) <= half[0]) & (np.abs(loc[1]) <= half[1])
    depth = float(max(0.0, -loc[2, over].min())) if over.any() else 0.0
    if np.dot(face.normal, s_normal) > np.cos(np.radians(30.0)):
        depth = max(depth, float(np.dot(face.centre - s_point, s_normal)))
    return depth
