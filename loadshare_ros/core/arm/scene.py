"""What the arm must avoid: the support plane and the object's boxes, stacked by height."""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from loadshare_ros.core.arm.config import HAND_HALF_OPENING, PALM_HALF_WIDTH, ArmError
from loadshare_ros.core.cog import CogError, footprint_yaw
from loadshare_ros.core.pointcloud import measured_mask

FACE_LAYER = 0.02  # [m] object points this close to the grasp plane make the grasped face
MAX_BOX_GROUPS = 4  # height ranges of the object's boxes (object_boxes)
MAX_OBJECT_BOXES = 12  # boxes in all: a range's parts side by side get one each
BOX_LAYER = 0.05  # [m] height slices of the object points
BOX_MERGE = 0.03  # [m] slices whose extents differ by less share a box
# Sides of a box's footprint polygon (box_footprints): a multiple of 4 keeps a full rectangle
# whole; a round top's 16-gon exceeds its circle by 2% of the radius.
FOOTPRINT_SIDES = 16


@dataclasses.dataclass(frozen=True)
class Scene:
    """What the arm must avoid, in the cloud frame.

    Attributes:
        plane_point: (3,) a point of the support plane [m].
        plane_normal: (3,) unit normal pointing up, away from the support.
        box_center, box_rotation, box_half: the object's bounding boxes, stacked along the
            support normal (``object_boxes``): centres (K, 3) [m], axes (K, 3, 3), half extents
            (K, 3) [m], K <= MAX_OBJECT_BOXES; None when unknown (the object is not checked).
        points: (N, 3) object points [m] that tell how far the fingers close (between them at
            the grasp); None: the boxes' extent along the closing direction is used.
        box_footprint: (K, FOOTPRINT_SIDES, 2) per box, the polygon it fills in its own x-y,
            about its centre (``box_footprints``): the box is that polygon's prism; None: the
            whole boxes.
    """

    plane_point: np.ndarray
    plane_normal: np.ndarray
    box_center: np.ndarray | None = None
    box_rotation: np.ndarray | None = None
    box_half: np.ndarray | None = None
    points: np.ndarray | None = None
    box_footprint: np.ndarray | None = None

    def boxes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(centres (K, 3), rotations (K, 3, 3), half extents (K, 3)), None when unknown."""
        if self.box_center is None or self.box_rotation is None or self.box_half is None:
            return None
        return (
            np.asarray(self.box_center, dtype=float),
            np.asarray(self.box_rotation, dtype=float),
            np.asarray(self.box_half, dtype=float),
        )


def check_scene(scene: Scene) -> None:
    """Raise ArmError unless the plane, the boxes and the points are finite and the normal is not 0."""
    values = [scene.plane_point, scene.plane_normal, *(scene.boxes() or ())]
    values += [v for v in (scene.points, scene.box_footprint) if v is not None]
    if not all(np.all(np.isfinite(v)) for v in values) or np.linalg.norm(scene.plane_normal) < 1e-9:
        raise ArmError("support plane or object box is not finite")


def scene_of(plane_point: np.ndarray, plane_rotation: np.ndarray, points: np.ndarray | None = None) -> Scene:
    """The arm's scene: the support plane and, when the object's points are known, its boxes.

    Args:
        plane_point: (3,) a point of the support plane [m].
        plane_rotation: (3, 3) the support_plane pose's axes (z = the up normal).
        points: (N, 3) object points [m] (rows beyond ``pointcloud.MAX_COORDINATE``, NaN and Inf
            among them, are dropped), or None; with fewer than 3 the object is not checked.
    """
    plane_point, plane_rotation = np.asarray(plane_point, float), np.asarray(plane_rotation, float)
    if points is None or len(points) < 3:
        return Scene(plane_point, plane_rotation[:, 2])
    points = np.asarray(points).reshape(-1, 3)
    points = points[measured_mask(points)]
    centers, axes, halves = object_boxes(points, plane_point, plane_rotation)
    footprints = box_footprints(points, centers, axes, halves)
    return Scene(plane_point, plane_rotation[:, 2], centers, axes, halves, points, footprints)


def object_boxes(
    points: np.ndarray,
    plane_point: np.ndarray,
    plane_rotation: np.ndarray,
    layer: float = BOX_LAYER,
    merge: float = BOX_MERGE,
    max_boxes: int = MAX_BOX_GROUPS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bounding boxes of an object standing on the support plane, stacked by height.

    One bounding box is too coarse for a table or a chair (it fills the room above a seat and
    under a table top); the points are cut into ``layer``-thick slices along the normal, each
    slice's extent is taken in common axes (z = the plane normal, x and y = the sides of the
    minimum-area rectangle around the points projected on the plane), and neighbouring slices
    whose extents differ by at most ``merge`` share a box; the most similar neighbours are
    merged until at most ``max_boxes`` remain. The boxes stack without gaps from the plane (the
    object stands on it) to the highest point; a box-shaped object gets one box. A slice group
    that holds parts side by side, seen from above (legs ``merge`` or more apart), gets one box
    per part, as long as there are at most MAX_OBJECT_BOXES boxes in all.

    Args:
        points: (N, 3) object points [m], N >= 3 finite.
        plane_point: (3,) a point of the support plane [m].
        plane_rotation: (3, 3) plane axes, column 2 = the upward normal.
        layer: slice thickness [m]; merge: extent tolerance [m]; max_boxes: height ranges at
            most.
    Returns:
        centres (K, 3) [m], rotations (K, 3, 3), half extents (K, 3) [m], in the points' frame.
    Raises:
        ArmError: fewer than 3 finite points.
    """
    points = np.asarray(points, dtype=float)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < 3:
        raise ArmError(f"object box needs >= 3 finite points, got {len(points)}")
    local = (points - plane_point) @ plane_rotation
    axes2 = _footprint_axes(local[:, :2])
    uv = local[:, :2] @ axes2
    groups = _height_groups(uv, local[:, 2], layer, merge, max_boxes)
    # a group that holds separate parts side by side (a table's legs) gets a box per part, so
    # that the room between them stays free; the most parts first, while the boxes last
    z_of = np.searchsorted([g[1] for g in groups], local[:, 2], side="left").clip(0, len(groups) - 1)
    parts = [_side_by_side(uv[z_of == i], merge) for i in range(len(groups))]
    while sum(len(p) for p in parts) > MAX_OBJECT_BOXES:
        i = max(range(len(groups)), key=lambda i: len(parts[i]))
        parts[i] = [(groups[i][2], groups[i][3])]
    boxes = [(g[0], g[1], lo, hi) for g, group_parts in zip(groups, parts) for lo, hi in group_parts]
    rot_local = np.eye(3)
    rot_local[:2, :2] = axes2
    rotation = plane_rotation @ rot_local
    lo3 = np.array([[*b[2], b[0]] for b in boxes])
    hi3 = np.array([[*b[3], b[1]] for b in boxes])
    centers = plane_point + ((lo3 + hi3) / 2) @ rotation.T
    return centers, np.tile(rotation, (len(boxes), 1, 1)), (hi3 - lo3) / 2


