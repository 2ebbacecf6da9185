"""Object reference, centre of gravity and the human's grasp from the target cloud, frame by frame.

The detector is a pure state machine: ``step(state, points, plane, config) -> (state, Update)``.

1. Waiting: the target's centroid is tracked; once its motion over the last ``reference_frames``
   frames (``fitted_motion``) is below ``stable_distance``, each of those frames overlaps the previous one
   (``STABLE_OVERLAP``) and the support plane is known, the object is latched: its reference
   (the union of those frames' points, which covers the sensor's noise better than one frame),
   the last frame as the object cloud, and the CoG (``cog.py``).
2. Latched: new points are the current target points farther than ``change_distance`` from the
   reference. A hand touching the object joins its cluster and brings such points; with at least
   ``min_new_points`` of them the frame's grasp estimate is the mean of the ``k_nearest`` new
   points closest to the reference (the paper's), moved onto the object's surface (its nearest
   reference point) with ``on_surface``. After ``grasp_frames`` consecutive such frames
   the grasp is reported: the mean of the last ``grasp_frames`` estimates, updated every frame
   while the hand stays; a frame without the hand restarts the count (sensor noise never lasts).
   The reference and the CoG stay latched whatever the hand does, until ``reset``.

With a state file the latched reference and the reported grasp survive a restart of the node
(``save_state``, ``load_state``): a respawned detector resumes mid-lift on the first frame that
still shows the saved object (``resume_overlap``) instead of latching the held object anew.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from loadshare_ros.core.cog import COG_METHODS, estimate_cog
from loadshare_ros.core.errors import LoadshareError
from loadshare_ros.core.params import check_ranges, param
from loadshare_ros.core.pointcloud import MAX_COORDINATE, measured_mask

# A still object's frame lies almost wholly within change_distance of the previous one; a cloud of
# noise or a moving target does not, however still its centroid.
STABLE_OVERLAP = 0.9
CELL_RANGE = 1 << 21  # cells per axis of a NearIndex grid (21-bit fields of an int64 key)
# A saved reference resumes when this fraction of its object cloud lies within change_distance of
# the first frame after the restart: the hand hides part of it; another or a moved object matches
# far less.
RESUME_OVERLAP = 0.6


class GraspInputError(LoadshareError):
    """A target cloud or support plane the detector cannot use (the state is left unchanged).

    Attributes:
        n_points: number of finite points in the cloud.
    """

    def __init__(self, message: str, n_points: int = 0) -> None:
        super().__init__(message)
        self.n_points = n_points


@dataclasses.dataclass(frozen=True)
class HumanGraspConfig:
    """Parameters of the ``human_grasp_detector`` node (``config/loadshare.yaml``)."""

    reference_frames: int = param(
        10,
        "reference_frames",
        "frames of the object alone, its centroid still, before its reference is latched",
        1,
        1000,
    )
    stable_distance: float = param(
        0.01,
        "stable_distance",
        "the target is still when its centroid moves less than this over reference_frames "
        "(the length of the least-squares line through the centroids) [m]",
        1e-4,
        1.0,
    )
    change_distance: float = param(
        0.02,
        "change_distance",
        "a target point farther than this from the reference is new (the hand) [m]",
        1e-3,
        1.0,
    )
    k_nearest: int = param(
        100, "k_nearest", "new points closest to the reference whose mean is the grasp location", 1, 100000
    )
    min_new_points: int = param(30, "min_new_points", "fewest new points that make a hand", 1, 100000)
    grasp_frames: int = param(
        3,
        "grasp_frames",
        "consecutive frames with a hand before the grasp is reported; the grasp is the mean of the last ones",
        1,
        100,
    )
    on_surface: bool = param(
        True,
        "grasp.on_surface",
        "move each grasp estimate to the nearest "
        "reference point: the paper's mean of new points lies a few cm "
        "outside the object, the grasp point is on its surface",
    )
    cog_method: str = param(
        "mirrored",
        "cog.method",
        "CoG estimator: 'mirrored' (visible surface "
        "completed by symmetry), 'support_box' (centre of the box on the support "
        "plane) or 'aabb' (the paper's camera-axis box)",
        choices=COG_METHODS,
    )
    cog_depth_step: float = param(
        0.0032,
        "cog.depth_step",
        "the camera's depth step at 1 m [m], as cloud_filter's cluster.depth_step: the "
        "mirrored CoG weighs the surface in cells at least this step at the object's range "
        "(a slanted surface's far rows are a step apart); 0: 1 cm cells",
        0.0,
        0.1,
    )
    state_file: str = param(
        "",
        "state_file",
        "file the latched object and the reported grasp are "
        "saved to, so that a restarted node resumes mid-lift (a launch file's "
        "respawn); empty: nothing saved",
    )

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclasses.dataclass(frozen=True, eq=False)
class NearIndex:
    """Points to ask "is a point within ``distance`` of one of them?" of, for whole clouds.

    A k-d tree, and the cells of a grid ``distance / 2`` wide that hold one of the points: a
    point in such a cell is within the cell's diagonal (0.87 ``distance``) of it, with no tree
    query. The current target repeats the reference's surface, so most of its points are
    answered by a lookup of their cell's key; the tree measures only the rest.

    Attributes:
        tree: k-d tree of the points.
        distance: the query distance [m].
        lo: (3,) the grid's origin, two cells below the points' least corner [m].
        keys: sorted int64 keys of the occupied cells (empty when the points span more than
            2^21 - 4 cells on an axis: then every query goes to the tree).
    """

    tree: cKDTree
    distance: float
    lo: np.ndarray
    keys: np.ndarray

    @classmethod
    def of(cls, points: np.ndarray, distance: float) -> NearIndex:
        lo = points.min(axis=0) - distance  # two cells: the first never holds a point, rounding aside
        fits = np.all((points.max(axis=0) - lo) / (distance / 2) < CELL_RANGE - 2)
        keys = np.unique(cls._keys(points, lo, distance)) if fits else np.zeros(0, np.int64)
        return cls(cKDTree(points), distance, lo, keys)

    @staticmethod
    def _keys(points: np.ndarray, lo: np.ndarray, distance: float) -> np.ndarray:
        # a point off the grid goes to its first or last cell on that axis, which never hold one
        # of the indexed points (the grid reaches a cell beyond them on either side)
        i = np.clip(np.floor((points - lo) / (distance / 2)), 0, CELL_RANGE - 1).astype(np.int64)
        return (i[:, 0] << 42) | (i[:, 1] << 21) | i[:, 2]

    def near(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: True for the points within ``distance`` of one of the indexed points."""
        near = np.zeros(len(points), dtype=bool)
        if len(self.keys):
            keys = self._keys(points, self.lo, self.distance)
            at = np.minimum(np.searchsorted(self.keys, keys), len(self.keys) - 1)
            near = self.keys[at] == keys
        rest = np.flatnonzero(~near)
        bounded, _ = self.tree.query(points[rest], distance_upper_bound=self.distance)
        near[rest] = np.isfinite(bounded)
        return near


