"""The Panda arm with the Barrett-style hand as one Pinocchio model: kinematics, collision
geometry (checked with coal), the scene's slab and boxes, and the hand's configurations.

The Panda arm of ``example-robot-data`` with its own hand and fingers stripped from the URDF,
the project's ``urdf/barrett_hand.urdf`` appended at the flange (``panda_link8``, turned -45 deg
about z as the Panda's own hand). Everything is in the arm's base frame.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import coal
import example_robot_data
import numpy as np
import pinocchio as pin

from loadshare_ros.core.arm.config import (
    ARM_JOINTS,
    FINGER_LENGTH,
    HAND_HALF_OPENING,
    HAND_JOINTS,
    ArmError,
)
from loadshare_ros.core.arm.scene import MAX_OBJECT_BOXES, Scene
from loadshare_ros.core.frames import frame_from_z

HAND_URDF_NAME = "barrett_hand.urdf"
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
SLAB = "support_slab"
BOX_NAMES = tuple(f"object_box_{k}" for k in range(MAX_OBJECT_BOXES))


@functools.cache
def find_hand_urdf() -> Path:
    """The hand's URDF: ``urdf/`` of the source tree this package runs from, else the installed
    ``share/loadshare_ros/urdf`` (a colcon build, found through the ament index).

    Raises:
        FileNotFoundError: in neither place (an incomplete installation).
    """
    source = Path(__file__).resolve().parents[3] / "urdf" / HAND_URDF_NAME
    if source.is_file():
        return source
    try:  # only an installed package needs the ament index
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        installed = Path(get_package_share_directory("loadshare_ros")) / "urdf" / HAND_URDF_NAME
    except (ImportError, PackageNotFoundError, OSError) as exc:  # OSError: no AMENT_PREFIX_PATH
        raise FileNotFoundError(f"{source} is missing and no installed loadshare_ros: {exc}") from exc
    if not installed.is_file():
        raise FileNotFoundError(f"neither {source} nor {installed} exists")
    return installed


def panda_urdf_without_hand() -> tuple[str, list[str]]:
    """The Panda URDF of example-robot-data as a string, its hand and fingers removed, and the
    package directories its meshes resolve against."""
    urdf = (
        Path(example_robot_data.getModelPath("panda_description/urdf/panda.urdf"))
        / "panda_description"
        / "urdf"
        / "panda.urdf"
    )
    root = ET.parse(urdf).getroot()
    for element in list(root):
        child = element.find("child")
        if (element.tag == "link" and element.get("name") in PANDA_HAND_LINKS) or (
            element.tag == "joint" and child is not None and child.get("link") in PANDA_HAND_LINKS
        ):
            root.remove(element)
    # package://example-robot-data/robots/... resolves against the directory holding the package
    package_dir = str(urdf.parents[3].parent)
    return ET.tostring(root, encoding="unicode"), [package_dir]


def hand_open() -> np.ndarray:
    """(4,) hand joints: spread 0, fingers straight (widest opening)."""
    return np.zeros(len(HAND_JOINTS))


def hand_closed(width: float) -> np.ndarray:
    """(4,) hand joints closed until the fingertips reach an object ``width`` [m] wide.

    The real hand's controller stops each finger at contact; the command here is the angle at
    which a straight finger's tip meets the object's side.
    """
    gap = max(HAND_HALF_OPENING - 0.5 * width, 0.0)
    angle = math.asin(min(gap / FINGER_LENGTH, 1.0))
    return np.array([0.0, angle, angle, angle])


class RobotModel:
    """The arm and hand: forward kinematics and collision checks against the placed scene.

    Reuses its Pinocchio Data objects: one instance per thread.

    Attributes:
        model, data: the full model (7 arm + 4 actuated hand joints, nq = 11).
        collision_model, collision_data: arm (convex hulls of its link meshes) and hand
            collision geometry plus the scene (a slab under the support plane, the object boxes).
        visual_model: arm and hand visual geometry (meshes and primitives), None unless asked for.
        ik_model, ik_data: the 7-DOF arm alone with the grasp frame (the hand joints do not move
            the grasp frame); tcp_frame: the grasp frame's id in ik_model.
        joint_names: the 7 arm then the 4 actuated hand joints; lower, upper [rad],
            velocity_limit [rad/s], acceleration_limit [rad/s^2]: theirs, (11,) each.
    """

    def __init__(self, hand_urdf: Path | None = None, visual: bool = False) -> None:
        hand_path = str(hand_urdf or find_hand_urdf())
        arm_xml, package_dirs = panda_urdf_without_hand()
        arm = pin.buildModelFromXML(arm_xml)
        arm_geom = pin.buildGeomFromUrdfString(arm, arm_xml, pin.COLLISION, package_dirs=package_dirs)
        hand = pin.buildModelFromUrdf(hand_path, mimic=True)
        hand_geom = pin.buildGeomFromUrdf(hand, hand_path, pin.COLLISION)
        flange = arm.getFrameId(FLANGE)
        self.model, self.collision_model = pin.appendModel(
            arm, hand, arm_geom, hand_geom, flange, FLANGE_TO_HAND
        )
        self.visual_model = None
        if visual:
            arm_vis = pin.buildGeomFromUrdfString(arm, arm_xml, pin.VISUAL, package_dirs=package_dirs)
            hand_vis = pin.buildGeomFromUrdf(hand, hand_path, pin.VISUAL)
            _, self.visual_model = pin.appendModel(arm, hand, arm_vis, hand_vis, flange, FLANGE_TO_HAND)
        self.data = self.model.createData()
        self.joint_names = ARM_JOINTS + HAND_JOINTS
        self._q_index = np.array(
            [self.model.joints[self.model.getJointId(n)].idx_q for n in self.joint_names]
        )
        if self.model.nq != len(self.joint_names):
            raise RuntimeError(f"expected {len(self.joint_names)} joints, model has {self.model.nq}")
        self.lower = self.model.lowerPositionLimit[self._q_index].copy()
        self.upper = self.model.upperPositionLimit[self._q_index].copy()
        self.velocity_limit = self.model.velocityLimit[self._q_index].copy()
        self.acceleration_limit = np.array(ARM_ACCELERATION + (HAND_ACCELERATION,) * len(HAND_JOINTS))

        self.ik_model = arm.copy()
        tcp = FLANGE_TO_HAND * pin.SE3(hand.frames[hand.getFrameId(TCP)].placement)
        self.ik_model.addFrame(
            pin.Frame(
                TCP, arm.frames[flange].parentJoint, flange, arm.frames[flange].placement * tcp, pin.OP_FRAME
            )
        )
        self.ik_data = self.ik_model.createData()
        self.tcp_frame = self.ik_model.getFrameId(TCP)
        self._add_scene_geometry()

    def _add_scene_geometry(self) -> None:
        """The slab and the object boxes, and the collision pairs of robot and scene."""
        cm = self.collision_model
        for g in cm.geometryObjects:
            if isinstance(g.geometry, coal.BVHModelBase):
                # convex hulls of the Panda's link meshes: conservative, and GJK on them is
                # about 2.5x faster than the mesh BVH tests
                g.geometry.buildConvexRepresentation(True)
                g.geometry = g.geometry.convex
        robot = [g.name for g in cm.geometryObjects]
        self._slab = coal.Box(20.0, 20.0, 1.0)
        self._boxes = [coal.Box(0.1, 0.1, 0.1) for _ in BOX_NAMES]
        for name, shape in ((SLAB, self._slab), *zip(BOX_NAMES, self._boxes)):
            cm.addGeometryObject(pin.GeometryObject(name, 0, 0, pin.SE3.Identity(), shape))
        link_of = {g.name: self.model.frames[g.parentFrame].name for g in cm.geometryObjects}
        hand = [g for g in robot if link_of[g].startswith("bh_")]
        for a, b in _collision_pairs(robot, hand, link_of):
            cm.addCollisionPair(pin.CollisionPair(cm.getGeometryId(a), cm.getGeometryId(b)))
        self.collision_data = cm.createData()
        index = {
            (cm.collisionPairs[k].first, cm.collisionPairs[k].second): k
            for k in range(len(cm.collisionPairs))
        }
        box_ids = [cm.getGeometryId(name) for name in BOX_NAMES]
        hand_ids = {cm.getGeometryId(g) for g in hand}
        # per object box: its pairs, and those with the hand
        self._box_pairs = [[k for (a, b), k in index.items() if i in (a, b)] for i in box_ids]
        self._hand_box_pairs = [
            k
            for (a, b), k in index.items()
            if (a in box_ids or b in box_ids) and (a in hand_ids or b in hand_ids)
        ]
        self._slab_id, self._box_ids = cm.getGeometryId(SLAB), box_ids
        self._n_boxes = 0

    def place_scene(self, scene: Scene, base_transform: np.ndarray) -> None:
        """Place the support slab and the object boxes (cloud frame) in the base frame, whose
        pose in the cloud frame is ``base_transform`` (4, 4); the hand may not touch them."""
        base_inv = np.linalg.inv(base_transform)
        normal = np.asarray(scene.plane_normal, dtype=float)
        normal = normal / np.linalg.norm(normal)
        slab_rot = base_inv[:3, :3] @ frame_from_z(normal)
        slab_pos = base_inv[:3, :3] @ (np.asarray(scene.plane_point) - 0.5 * normal) + base_inv[:3, 3]
        cm = self.collision_model
        cm.geometryObjects[self._slab_id].placement = pin.SE3(slab_rot, slab_pos)
        boxes = scene.boxes()
        centers, rotations, halves = boxes if boxes is not None else (np.empty((0, 3)),) * 3
        if len(centers) > MAX_OBJECT_BOXES:
            raise ArmError(f"at most {MAX_OBJECT_BOXES} object boxes, got {len(centers)}")
        footprints = scene.box_footprint
        for k in range(len(centers)):
            half = np.maximum(halves[k], 1e-4)
            shape: coal.ShapeBase = self._boxes[k]
            if footprints is None:
                shape.halfSide = half
                shape.computeLocalAABB()
            else:
                shape = prism(footprints[k], half[2])
            obj = cm.geometryObjects[self._box_ids[k]]
            obj.geometry = shape  # Pinocchio reads the shape at each check: no new data needed
            pos = base_inv[:3, :3] @ centers[k] + base_inv[:3, 3]
            obj.placement = pin.SE3(base_inv[:3, :3] @ rotations[k], pos)
        self._n_boxes = len(centers)
        self.set_pairs(hand_touches_object=False)

    def set_pairs(self, hand_touches_object: bool) -> None:
        """Check the placed object boxes against the robot, or against the arm alone."""
        active = self.collision_data.activeCollisionPairs
        for i, pairs in enumerate(self._box_pairs):
            for k in pairs:
                active[k] = i < self._n_boxes
        if hand_touches_object:
            for k in self._hand_box_pairs:
                active[k] = False

    def in_collision(self, q: np.ndarray) -> bool:
        """Whether the full configuration q (11,) collides (with the active pairs)."""
        return bool(
            pin.computeCollisions(
                self.model, self.data, self.collision_model, self.collision_data, self.full(q), True
            )
        )

    def colliding_pair(self, q: np.ndarray) -> tuple[str, str] | None:
        """Names of the first colliding pair at q (11,), None when collision-free."""
        pin.computeCollisions(
            self.model, self.data, self.collision_model, self.collision_data, self.full(q), True
        )
        for k, result in enumerate(self.collision_data.collisionResults):
            if self.collision_data.activeCollisionPairs[k] and result.isCollision():
                pair = self.collision_model.collisionPairs[k]
                objs = self.collision_model.geometryObjects
                return objs[pair.first].name, objs[pair.second].name
        return None

    def full(self, q: np.ndarray) -> np.ndarray:
        """(nq,) Pinocchio configuration of q (11,) in ``joint_names`` order."""
        full = np.empty(self.model.nq)
        full[self._q_index] = q
        return full

    def tcp_pose(self, q_arm: np.ndarray) -> np.ndarray:
        """(4, 4) grasp-frame pose in the base frame for the 7 arm joints q_arm [rad]."""
        pin.framesForwardKinematics(self.ik_model, self.ik_data, np.asarray(q_arm, dtype=float))
        return self.ik_data.oMf[self.tcp_frame].homogeneous


def prism(footprint: np.ndarray, half_height: float) -> coal.Convex:
    """The convex prism of a (M, 2) convex counter-clockwise polygon, from -half_height to
    +half_height in z; repeated vertices (a rectangle's 16-gon) are dropped."""
    keep = np.linalg.norm(footprint - np.roll(footprint, 1, axis=0), axis=1) > 1e-9
    polygon = footprint[keep] if keep.sum() >= 3 else footprint
    m = len(polygon)
    vertices = coal.StdVec_Vec3s()
    for z in (-half_height, half_height):
        for u, v in polygon:
            vertices.append(np.array([u, v, z]))
    triangles = coal.StdVec_Triangle()
    for i in range(1, m - 1):  # the caps as fans, facing out
        triangles.append(coal.Triangle(0, i + 1, i))
        triangles.append(coal.Triangle(m, m + i, m + i + 1))
    for i in range(m):  # the sides
        j = (i + 1) % m
        triangles.append(coal.Triangle(i, j, m + j))
        triangles.append(coal.Triangle(i, m + j, m + i))
    return coal.Convex(vertices, triangles)


def _collision_pairs(robot: list[str], hand: list[str], link_of: dict[str, str]) -> list[tuple[str, str]]:
    """The geometry pairs to check: arm self-collision, the hand with the arm below its mount,
    every link but the base with the slab, and the whole robot with every object box."""
    arm = [g for g in robot if g not in hand]
    pairs = []
    for a, b in ARM_SELF_PAIRS:
        pairs += [(ga, gb) for ga in arm if link_of[ga] == a for gb in arm if link_of[gb] == b]
    pairs += [(ga, gh) for ga in arm if link_of[ga] not in HAND_MOUNT_LINKS for gh in hand]
    # The base stands on the support: every other link is checked against the slab.
    pairs += [(g, SLAB) for g in robot if link_of[g] != "panda_link0"]
    pairs += [(g, box) for box in BOX_NAMES for g in robot]
    return pairs