def box_footprints(
    points: np.ndarray, centers: np.ndarray, rotations: np.ndarray, halves: np.ndarray
) -> np.ndarray:
    """Per box, the polygon its points fill seen along its z: a box around a round top has
    corners the top does not, in which an arm reaching for the rim would collide.

    The polygon is the one of ``FOOTPRINT_SIDES`` sides around the box's points and their
    mirror images through its centre. The mirror keeps a part the camera cannot see: a box
    seen from one corner shows two sides, which with their mirror images fill the whole
    rectangle. It lies within the box, and a box the points fill is the whole box.

    Args:
        points: (N, 3) object points [m]; centers, rotations, halves: the boxes
            (``object_boxes``).
    Returns:
        (K, FOOTPRINT_SIDES, 2) vertices in each box's x-y about its centre [m],
        counter-clockwise; a box that holds no point is its rectangle.
    """
    angles = np.arange(FOOTPRINT_SIDES // 2) * (2.0 * np.pi / FOOTPRINT_SIDES)
    normals = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    lines = np.vstack([normals, -normals])
    pairs = np.stack([lines, np.roll(lines, -1, axis=0)], axis=1)  # vertex i: lines i and i + 1 meet
    corners = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    out = np.empty((len(centers), FOOTPRINT_SIDES, 2))
    for k, (center, rotation, half) in enumerate(zip(centers, rotations, halves)):
        local = (points - center) @ rotation
        uv = local[np.all(np.abs(local) <= half + 1e-9, axis=1), :2]
        if not len(uv):
            uv = corners * half[:2]
        # a centrally symmetric polygon's support is the same both ways along each normal
        support = np.maximum(np.abs(uv @ normals.T).max(axis=0), 1e-4)  # never a flat polygon
        offsets = np.concatenate([support, support])
        rhs = np.stack([offsets, np.roll(offsets, -1)], axis=1)
        out[k] = np.linalg.solve(pairs, rhs[..., None])[..., 0]
    return out


def _height_groups(
    uv: np.ndarray, height: np.ndarray, layer: float, merge: float, max_boxes: int
) -> list[list]:
    """[z_low, z_high, lo (2,), hi (2,)] of the slice groups (object_boxes), lowest first."""
    top = max(float(height.max()), 1e-3)
    slice_of = np.clip((height // layer).astype(int), 0, None)
    groups: list[list] = []
    for k in np.unique(slice_of):
        sel = uv[slice_of == k]
        lo, hi, z_high = sel.min(axis=0), sel.max(axis=0), min((k + 1) * layer, top)
        last = groups[-1] if groups else None
        if last is not None and max(np.abs(lo - last[2]).max(), np.abs(hi - last[3]).max()) <= merge:
            last[1], last[2], last[3] = z_high, np.minimum(lo, last[2]), np.maximum(hi, last[3])
        else:
            groups.append([last[1] if last else 0.0, z_high, lo, hi])
    while len(groups) > max_boxes:
        growth = [
            np.prod(np.maximum(a[3], b[3]) - np.minimum(a[2], b[2]))
            - max(np.prod(a[3] - a[2]), np.prod(b[3] - b[2]))
            for a, b in zip(groups[:-1], groups[1:])
        ]
        i = int(np.argmin(growth))
        a, b = groups[i], groups.pop(i + 1)
        a[1], a[2], a[3] = b[1], np.minimum(a[2], b[2]), np.maximum(a[3], b[3])
    return groups


def _side_by_side(uv: np.ndarray, gap: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(lo (2,), hi (2,)) extents of the parts of (N, 2) points seen from above: the connected
    components of the cells ``gap`` wide that hold points (8-neighbours); one for N = 0."""
    if len(uv) < 2:
        return [(uv.min(axis=0), uv.max(axis=0))] if len(uv) else []
    lo = uv.min(axis=0)
    cells = np.floor((uv - lo) / gap).astype(np.int64)
    shape = cells.max(axis=0) + 1
    if np.prod(shape) > 1_000_000:  # a footprint that large holds one part
        return [(uv.min(axis=0), uv.max(axis=0))]
    grid = np.zeros(shape, dtype=bool)
    grid[cells[:, 0], cells[:, 1]] = True
    labels, count = ndimage.label(grid, structure=np.ones((3, 3)))
    which = labels[cells[:, 0], cells[:, 1]] - 1
    return [(uv[which == k].min(axis=0), uv[which == k].max(axis=0)) for k in range(count)]


def _footprint_axes(xy: np.ndarray) -> np.ndarray:
    """(2, 2) right-handed axes (columns) of the minimum-area rectangle around 2-D points (N, 2)."""
    try:
        yaw = footprint_yaw(xy)
    except CogError:  # collinear or repeated points: any axes bound them
        yaw = 0.0
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def object_width(scene: Scene, grasp: np.ndarray) -> float:
    """Width of the object between the fingers along the closing direction [m].

    From the object points of the grasped face under the palm (in the grasp frame: |x| <=
    half the palm, |z| <= FACE_LAYER, |y| <= half the opening): twice their largest |y|, so
    that neither finger is commanded into the face's edges (deeper points may belong to
    other parts, e.g. a table's legs behind its top's edge). Without such points, the box's
    extent along y; 0 when nothing is known (the hand closes fully).

    Args:
        scene: the scene, cloud frame.
        grasp: (4, 4) grasp pose in the cloud frame.
    """
    if scene.points is not None and len(scene.points):
        local = (np.asarray(scene.points, dtype=float) - grasp[:3, 3]) @ grasp[:3, :3]
        inside = (
            (np.abs(local[:, 0]) <= PALM_HALF_WIDTH)
            & (np.abs(local[:, 2]) <= FACE_LAYER)
            & (np.abs(local[:, 1]) <= HAND_HALF_OPENING)
        )
        if inside.any():
            return float(2 * np.abs(local[inside, 1]).max())
    boxes = scene.boxes()
    if boxes is None:
        return 0.0
    _, rotations, halves = boxes
    y_in_box = np.einsum("kji,j->ki", rotations, grasp[:3, 1])
    return float(2 * (np.abs(y_in_box) * halves).sum(axis=1).max())