@dataclasses.dataclass(frozen=True, eq=False)
class Reference:
    """The latched object.

    Attributes:
        points: (N, 3) the stable frames' points, one per cell of change_distance / 4 [m]: the
            reference for new points.
        cloud: (M, 3) float32 the last stable frame's points: the object alone [m].
        cog: (3,) centre of gravity [m].
        index: ``points`` for the queries within change_distance.
    """

    points: np.ndarray
    cloud: np.ndarray
    cog: np.ndarray
    index: NearIndex


@dataclasses.dataclass(frozen=True, eq=False)
class DetectorState:
    """Everything the detector remembers; ``DetectorState()`` is the reset state.

    Attributes:
        window: the last clouds (up to reference_frames) before latching.
        overlaps: per window cloud, the fraction of its points within change_distance of the
            previous cloud (1 for the first).
        reference: the latched object, or None.
        estimates: per-frame grasp estimates of the current run of frames with a hand.
        grasp: (3,) the last reported grasp [m], or None.
    """

    window: tuple = ()
    overlaps: tuple = ()
    reference: Reference | None = None
    estimates: tuple = ()
    grasp: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class Update:
    """What one frame changed, for the node to publish.

    Attributes:
        latched: the reference was latched on this frame (publish object_cloud and object_cog).
        grasp: (3,) the grasp to publish on this frame, or None.
        new_points: number of new points (0 before latching).
        motion: the target's motion over the window (``fitted_motion``) [m] (NaN once latched).
        overlap: smallest frame-to-frame overlap in the window (NaN once latched).
    """

    latched: bool = False
    grasp: np.ndarray | None = None
    new_points: int = 0
    motion: float = float("nan")
    overlap: float = float("nan")


