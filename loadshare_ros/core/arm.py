"""The arm executor's core: a 7-DOF Panda arm with a Barrett-style hand, IK, collision checks,
grasp feasibility and a time-parameterised joint trajectory.

Model: the Panda arm of ``example-robot-data`` with its own hand and fingers stripped from the
URDF, the project's ``urdf/barrett_hand.urdf`` appended at the flange (``panda_link8``, turned
-45 deg about z as the Panda's own hand), collision geometry of both in one Pinocchio
GeometryModel checked with coal. Everything is computed in the arm's base frame; poses in the
cloud frame are mapped through the configured ``base_pose``.

Feasibility of a grasp pose G (grasp convention of docs/interface.md, the hand's ``grasp_frame`` is
placed on G, or on G turned half a turn about its approach axis, which the three-finger hand
cannot tell apart): IK for G, then for the straight line back to the pre-grasp (G moved
``pregrasp_distance`` back along its approach z) and up to the lifted pose (G moved
``lift_height`` up the support normal), every ``continuity.path_step`` along them seeded with its
neighbour's solution: the solutions are continuous when each one converges from its neighbour and
no joint moves more than ``continuity.max_joint_step`` between neighbours (no flip). Every sample
(``check.step`` apart) of home -> pre-grasp -> grasp -> hand closed -> lift must be
collision-free: self-collision, a slab under the support plane, the object's bounding boxes (the
hand may touch the object from the pre-grasp on). When the straight joint motion from home to
the pre-grasp collides, the hand comes down onto the pre-grasp from ``VIA_HEIGHT`` above it.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import coal
import example_robot_data
import numpy as np
import pinocchio as pin
from scipy import ndimage
from scipy.linalg.lapack import dposv
from scipy.spatial import ConvexHull, QhullError

from loadshare_ros.core.errors import ConfigError, FrameError, LoadshareError
from loadshare_ros.core.frames import (
    base_frame_param,
    base_pose_param,
    frame_from_z,
    pose_matrix,
    quat_to_matrix,
)
from loadshare_ros.core.params import check_ranges, param
from loadshare_ros.core.pointcloud import measured_mask
from loadshare_ros.node_table import share_dir

HAND_URDF = share_dir() / "urdf" / "barrett_hand.urdf"
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
HAND_JOINTS = ("bh_j11_joint", "bh_j12_joint", "bh_j22_joint", "bh_j32_joint")  # actuated; the rest mimic
FLANGE = "panda_link8"
TCP = "grasp_frame"
# The Panda's own hand sits on the flange turned -45 deg about z; the Barrett hand does too, so its
# closing direction keeps the Panda's convention.
FLANGE_TO_HAND = pin.SE3(pin.utils.rotate("z", -math.pi / 4), np.zeros(3))
PANDA_HAND_LINKS = ("panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_hand_tcp")
# Panda acceleration limits (Franka datasheet) [rad/s^2]; the hand's are a conservative guess.
ARM_ACCELERATION = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
HAND_ACCELERATION = 5.0
# Arm link pairs that can collide: all pairs minus those the Panda SRDF disables (adjacent or
# never in contact).
ARM_SELF_PAIRS = tuple((f"panda_link{a}", f"panda_link{b}") for a in (0, 1, 2) for b in (5, 6, 7))
# Links the hand may touch: the flange links it is bolted to. Finger-finger contacts are left to
# the hand's controller (it stops each finger at contact).
HAND_MOUNT_LINKS = ("panda_link6", "panda_link7")
HAND_HALF_OPENING = 0.18   # [m] half the distance of opposing straight fingers' inner faces (URDF)
FINGER_LENGTH = 0.126      # [m] proximal 0.07 + distal 0.056
PALM_HALF_WIDTH = 0.045    # [m] half the palm across the closing direction
FACE_LAYER = 0.02          # [m] object points this close to the grasp plane make the grasped face
MAX_BOX_GROUPS = 4         # height ranges of the object's boxes (object_boxes)
MAX_OBJECT_BOXES = 12      # boxes in all: a range's parts side by side get one each
BOX_LAYER = 0.05           # [m] height slices of the object points
BOX_MERGE = 0.03           # [m] slices whose extents differ by less share a box
TRAJECTORY_DT = 0.05       # [s] time between trajectory samples
SEED_TABLE_SIZE = 4000     # random configurations whose grasp frames seed the IK
ALTERNATIVE_SEEDS = 8     # more IK seeds tried when the grasp configuration collides
STALL_ITERATIONS = 5       # IK iterations without a 10% better error before the next seed
MAX_IK_STEP = 0.5          # [rad] largest joint change per IK iteration
START_LIMIT_TOLERANCE = 0.01  # [rad] a measured start may overshoot a joint limit by this much
# Panda joint 2 (shoulder) in the base frame, and an upper bound of the grasp frame's distance
# from it: the sum of the link offsets |(0.0825, 0.316)| + |(0.0825, 0.384)| + |(0.088, 0.107)|
# + the hand's 0.08 m = 0.938 m (triangle inequality).
SHOULDER = np.array([0.0, 0.0, 0.333])
MAX_REACH = 0.94
OUT_OF_REACH = f"the arm reaches {MAX_REACH} m"
VIA_HEIGHT = 0.25          # [m] above the pre-grasp, where the hand comes down from when needed
REASONS = ("unreachable", "joint_limits", "collision", "discontinuity")
# A half turn about the grasp's z (approach) axis: swaps the hand's finger sides, same grasp.
TURN_OVER = np.diag([-1.0, -1.0, 1.0, 1.0])
PANDA_READY = (0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398)
# The default home: the hand raised over the base (grasp frame 0.08 m ahead of it, 0.82 m up,
# fingers down), clear of any object that stands beyond the base's footprint. From the Panda's
# "ready" pose (the grasp frame 0.31 m ahead, 0.51 m up) the open fingers hang into an object
# whose near corner stands 0.30 m from the base, as a cell that faces the object places it.
HOME_RAISED = (0.0, -0.85, 0.0, -1.45, 0.0, 0.85, 0.785398)


class ArmError(LoadshareError):
    """Inputs the arm executor cannot use (non-finite poses, bad base pose...)."""


class GraspRejected(ArmError):
    """A grasp is not feasible; ``reason`` is one of REASONS."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