def finite_points(points: np.ndarray) -> np.ndarray:
    """(N, 3) float64 rows of a cloud with finite coordinates within ``MAX_COORDINATE``.

    Raises:
        GraspInputError: not (N, 3), or no valid point.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise GraspInputError(f"target points must be (N, 3), got shape {points.shape}")
    valid = measured_mask(points)
    if not np.any(valid):
        raise GraspInputError(
            f"target cloud has no finite point within {MAX_COORDINATE:g} m (of {len(points)})"
        )
    return points[valid].astype(float)


def fitted_motion(centroids: np.ndarray) -> float:
    """How far [m] the target moved over (K, 3) centroids, one per frame: the length of the
    least-squares line through them, from the first frame to the last.

    A steady drift counts in full, but the jitter of a still target's centroid largely cancels. At
    1.5-2.5 m the depth steps and the voxels that flicker with them move a still object's
    centroid by up to 1.5 cm from frame to frame, more than any stillness bound that would still
    notice a moving one.
    """
    if len(centroids) < 2:
        return 0.0
    t = np.arange(len(centroids)) - (len(centroids) - 1) / 2.0
    slope = t @ (centroids - centroids.mean(axis=0)) / (t @ t)
    return float(np.linalg.norm(slope) * (len(centroids) - 1))


def new_points(reference: NearIndex, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points farther than the index's distance (change_distance) from the reference, and their
    distances.

    Args:
        reference: the reference points.
        points: (N, 3) current target points [m].
    Returns:
        ((K, 3) new points, (K,) their distances to the reference [m]).
    """
    new = points[~reference.near(points)]
    distance, _ = reference.tree.query(new)  # only the few new ones need their exact distance
    return new, distance