def reason_counts(rejections: list[tuple[int, str, str]]) -> dict[str, int]:
    """Number of rejections per reason, every reason of REASONS present."""
    counts = dict.fromkeys(REASONS, 0)
    for _, reason, _ in rejections:
        counts[reason] += 1
    return counts


@dataclasses.dataclass(frozen=True)
class ArmConfig:
    """Parameters of the arm executor (``arm_executor`` node, ``config/loadshare.yaml``)."""

    base_pose: tuple = base_pose_param()
    base_frame: str = base_frame_param()
    lift_height: float = param(0.05, "lift_height", "lift up the support normal after grasping "
                               "[m]", 0.0, 0.5)
    pregrasp_distance: float = param(0.15, "pregrasp_distance", "pre-grasp stand-off back along "
                                     "the approach direction [m]; more than the fingers' 0.126 m "
                                     "reach", 0.0, 0.5)
    ik_max_iterations: int = param(60, "ik.max_iterations", "damped least-squares iterations per "
                                   "IK seed", 1, 10000)
    ik_tolerance: float = param(1e-3, "ik.tolerance", "IK success: largest position error of the "
                                "grasp frame [m]", 1e-6, 0.01)
    ik_angular_tolerance: float = param(0.0087266, "ik.angular_tolerance", "IK success: largest "
                                        "orientation error of the grasp frame [rad] (0.5 deg)",
                                        1e-6, 0.1)
    ik_seeds: int = param(12, "ik.seeds", "IK seeds per grasp pose: the current (home) "
                          "configuration, then the nearest configurations of a seeded random "
                          "table", 1, 1000)
    ik_damping: float = param(0.05, "ik.damping", "Levenberg-Marquardt damping, times the squared "
                              "error norm", 0.0, 10.0)
    ik_random_seed: int = param(0, "ik.random_seed", "seed of the random IK restarts (results are "
                                "reproducible)", 0, 2**31 - 1)
    home: tuple = param(HOME_RAISED, "home", "home configuration of the 7 arm joints, start of "
                        "every trajectory [rad]; the default raises the hand over the base")
    continuity_path_step: float = param(0.01, "continuity.path_step", "spacing of the IK "
                                        "solutions along the straight approach and lift [m]",
                                        1e-3, 0.1)
    continuity_max_joint_step: float = param(0.25, "continuity.max_joint_step", "largest joint "
                                             "motion between neighbouring solutions on the approach "
                                             "and lift (more is a flip) [rad]", 0.01, 6.3)
    check_step: float = param(0.05, "check.step", "largest joint motion between collision-checked "
                              "samples [rad]", 1e-3, 1.0)
    velocity_scale: float = param(0.5, "velocity_scale", "fraction of the joint velocity and "
                                  "acceleration limits the trajectory may use", 0.01, 1.0)

    def __post_init__(self) -> None:
        check_ranges(self)
        pose_matrix(self.base_pose, "base_pose")
        if len(self.home) != len(ARM_JOINTS) or not np.all(np.isfinite(self.home)):
            raise ConfigError(f"home must hold {len(ARM_JOINTS)} finite joint angles")

    def base_transform(self) -> np.ndarray:
        """(4, 4) pose of the arm base in the cloud frame."""
        return pose_matrix(self.base_pose)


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
    """

    plane_point: np.ndarray
    plane_normal: np.ndarray
    box_center: np.ndarray | None = None
    box_rotation: np.ndarray | None = None
    box_half: np.ndarray | None = None
    points: np.ndarray | None = None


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
    return Scene(plane_point, plane_rotation[:, 2], centers, axes, halves, points)


def object_boxes(points: np.ndarray, plane_point: np.ndarray, plane_rotation: np.ndarray,
                 layer: float = BOX_LAYER, merge: float = BOX_MERGE,
                 max_boxes: int = MAX_BOX_GROUPS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    axes2 = _min_area_axes(local[:, :2])
    uv = local[:, :2] @ axes2
    top = max(float(local[:, 2].max()), 1e-3)
    slice_of = np.clip((local[:, 2] // layer).astype(int), 0, None)
    groups: list[list] = []  # [z_low, z_high, lo (2,), hi (2,)]
    for k in np.unique(slice_of):
        sel = uv[slice_of == k]
        lo, hi, z_high = sel.min(axis=0), sel.max(axis=0), min((k + 1) * layer, top)
        last = groups[-1] if groups else None
        if last is not None and max(np.abs(lo - last[2]).max(), np.abs(hi - last[3]).max()) <= merge:
            last[1], last[2], last[3] = z_high, np.minimum(lo, last[2]), np.maximum(hi, last[3])
        else:
            groups.append([last[1] if last else 0.0, z_high, lo, hi])
    while len(groups) > max_boxes:
        growth = [np.prod(np.maximum(a[3], b[3]) - np.minimum(a[2], b[2])) -
                  max(np.prod(a[3] - a[2]), np.prod(b[3] - b[2])) for a, b in zip(groups[:-1], groups[1:])]
        i = int(np.argmin(growth))
        a, b = groups[i], groups.pop(i + 1)
        a[1], a[2], a[3] = b[1], np.minimum(a[2], b[2]), np.maximum(a[3], b[3])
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


def _min_area_axes(xy: np.ndarray) -> np.ndarray:
    """(2, 2) right-handed axes (columns) of the minimum-area rectangle around 2-D points (N, 2):
    the best of the directions of the convex hull's edges (rotating calipers)."""
    try:
        hull = xy[ConvexHull(xy).vertices]
    except QhullError:  # collinear or repeated points: any axes bound them
        return np.eye(2)
    edges = np.diff(np.vstack([hull, hull[:1]]), axis=0)
    angles = np.arctan2(edges[:, 1], edges[:, 0]) % (np.pi / 2)
    c, s = np.cos(angles), np.sin(angles)
    u = hull @ np.stack([c, s])  # (H, E): coordinates along each candidate axis
    v = hull @ np.stack([-s, c])
    area = np.ptp(u, axis=0) * np.ptp(v, axis=0)
    k = int(np.argmin(area))
    return np.array([[c[k], -s[k]], [s[k], c[k]]])


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A joint trajectory sampled every few tens of milliseconds.

    Attributes:
        joint_names: the 7 arm joints, then the 4 actuated hand joints.
        times: (T,) time from start [s], increasing.
        positions: (T, 11) [rad]; velocities: (T, 11) [rad/s].
        waypoints: sample index of each of home, (above_pregrasp when the hand comes down onto
            the pre-grasp), pregrasp, grasp, closed, lift.
    """

    joint_names: tuple[str, ...]
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    waypoints: dict[str, int]


@dataclasses.dataclass(frozen=True)
class MotionPlan:
    """A feasible grasp: its ranking index, the pose the hand takes (4, 4, cloud frame; the
    ranked pose, or that pose turned over about its approach axis when ``turned``), the three IK
    solutions (7,), the closed hand (4,) and the trajectory."""

    index: int
    pose: np.ndarray
    turned: bool
    q_pregrasp: np.ndarray
    q_grasp: np.ndarray
    q_lift: np.ndarray
    hand_closed: np.ndarray
    trajectory: Trajectory


@dataclasses.dataclass(frozen=True)
class IkResult:
    """Outcome of one IK solve: q (7,), success, errors [m], [rad], iterations over all seeds."""

    q: np.ndarray
    success: bool
    position_error: float
    angle_error: float
    iterations: int


def _panda_urdf_without_hand() -> tuple[str, list[str]]:
    """The Panda URDF of example-robot-data as a string, its hand and fingers removed."""
    urdf = Path(example_robot_data.getModelPath("panda_description/urdf/panda.urdf")) / \
        "panda_description" / "urdf" / "panda.urdf"
    root = ET.parse(urdf).getroot()
    for element in list(root):
        child = element.find("child")
        if (element.tag == "link" and element.get("name") in PANDA_HAND_LINKS) or \
                (element.tag == "joint" and child is not None and child.get("link") in PANDA_HAND_LINKS):
            root.remove(element)
    # package://example-robot-data/robots/... resolves against the directory holding the package
    package_dir = str(urdf.parents[3].parent)
    return ET.tostring(root, encoding="unicode"), [package_dir]


class ArmModel:
    """The Panda arm with the Barrett-style hand: kinematics, IK, collisions, trajectories.

    Reuses its Pinocchio Data objects: one instance per thread.

    Attributes:
        model, data: the full model (7 arm + 4 actuated hand joints, nq = 11).
        collision_model, collision_data: arm (convex hulls of its link meshes) and hand
            collision geometry plus the scene (a slab under the support plane, the object box).
        visual_model: arm and hand visual geometry (meshes and primitives).
        ik_model, ik_data: the 7-DOF arm alone with the grasp frame (the hand joints do not move
            the grasp frame).
    """

    def __init__(self, config: ArmConfig | None = None, hand_urdf: Path = HAND_URDF,
                 visual: bool = False) -> None:
        self.config = config or ArmConfig()
        arm_xml, package_dirs = _panda_urdf_without_hand()
        arm = pin.buildModelFromXML(arm_xml)
        arm_geom = pin.buildGeomFromUrdfString(arm, arm_xml, pin.COLLISION, package_dirs=package_dirs)
        hand = pin.buildModelFromUrdf(str(hand_urdf), mimic=True)
        hand_geom = pin.buildGeomFromUrdf(hand, str(hand_urdf), pin.COLLISION)
        flange = arm.getFrameId(FLANGE)
        self.model, self.collision_model = pin.appendModel(arm, hand, arm_geom, hand_geom, flange,
                                                           FLANGE_TO_HAND)
        self.visual_model = None
        if visual:
            arm_vis = pin.buildGeomFromUrdfString(arm, arm_xml, pin.VISUAL, package_dirs=package_dirs)
            hand_vis = pin.buildGeomFromUrdf(hand, str(hand_urdf), pin.VISUAL)
            _, self.visual_model = pin.appendModel(arm, hand, arm_vis, hand_vis, flange, FLANGE_TO_HAND)
        self.data = self.model.createData()
        self.joint_names = ARM_JOINTS + HAND_JOINTS
        self._q_index = np.array([self.model.joints[self.model.getJointId(n)].idx_q
                                  for n in self.joint_names])
        if self.model.nq != len(self.joint_names):
            raise RuntimeError(f"expected {len(self.joint_names)} joints, model has {self.model.nq}")
        self.lower = self.model.lowerPositionLimit[self._q_index].copy()
        self.upper = self.model.upperPositionLimit[self._q_index].copy()
        self.velocity_limit = self.model.velocityLimit[self._q_index].copy()
        self.acceleration_limit = np.array(ARM_ACCELERATION + (HAND_ACCELERATION,) * len(HAND_JOINTS))

        self.ik_model = arm.copy()
        hand_tcp = pin.SE3(hand.frames[hand.getFrameId(TCP)].placement)
        tcp = FLANGE_TO_HAND * hand_tcp
        self.ik_model.addFrame(pin.Frame(TCP, arm.frames[flange].parentJoint, flange,
                                         arm.frames[flange].placement * tcp, pin.OP_FRAME))
        self.ik_data = self.ik_model.createData()
        self._tcp = self.ik_model.getFrameId(TCP)
        self._tcp_full = self.model.getFrameId(TCP)
        self._add_scene_geometry()
        self._scene: Scene | None = None
        self._build_seed_table()

    # ---- geometry -------------------------------------------------------------------------

    def _add_scene_geometry(self) -> None:
        cm = self.collision_model
        for g in cm.geometryObjects:
            if isinstance(g.geometry, coal.BVHModelBase):
                # convex hulls of the Panda's link meshes: conservative, and GJK on them is
                # about 2.5x faster than the mesh BVH tests
                g.geometry.buildConvexRepresentation(True)
                g.geometry = g.geometry.convex
        robot = [g.name for g in cm.geometryObjects]
        self._slab = coal.Box(20.0, 20.0, 1.0)
        self._boxes = [coal.Box(0.1, 0.1, 0.1) for _ in range(MAX_OBJECT_BOXES)]
        box_names = [f"object_box_{k}" for k in range(MAX_OBJECT_BOXES)]
        for name, shape in (("support_slab", self._slab), *zip(box_names, self._boxes)):
            cm.addGeometryObject(pin.GeometryObject(name, 0, 0, pin.SE3.Identity(), shape))
        link_of = {g.name: self.model.frames[g.parentFrame].name for g in cm.geometryObjects}
        hand = [g for g in robot if link_of[g].startswith("bh_")]
        arm = [g for g in robot if g not in hand]
        pairs = []
        for a, b in ARM_SELF_PAIRS:
            pairs += [(ga, gb) for ga in arm if link_of[ga] == a for gb in arm if link_of[gb] == b]
        pairs += [(ga, gh) for ga in arm if link_of[ga] not in HAND_MOUNT_LINKS for gh in hand]
        # The base stands on the support: every other link is checked against the slab.
        pairs += [(g, "support_slab") for g in robot if link_of[g] != "panda_link0"]
        pairs += [(g, box) for box in box_names for g in robot]
        for a, b in pairs:
            cm.addCollisionPair(pin.CollisionPair(cm.getGeometryId(a), cm.getGeometryId(b)))
        self.collision_data = cm.createData()
        index = {(cm.collisionPairs[k].first, cm.collisionPairs[k].second): k
                 for k in range(len(cm.collisionPairs))}
        box_ids = [cm.getGeometryId(name) for name in box_names]
        hand_ids = {cm.getGeometryId(g) for g in hand}
        # per object box: its pairs, and those with the hand
        self._box_pairs = [[k for (a, b), k in index.items() if i in (a, b)] for i in box_ids]
        self._hand_box_pairs = [k for (a, b), k in index.items() if (a in box_ids or b in box_ids)
                                and (a in hand_ids or b in hand_ids)]
        self._slab_id, self._box_ids = cm.getGeometryId("support_slab"), box_ids
        self._n_boxes = 0

    def set_scene(self, scene: Scene) -> None:
        """Place the support slab and the object box (cloud frame) in the base frame."""
        base_inv = np.linalg.inv(self.config.base_transform())
        normal = np.asarray(scene.plane_normal, dtype=float)
        normal = normal / np.linalg.norm(normal)
        slab_rot = base_inv[:3, :3] @ frame_from_z(normal)
        slab_pos = base_inv[:3, :3] @ (np.asarray(scene.plane_point) - 0.5 * normal) + base_inv[:3, 3]
        cm = self.collision_model
        cm.geometryObjects[self._slab_id].placement = pin.SE3(slab_rot, slab_pos)
        self._n_boxes = 0 if scene.box_center is None else len(scene.box_center)
        if self._n_boxes > MAX_OBJECT_BOXES:
            raise ArmError(f"at most {MAX_OBJECT_BOXES} object boxes, got {self._n_boxes}")
        for k in range(self._n_boxes):
            self._boxes[k].halfSide = np.maximum(np.asarray(scene.box_half[k], dtype=float), 1e-4)
            self._boxes[k].computeLocalAABB()
            rot = base_inv[:3, :3] @ scene.box_rotation[k]
            pos = base_inv[:3, :3] @ scene.box_center[k] + base_inv[:3, 3]
            cm.geometryObjects[self._box_ids[k]].placement = pin.SE3(rot, pos)
        self._scene = scene
        self._set_pairs(hand_touches_object=False)

    def _set_pairs(self, hand_touches_object: bool) -> None:
        active = self.collision_data.activeCollisionPairs
        for i, pairs in enumerate(self._box_pairs):
            for k in pairs:
                active[k] = i < self._n_boxes
        if hand_touches_object:
            for k in self._hand_box_pairs:
                active[k] = False

    def in_collision(self, q: np.ndarray) -> bool:
        """Whether the full configuration q (11,) collides (with the active pairs)."""
        return bool(pin.computeCollisions(self.model, self.data, self.collision_model,
                                          self.collision_data, self._full(q), True))

    def colliding_pair(self, q: np.ndarray) -> tuple[str, str] | None:
        """Names of the first colliding pair at q (11,), None when collision-free."""
        pin.computeCollisions(self.model, self.data, self.collision_model, self.collision_data,
                              self._full(q), True)
        for k, result in enumerate(self.collision_data.collisionResults):
            if self.collision_data.activeCollisionPairs[k] and result.isCollision():
                pair = self.collision_model.collisionPairs[k]
                objs = self.collision_model.geometryObjects
                return objs[pair.first].name, objs[pair.second].name
        return None

    def _full(self, q: np.ndarray) -> np.ndarray:
        full = np.empty(self.model.nq)
        full[self._q_index] = q
        return full

    # ---- kinematics -----------------------------------------------------------------------

    def tcp_pose(self, q_arm: np.ndarray) -> np.ndarray:
        """(4, 4) grasp-frame pose in the base frame for the 7 arm joints q_arm [rad]."""
        pin.framesForwardKinematics(self.ik_model, self.ik_data, np.asarray(q_arm, dtype=float))
        return self.ik_data.oMf[self._tcp].homogeneous

    def solve_ik(self, target: np.ndarray, seeds: list[np.ndarray], table_seeds: int = 0,
                 limits: bool = True) -> IkResult:
        """6-D IK of the grasp frame by damped least squares (Levenberg-Marquardt).

        Each seed is iterated up to ``ik.max_iterations`` times (stopped early when the error
        stalls): dq = J^T (J J^T + (lambda |e|^2 + 1e-9) I)^-1 e with e the local twist error
        [position; log3 of the rotation error] and J the local frame Jacobian, then clamped to
        the joint limits (``limits``).

        Args:
            target: (4, 4) desired grasp-frame pose in the base frame.
            seeds: (7,) start configurations tried first, in order (e.g. the current state).
            table_seeds: number of random configurations tried after them: those of a seeded
                random table (``ik.random_seed``) whose grasp frame is nearest to the target.
            limits: clamp to the joint limits (False: solve without them, for diagnosis).
        Returns:
            The first successful solution, else the one with the smallest error.
        """
        cfg = self.config
        lo, hi = self.lower[:7], self.upper[:7]
        if not limits:
            lo, hi = np.full(7, -np.inf), np.full(7, np.inf)
        r_t, p_t = target[:3, :3], target[:3, 3]
        best, best_err, iterations = None, np.inf, 0
        for k in range(len(seeds) + table_seeds):
            if k < len(seeds):
                q = np.clip(np.asarray(seeds[k], dtype=float), lo, hi)
            else:
                if k == len(seeds):  # the given seeds failed: look up the table only now
                    table = self._seed_q[self._nearest_seeds(target, table_seeds)]
                q = table[k - len(seeds)].copy()
            q, pos_err, ang_err, n = self._dls(q, r_t, p_t, lo, hi)
            iterations += n
            if pos_err <= cfg.ik_tolerance and ang_err <= cfg.ik_angular_tolerance:
                return IkResult(q, True, pos_err, ang_err, iterations)
            err = pos_err / cfg.ik_tolerance + ang_err / cfg.ik_angular_tolerance
            if err < best_err:
                best, best_err = (q, pos_err, ang_err), err
        return IkResult(best[0], False, best[1], best[2], iterations)

    def _build_seed_table(self, size: int = SEED_TABLE_SIZE) -> None:
        rng = np.random.default_rng(self.config.ik_random_seed)
        self._seed_q = rng.uniform(self.lower[:7], self.upper[:7], size=(size, 7))
        poses = np.array([self.tcp_pose(q) for q in self._seed_q])
        self._seed_p = poses[:, :3, 3].copy()
        self._seed_r = poses[:, :3, :3].reshape(size, 9).copy()

    def _nearest_seeds(self, target: np.ndarray, k: int) -> np.ndarray:
        """Indices of the k table entries nearest to the target: |dp|^2 + (0.1 m)^2 (3 - tr(R_t^T R))."""
        d = ((self._seed_p - target[:3, 3]) ** 2).sum(axis=1)
        d += 0.01 * (3.0 - self._seed_r @ target[:3, :3].ravel())
        k = min(k, len(d))
        nearest = np.argpartition(d, k - 1)[:k]
        return nearest[np.argsort(d[nearest])]

    def _dls(self, q: np.ndarray, r_t: np.ndarray, p_t: np.ndarray, lo: np.ndarray,
             hi: np.ndarray) -> tuple[np.ndarray, float, float, int]:
        """Iterate one seed; returns (q, position error [m], angle error [rad], iterations)."""
        model, data, fid = self.ik_model, self.ik_data, self._tcp
        tol_p, tol_a = self.config.ik_tolerance, self.config.ik_angular_tolerance
        damping = self.config.ik_damping
        eye = np.eye(6)
        best, best_it = np.inf, 0
        pos_err = ang_err = np.inf
        for it in range(self.config.ik_max_iterations):
            pin.computeJointJacobians(model, data, q)
            m = pin.updateFramePlacement(model, data, fid)
            r = m.rotation
            dp = p_t - m.translation
            w = pin.log3(r.T @ r_t)
            pos_err, ang_err = math.sqrt(dp @ dp), math.sqrt(w @ w)
            if pos_err <= tol_p and ang_err <= tol_a:
                return q, pos_err, ang_err, it
            score = pos_err + 0.1 * ang_err
            if score < 0.9 * best:
                best, best_it = score, it
            elif it - best_it >= STALL_ITERATIONS:  # stuck (a joint limit, a local minimum): next seed
                return q, pos_err, ang_err, it
            e = np.concatenate([r.T @ dp, w])
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
            lam = (damping * (e @ e) + 1e-9) * eye
            dq = jac.T @ dposv(jac @ jac.T + lam, e)[1]  # SPD solve without numpy's overhead
            blocked = ((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))
            if blocked.any():  # joints at a limit drop out; the others make up for them
                jac = jac * ~blocked
                dq = jac.T @ dposv(jac @ jac.T + lam, e)[1]
            step = np.abs(dq).max()
            if step > MAX_IK_STEP:  # stay where the linearisation holds
                dq *= MAX_IK_STEP / step
            q = np.minimum(np.maximum(q + dq, lo), hi)
        return q, pos_err, ang_err, self.config.ik_max_iterations

    # ---- feasibility ----------------------------------------------------------------------

    def hand_open(self) -> np.ndarray:
        """(4,) hand joints: spread 0, fingers straight (widest opening)."""
        return np.zeros(len(HAND_JOINTS))

    def hand_closed(self, width: float) -> np.ndarray:
        """(4,) hand joints closed until the fingertips reach an object ``width`` [m] wide.

        The real hand's controller stops each finger at contact; the command here is the angle at
        which a straight finger's tip meets the object's side.
        """
        gap = max(HAND_HALF_OPENING - 0.5 * width, 0.0)
        angle = math.asin(min(gap / FINGER_LENGTH, 1.0))
        return np.array([0.0, angle, angle, angle])

    def plan(self, index: int, grasp: np.ndarray, start: np.ndarray | None = None) -> MotionPlan:
        """The motion to one grasp pose, or GraspRejected saying why not.

        The grasp configuration is solved first (seeded with the start, then the seed table); the approach
        and the lift are straight Cartesian lines walked from it in steps of at most
        ``continuity.path_step``, each IK seeded with its neighbour's solution.

        Args:
            index: the grasp's index in the ranking (kept in the plan).
            grasp: (4, 4) grasp pose in the cloud frame (docs/interface.md convention).
            start: (7,) the arm's configuration the motion starts from [rad] (None: ``home``).
        Raises:
            GraspRejected: unreachable, joint_limits, collision or discontinuity.
        """
        cfg, scene = self.config, self._scene
        if scene is None:
            raise ArmError("set_scene() first: the support plane is unknown")
        base_inv = np.linalg.inv(cfg.base_transform())
        t_grasp = base_inv @ grasp
        up = base_inv[:3, :3] @ (np.asarray(scene.plane_normal) / np.linalg.norm(scene.plane_normal))
        home = np.asarray(cfg.home if start is None else start, dtype=float)

        reach = float(np.linalg.norm(t_grasp[:3, 3] - SHOULDER))
        if reach > MAX_REACH:  # no IK needed to know
            raise GraspRejected("unreachable", f"grasp pose {reach:.2f} m from the shoulder, "
                                f"{OUT_OF_REACH}")
        q_grasp = self._ik_or_reject("grasp", t_grasp, [home], cfg.ik_seeds - 1)
        opened, closed = self.hand_open(), self.hand_closed(self._object_width(grasp))
        # one check at the grasp itself before walking the lines: rejects most colliding grasps
        # at a fraction of the cost
        q_grasp = self._free_grasp(q_grasp, t_grasp, opened)
        at_grasp = np.concatenate([q_grasp, opened])
        approach = self._line("pre-grasp", t_grasp, -cfg.pregrasp_distance * t_grasp[:3, 2], q_grasp)[::-1]
        lift = self._line("lift", t_grasp, cfg.lift_height * up, q_grasp)

        q_pre = approach[0]
        grasping = [_with_hand(approach, opened), np.array([at_grasp, np.concatenate([q_grasp, closed])]),
                    _with_hand(lift, closed)]
        begin = np.concatenate([home, opened])
        if self.in_collision(begin):
            raise GraspRejected("collision", f"start configuration: {self._pair_text(begin)}")
        self._check(grasping, ("pregrasp", "grasp", "closed", "lift"), hand_touches_object=True)
        direct = [np.array([begin, np.concatenate([q_pre, opened])])]
        try:
            self._check(direct, ("home", "pregrasp"), hand_touches_object=False)
            to_pregrasp, names = direct, ("home", "pregrasp")
        except GraspRejected:
            # the straight joint motion sweeps through something: come down onto the pre-grasp
            # from above instead
            t_pre = t_grasp.copy()
            t_pre[:3, 3] -= cfg.pregrasp_distance * t_grasp[:3, 2]
            down = self._line("above pre-grasp", t_pre, VIA_HEIGHT * up, q_pre)[::-1]
            to_pregrasp = [np.array([begin, np.concatenate([down[0], opened])]), _with_hand(down, opened)]
            names = ("home", "above_pregrasp", "pregrasp")
            self._check(to_pregrasp, names, hand_touches_object=False)
        return MotionPlan(index, grasp, False, q_pre, q_grasp, lift[-1], closed,
                         self.trajectory(to_pregrasp + grasping, names + ("grasp", "closed", "lift")))

    def _free_grasp(self, q_grasp: np.ndarray, t_grasp: np.ndarray, opened: np.ndarray) -> np.ndarray:
        """A collision-free arm configuration at the grasp: ``q_grasp`` if it is one, else the
        first of the other IK solutions from the next ``ALTERNATIVE_SEEDS`` table seeds (the
        7-DOF arm reaches one pose with its elbow elsewhere: above a table's leg, not into it).

        Raises:
            GraspRejected: collision, when every solution tried collides (the first one's pair).
        """
        first = None
        for q in self._grasp_solutions(q_grasp, t_grasp):
            try:
                self._check([np.concatenate([q, opened])[None]], ("grasp",), hand_touches_object=True)
                return q
            except GraspRejected as exc:
                first = first or exc
        raise first

    def _grasp_solutions(self, q_grasp: np.ndarray, t_grasp: np.ndarray):
        """``q_grasp``, then the IK solutions of t_grasp from the table seeds after those tried."""
        yield q_grasp
        tried = self.config.ik_seeds - 1  # the home seed and these table seeds gave q_grasp
        for k in self._nearest_seeds(t_grasp, tried + 1 + ALTERNATIVE_SEEDS)[tried:]:
            result = self.solve_ik(t_grasp, [self._seed_q[k]])
            if result.success:
                yield result.q

    def _check(self, segments: list[np.ndarray], names: tuple[str, ...], hand_touches_object: bool) -> None:
        """Raise GraspRejected (collision) at the first colliding sample of the segments (each
        checked after its first configuration; a one-configuration segment is checked itself)."""
        self._set_pairs(hand_touches_object)
        try:
            for seg, path in enumerate(segments):
                for q in self._dense(path)[1 if len(path) > 1 else 0:]:
                    if self.in_collision(q):
                        where = " -> ".join(names[seg:seg + 2])
                        raise GraspRejected("collision", f"{where}: {self._pair_text(q)}")
        finally:
            self._set_pairs(hand_touches_object=False)

    def _pair_text(self, q: np.ndarray) -> str:
        pair = self.colliding_pair(q)
        return f"{pair[0]} with {pair[1]}" if pair else "collision"

    def _ik_or_reject(self, what: str, target: np.ndarray, seeds: list[np.ndarray],
                      table_seeds: int) -> np.ndarray:
        result = self.solve_ik(target, seeds, table_seeds)
        if result.success:
            return result.q
        free = self.solve_ik(target, [result.q, *seeds], 2, limits=False)
        if free.success:
            # a revolute joint a full turn out is the same joint inside its range
            lo, hi = self.lower[:7], self.upper[:7]
            wrapped = lo + np.mod(free.q - lo, 2 * math.pi)
            if np.all(wrapped <= hi):
                return wrapped
            raise GraspRejected("joint_limits", f"{what} pose needs joints outside their limits")
        raise GraspRejected("unreachable", f"{what} pose out of reach (best error "
                            f"{result.position_error * 1e3:.1f} mm, "
                            f"{math.degrees(result.angle_error):.1f} deg)")

    def _line(self, what: str, start: np.ndarray, offset: np.ndarray, q_start: np.ndarray) -> np.ndarray:
        """(K, 7) IK solutions along the straight line from pose ``start`` (solved: ``q_start``)
        to ``start`` translated by ``offset`` (3,) [m], orientation fixed, continuation-seeded.

        Raises:
            GraspRejected: a pose on the line has no solution near its neighbour's
                (discontinuity when the end pose is reachable from elsewhere), or a joint jumps
                more than ``continuity.max_joint_step`` between neighbours (discontinuity).
        """
        cfg = self.config
        n = max(1, math.ceil(float(np.linalg.norm(offset)) / cfg.continuity_path_step))
        path = [q_start]
        target = start.copy()
        for k in range(1, n + 1):
            target[:3, 3] = start[:3, 3] + offset * (k / n)
            result = self.solve_ik(target, [path[-1]])
            if not result.success:
                self._ik_or_reject(what, target, [], cfg.ik_seeds)  # raises unless reachable elsewhere
                raise GraspRejected("discontinuity", f"{what}: the straight line leaves the grasp's "
                                    f"IK branch after {(k - 1) / n * 100:.0f}%")
            jump = float(np.abs(result.q - path[-1]).max())
            if jump > cfg.continuity_max_joint_step:
                raise GraspRejected("discontinuity", f"{what}: a joint jumps {jump:.2f} rad between "
                                    "neighbouring poses")
            path.append(result.q)
        return np.array(path)

    def _object_width(self, grasp: np.ndarray) -> float:
        """Width of the object between the fingers along the closing direction [m].

        From the object points of the grasped face under the palm (in the grasp frame: |x| <=
        half the palm, |z| <= FACE_LAYER, |y| <= half the opening): twice their largest |y|, so
        that neither finger is commanded into the face's edges (deeper points may belong to
        other parts, e.g. a table's legs behind its top's edge). Without such points, the box's
        extent along y; 0 when nothing is known (the hand closes fully).

        Args:
            grasp: (4, 4) grasp pose in the cloud frame.
        """
        scene = self._scene
        if scene.points is not None and len(scene.points):
            local = (np.asarray(scene.points, dtype=float) - grasp[:3, 3]) @ grasp[:3, :3]
            inside = (np.abs(local[:, 0]) <= PALM_HALF_WIDTH) & (np.abs(local[:, 2]) <= FACE_LAYER) & \
                (np.abs(local[:, 1]) <= HAND_HALF_OPENING)
            if inside.any():
                return float(2 * np.abs(local[inside, 1]).max())
        if scene.box_center is None:
            return 0.0
        y_in_box = np.einsum("kji,j->ki", np.asarray(scene.box_rotation), grasp[:3, 1])
        return float(2 * (np.abs(y_in_box) * np.asarray(scene.box_half)).sum(axis=1).max())

    def _dense(self, path: np.ndarray) -> np.ndarray:
        """(S, n) configurations along the polyline ``path`` (K, n), at most ``check.step`` apart,
        every vertex included."""
        out = [path[:1]]
        for a, b in zip(path[:-1], path[1:]):
            n = max(1, math.ceil(float(np.abs(b - a).max()) / self.config.check_step))
            s = np.linspace(0.0, 1.0, n + 1)[1:, None]
            out.append(a + s * (b - a))
        return np.vstack(out)

    # ---- trajectory -----------------------------------------------------------------------

    def trajectory(self, segments: list[np.ndarray], names: tuple[str, ...]) -> Trajectory:
        """Time-parameterise joint-space polylines, one after the other, stopping between them.

        Each segment (K, 11) is a polyline q(sigma), sigma in [0, 1] proportional to the
        largest joint motion along it; sigma(t) is a quintic (minimum-jerk) scaling
        10 tau^3 - 15 tau^4 + 6 tau^5 whose duration T keeps every joint within
        ``velocity_scale`` times its velocity limit (peak sigma' = 1.875 / T) and, over the
        segment's chord, its acceleration limit (peak sigma'' = 5.7735 / T^2). Samples every
        TRAJECTORY_DT seconds, velocities q'(t) = dq/dsigma * sigma'(t).

        Args:
            segments: polylines of full configurations (7 arm then 4 hand joints) [rad], each
                starting where the previous ends.
            names: the waypoint names: the start, then the end of each segment.
        """
        scale = self.config.velocity_scale
        v_max, a_max = scale * self.velocity_limit, scale * self.acceleration_limit
        first = segments[0][0]
        times, positions, velocities = [0.0], [first], [np.zeros_like(first)]
        marks = {names[0]: 0}
        t0 = 0.0
        for name, path in zip(names[1:], segments):
            steps = np.diff(path, axis=0)
            length = np.abs(steps).max(axis=1)
            total = float(length.sum())
            if total < 1e-12:
                marks[name] = len(times) - 1
                continue
            sigma = np.concatenate([[0.0], np.cumsum(length)]) / total
            width = np.where(length > 0, length / total, 1.0)  # sigma span of each piece
            slope = steps / width[:, None]  # dq/dsigma on each piece (0 on repeated points)
            slope_max = np.abs(slope).max(axis=0)
            chord = np.abs(path[-1] - path[0])
            duration = max(1.875 * float((slope_max / v_max).max()),
                           math.sqrt(5.7735 * float((np.maximum(chord, 1e-12) / a_max).max())),
                           TRAJECTORY_DT)
            n = math.ceil(duration / TRAJECTORY_DT)
            tau = np.arange(1, n + 1) / n
            s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
            ds = 30 * tau ** 2 * (1 - tau) ** 2 / duration
            piece = np.clip(np.searchsorted(sigma, s, side="right") - 1, 0, len(steps) - 1)
            frac = (s - sigma[piece]) / width[piece]
            times += list(t0 + tau * duration)
            positions += list(path[piece] + frac[:, None] * steps[piece])
            velocities += list(slope[piece] * ds[:, None])
            t0 += duration
            marks[name] = len(times) - 1
        return Trajectory(self.joint_names, np.array(times), np.array(positions),
                          np.array(velocities), marks)

    # ---- selection ------------------------------------------------------------------------

    def select(self, grasps: np.ndarray, scene: Scene, max_candidates: int | None = None,
               start: np.ndarray | None = None) -> tuple[MotionPlan | None, list[tuple[int, str, str]]]:
        """Walk the ranking and plan the first feasible grasp.

        Args:
            grasps: (N, 4, 4) grasp poses in the cloud frame, best first.
            scene: support plane and object box, cloud frame.
            max_candidates: stop after this many (None: all).
            start: (7,) the arm's measured configuration [rad], where the motion starts (None:
                the ``home`` parameter).
        Returns:
            (the plan of the first feasible grasp or None, the (index, reason, detail) of every
            grasp rejected before it).
        Raises:
            ArmError: a pose, the scene or the start is not finite, or the start is not 7 joints
                within the joint limits (``START_LIMIT_TOLERANCE``).
        """
        grasps = np.asarray(grasps, dtype=float)
        if start is not None:
            start = np.asarray(start, dtype=float)
            if start.shape != (len(ARM_JOINTS),) or not np.all(np.isfinite(start)):
                raise ArmError(f"the start configuration must be {len(ARM_JOINTS)} finite joint angles")
            lo, hi = self.lower[:7] - START_LIMIT_TOLERANCE, self.upper[:7] + START_LIMIT_TOLERANCE
            if np.any(start < lo) or np.any(start > hi):
                raise ArmError(f"the start configuration {np.round(start, 3).tolist()} is outside the "
                               "joint limits")
        if grasps.ndim != 3 or grasps.shape[1:] != (4, 4) or not np.all(np.isfinite(grasps)):
            raise ArmError("grasp poses must be finite (N, 4, 4) transforms")
        values = [scene.plane_point, scene.plane_normal]
        if scene.box_center is not None:
            values += [scene.box_center, scene.box_rotation, scene.box_half]
        if scene.points is not None:
            values.append(scene.points)
        if not all(np.all(np.isfinite(v)) for v in values) or np.linalg.norm(scene.plane_normal) < 1e-9:
            raise ArmError("support plane or object box is not finite")
        self.set_scene(scene)
        rejections: list[tuple[int, str, str]] = []
        for i in range(len(grasps) if max_candidates is None else min(len(grasps), max_candidates)):
            try:
                return self.plan(i, grasps[i], start), rejections
            except GraspRejected as exc:
                first = exc
            if first.detail.endswith(OUT_OF_REACH):  # the turned-over pose is just as far
                rejections.append((i, first.reason, first.detail))
                continue
            try:  # the hand is symmetric under a half turn about its approach axis
                plan = self.plan(i, grasps[i] @ TURN_OVER, start)
                return dataclasses.replace(plan, turned=True), rejections
            except GraspRejected:
                rejections.append((i, first.reason, first.detail))
        return None, rejections


def _with_hand(path: np.ndarray, hand: np.ndarray) -> np.ndarray:
    """(K, 11) full configurations of an arm path (K, 7) with the hand joints (4,) fixed."""
    return np.column_stack([path, np.tile(hand, (len(path), 1))])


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


def wrench_in_grasp_frame(force: np.ndarray, torque: np.ndarray, about: np.ndarray,
                          grasp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