def first_per_cell(points: np.ndarray, cell: float) -> np.ndarray:
    """Indices of the first of the (N, 3) points in each occupied cell of a grid ``cell`` wide, in
    the cells' lexicographic order: ``np.unique(cells, axis=0, return_index=True)``'s, by a
    lexsort of the cell columns (4x faster than unique's sort of rows)."""
    cells = np.floor(points / cell).astype(np.int64)
    order = np.lexsort(cells.T[::-1])  # stable: the first point of a cell comes first
    ordered = cells[order]
    starts = np.ones(len(order), dtype=bool)
    starts[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    return order[starts]


def grasp_estimate(points: np.ndarray, distance: np.ndarray, k: int) -> np.ndarray:
    """(3,) mean of the ``k`` points with the smallest ``distance`` (all of them if fewer)."""
    if len(points) > k:
        points = points[np.argpartition(distance, k - 1)[:k]]
    return points.mean(axis=0)


def step(
    state: DetectorState,
    points: np.ndarray,
    plane: tuple[np.ndarray, np.ndarray] | None,
    config: HumanGraspConfig,
) -> tuple[DetectorState, Update]:
    """Advance the detector by one target cloud.

    Args:
        state: the state after the previous frame.
        points: (N, 3) target points [m], camera frame; non-finite rows are ignored.
        plane: (point (3,), up normal (3,)) of the support plane, or None if not known yet
            (the object is not latched before it is known, except with ``cog_method`` aabb).
        config: the parameters.
    Returns:
        The new state and what changed.
    Raises:
        GraspInputError: no finite point.
        CogError: the CoG cannot be estimated from the stable frame.
        The state is unchanged after either.
    """
    p = finite_points(points)
    if state.reference is None:
        return _wait(state, p, plane, config)
    ref = state.reference
    new, distance = new_points(ref.index, p)
    if len(new) < config.min_new_points:
        return dataclasses.replace(state, estimates=()), Update(new_points=len(new))
    estimate = grasp_estimate(new, distance, config.k_nearest)
    if config.on_surface:
        estimate = ref.points[ref.index.tree.query(estimate)[1]]
    estimates = (*state.estimates, estimate)[-config.grasp_frames :]
    if len(estimates) < config.grasp_frames:
        return dataclasses.replace(state, estimates=estimates), Update(new_points=len(new))
    grasp = np.mean(estimates, axis=0)
    return (
        dataclasses.replace(state, estimates=estimates, grasp=grasp),
        Update(grasp=grasp, new_points=len(new)),
    )


def _wait(state: DetectorState, p: np.ndarray, plane, config: HumanGraspConfig):
    overlap = 1.0
    if state.window:
        overlap = float(np.mean(NearIndex.of(state.window[-1], config.change_distance).near(p)))
    window = (*state.window, p)[-config.reference_frames :]
    overlaps = (*state.overlaps, overlap)[-config.reference_frames :]
    motion = fitted_motion(np.array([w.mean(axis=0) for w in window]))
    least = min(overlaps[1:], default=1.0)
    stable = (
        len(window) == config.reference_frames and motion < config.stable_distance and least >= STABLE_OVERLAP
    )
    if not stable or (plane is None and config.cog_method != "aabb"):
        return (
            dataclasses.replace(state, window=window, overlaps=overlaps),
            Update(motion=motion, overlap=least),
        )
    union = np.concatenate(window)
    # One point per cell of a quarter of change_distance: the frames repeat the same surface, and
    # a point moves by at most the cell's diagonal (0.43 change_distance) for a query 3-4x faster.
    union = union[first_per_cell(union, config.change_distance / 4)]
    plane_point, plane_normal = plane if plane is not None else (None, None)
    cog = estimate_cog(p, config.cog_method, plane_point, plane_normal, config.cog_depth_step)
    reference = Reference(
        points=union, cloud=p.astype(np.float32), cog=cog, index=NearIndex.of(union, config.change_distance)
    )
    return DetectorState(reference=reference), Update(latched=True, motion=motion, overlap=least)


class StateFileError(LoadshareError):
    """A state file that cannot be read back (missing arrays, wrong shapes)."""


@dataclasses.dataclass(frozen=True)
class SavedState:
    """A detector state read back from its file, with the headers it was published with.

    Attributes:
        state: the latched reference and the grasp (no window, no running estimates).
        frame_id: the clouds' frame.
        latched_ns: stamp of the frame the reference was latched on [ns].
        grasp_ns: stamp of the frame of the saved grasp [ns] (0 without a grasp).
    """

    state: DetectorState
    frame_id: str
    latched_ns: int
    grasp_ns: int


def save_state(path: Path, saved: SavedState) -> None:
    """Write a latched state to ``path`` (its folder created). The file is replaced whole, so a
    kill in the middle leaves the previous one."""
    ref, grasp = saved.state.reference, saved.state.grasp
    if ref is None:
        raise ValueError("only a latched state (with a reference) can be saved")
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    with open(partial, "wb") as f:
        np.savez(
            f,
            points=ref.points,
            cloud=ref.cloud,
            cog=ref.cog,
            grasp=np.empty(0) if grasp is None else grasp,
            frame_id=np.array(saved.frame_id),
            stamps=np.array([saved.latched_ns, saved.grasp_ns], dtype=np.int64),
        )
    os.replace(partial, path)


def load_state(path: Path, config: HumanGraspConfig) -> SavedState:
    """The state ``save_state`` wrote, its reference indexed for ``config``.

    Raises:
        StateFileError: not a state file, or arrays of the wrong shapes.
    """
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in ("points", "cloud", "cog", "grasp", "frame_id", "stamps")}
    except (OSError, KeyError, ValueError) as exc:
        raise StateFileError(f"{path} is not a state file: {exc}") from None
    points, cloud, cog, grasp = (arrays[k] for k in ("points", "cloud", "cog", "grasp"))
    shapes_ok = (
        points.ndim == 2
        and points.shape[1:] == (3,)
        and len(points)
        and cloud.ndim == 2
        and cloud.shape[1:] == (3,)
        and cog.shape == (3,)
        and grasp.shape in ((0,), (3,))
        and arrays["stamps"].shape == (2,)
    )
    if not shapes_ok or not all(np.all(np.isfinite(a)) for a in (points, cloud, cog, grasp)):
        raise StateFileError(f"{path} holds arrays of the wrong shapes or non-finite values")
    reference = Reference(
        points=points,
        cloud=cloud.astype(np.float32),
        cog=cog,
        index=NearIndex.of(points, config.change_distance),
    )
    state = DetectorState(reference=reference, grasp=grasp if len(grasp) else None)
    latched_ns, grasp_ns = (int(v) for v in arrays["stamps"])
    return SavedState(state, str(arrays["frame_id"]), latched_ns, grasp_ns)


def resume_overlap(saved: SavedState, points: np.ndarray, config: HumanGraspConfig) -> float:
    """The fraction of the saved object cloud within change_distance of the (N, 3) target
    points of a new frame: ``RESUME_OVERLAP`` or more, the saved object is still there."""
    reference = saved.state.reference
    if reference is None:
        raise ValueError("a saved state without a reference cannot resume")
    current = NearIndex.of(finite_points(points), config.change_distance)
    return float(np.mean(current.near(reference.cloud.astype(float))))
