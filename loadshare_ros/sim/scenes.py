"""Parametric scenes of the paper's lifting experiments: an object on the floor, a fixed Kinect,
and a human hand and forearm that approach over several frames, close on a grasp point on one of
the object's top edges, then hold still.

World frame: z up, the floor is z = 0. Every part is a solid box or cylinder with a density, so
the true centre of gravity is the volume-weighted mean of the parts' centres (not a property of
the visible points). Frames of a sequence: ``alone`` (no hand), ``approach`` (hand closing in),
``touch`` (first frame with the hand on the object) and ``hold`` (touch and after, hand still).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from loadshare_ros.core.frames import matrix_to_quat, transform

# Box: the paper's cardboard box weighs about 4.2 N; a solid box of its size has this density.
BOX_SIZE = (0.40, 0.30, 0.20)
BOX_WEIGHT = 4.2  # [N]
GRAVITY = 9.81  # [m/s^2]
WOOD = 700.0  # [kg/m^3] MDF / beech
HAND_APPROACH = 0.30  # [m] distance of the hand from its grasp pose on the first approach frame
APPROACH_ELEVATION = float(np.degrees(np.arctan2(0.8, 0.6)))  # [deg] 53.13: along 0.6 outward + 0.8 up
FOREARM_ANGLE = 35.0  # [deg] of the forearm above the horizontal
# The recorded bags used these rounded (cos, sin) pairs; the defaults keep them so the bags stay
# byte-identical (0.819, 0.574 is 1.2e-4 longer than a unit vector).
_LEGACY_COS_SIN = {APPROACH_ELEVATION: (0.6, 0.8), FOREARM_ANGLE: (0.819, 0.574)}
# Open Barrett hand: 0.36 m between the fingers' inner faces, less 0.015 m clearance each side.
HAND_MAX_WIDTH = 0.33  # [m] widest part extent the fingers can close across
HAND_MIN_EXTENT = 0.025  # [m] narrowest face extent a finger pad can press on


@dataclasses.dataclass(frozen=True, eq=False)
class Part:
    """A solid primitive.

    Attributes:
        name: unique within the scene.
        shape: ``box`` (size = edge lengths along the part's x, y, z) or ``cylinder`` (size =
            (diameter, diameter, length), axis along the part's z).
        size: (3,) [m].
        pose: (4, 4) world_T_part, the part's centre and axes.
        density: [kg/m^3].
    """

    name: str
    shape: str
    size: tuple[float, float, float]
    pose: np.ndarray
    density: float

    @property
    def volume(self) -> float:
        """[m^3]."""
        a, b, c = self.size
        return float(np.pi * a * b / 4 * c) if self.shape == "cylinder" else float(a * b * c)

    @property
    def mass(self) -> float:
        """[kg]."""
        return self.volume * self.density

    @property
    def center(self) -> np.ndarray:
        """(3,) centre in the world [m] (the centre of mass of a uniform primitive)."""
        return self.pose[:3, 3].copy()

    def mesh(self, segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3) world [m], triangles (T, 3) int) of the part's surface."""
        half = np.asarray(self.size) / 2
        if self.shape == "box":
            corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
            local = corners * half
            tris = np.array(
                [
                    [0, 1, 3],
                    [0, 3, 2],
                    [4, 6, 7],
                    [4, 7, 5],
                    [0, 4, 5],
                    [0, 5, 1],
                    [2, 3, 7],
                    [2, 7, 6],
                    [0, 2, 6],
                    [0, 6, 4],
                    [1, 5, 7],
                    [1, 7, 3],
                ]
            )
        else:
            ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
            ring = np.stack([half[0] * np.cos(ang), half[1] * np.sin(ang)], axis=1)
            local = np.vstack(
                [
                    np.column_stack([ring, np.full(segments, -half[2])]),
                    np.column_stack([ring, np.full(segments, half[2])]),
                    [[0, 0, -half[2]], [0, 0, half[2]]],
                ]
            )
            i = np.arange(segments)
            j = (i + 1) % segments
            bottom, top = 2 * segments, 2 * segments + 1
            tris = np.vstack(
                [
                    np.column_stack([i, j, j + segments]),
                    np.column_stack([i, j + segments, i + segments]),
                    np.column_stack([np.full(segments, bottom), j, i]),
                    np.column_stack([np.full(segments, top), i + segments, j + segments]),
                ]
            )
        return local @ self.pose[:3, :3].T + self.pose[:3, 3], tris


@dataclasses.dataclass(frozen=True)
class FrameLayout:
    """Frame counts of a sequence; the hand touches at frame ``alone + approach``."""

    alone: int = 12
    approach: int = 6
    hold: int = 12

    def __post_init__(self) -> None:
        if self.alone < 1 or self.approach < 1 or self.hold < 1:
            raise ValueError(f"every phase needs at least one frame, got {self}")

    @property
    def count(self) -> int:
        return self.alone + self.approach + self.hold

    @property
    def touch(self) -> int:
        return self.alone + self.approach

    def hand_distance(self, frame: int) -> float | None:
        """Distance [m] of the hand from its grasp pose; None while it is absent."""
        if not 0 <= frame < self.count:
            raise ValueError(f"frame {frame} outside 0..{self.count - 1}")
        if frame < self.alone:
            return None
        return HAND_APPROACH * max(self.touch - frame, 0) / self.approach


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """An object on the floor, the camera and the human grasp.

    Attributes:
        name: scene name (``box``, ``table_pose1``, ``table_pose2``, ``chair``).
        parts: the object's parts.
        floor: the support.
        world_T_camera: (4, 4) pose of ``camera_depth_optical_frame`` in the world.
        grasp_point: (3,) world point on the grasped top edge [m].
        grasp_normal: (3,) outward horizontal normal of the side face below that edge.
        grasp_part: name of the grasped part.
        layout: frame counts.
        approach_elevation: [deg] above the horizontal of the hand's approach (outward and up).
        forearm_angle: [deg] of the forearm above the horizontal.
        world_T_base: (4, 4) pose of the robot's base (``panda_link0``) in the world, when the
            scene comes with a cell (the population's); None otherwise.
        draw: the parameters the scene was built from (``population.SceneDraw`` as a dict), or None.
    """

    name: str
    parts: tuple[Part, ...]
    floor: Part
    world_T_camera: np.ndarray
    grasp_point: np.ndarray
    grasp_normal: np.ndarray
    grasp_part: str
    layout: FrameLayout
    approach_elevation: float = APPROACH_ELEVATION
    forearm_angle: float = FOREARM_ANGLE
    world_T_base: np.ndarray | None = None
    draw: dict | None = None

    @property
    def mass(self) -> float:
        return sum(p.mass for p in self.parts)

    @property
    def cog(self) -> np.ndarray:
        """(3,) true centre of gravity in the world [m]: mass-weighted mean of the part centres."""
        masses = np.array([p.mass for p in self.parts])
        return (masses[:, None] * np.array([p.center for p in self.parts])).sum(0) / masses.sum()

    def hand(self, frame: int) -> tuple[Part, ...]:
        """The hand and forearm at ``frame`` (empty while absent)."""
        d = self.layout.hand_distance(frame)
        if d is None:
            return ()
        return hand_parts(self.grasp_point, self.grasp_normal, d, self.approach_elevation, self.forearm_angle)

    @property
    def base_pose(self) -> np.ndarray | None:
        """(7,) x y z [m] qx qy qz qw of the robot's base in ``camera_depth_optical_frame``
        (inv(world_T_camera) @ world_T_base), None without a cell."""
        if self.world_T_base is None:
            return None
        cam_T_base = np.linalg.inv(self.world_T_camera) @ self.world_T_base
        return np.concatenate([cam_T_base[:3, 3], matrix_to_quat(cam_T_base[:3, :3])])


def yaw(angle: float) -> np.ndarray:
    """(3, 3) rotation about the world z axis by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) world_T_camera of an optical frame (z forward, x right, y down) at ``position``
    looking at ``target``, with the image's x axis horizontal."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("the camera cannot look straight up or down")
    x /= np.linalg.norm(x)
    return transform(np.column_stack([x, np.cross(z, x), z]), np.asarray(position, float))


def _cos_sin(angle_deg: float) -> tuple[float, float]:
    if angle_deg in _LEGACY_COS_SIN:
        return _LEGACY_COS_SIN[angle_deg]
    a = np.radians(angle_deg)
    return float(np.cos(a)), float(np.sin(a))


def hand_parts(
    grasp_point: np.ndarray,
    normal: np.ndarray,
    distance: float,
    elevation_deg: float = APPROACH_ELEVATION,
    forearm_deg: float = FOREARM_ANGLE,
) -> tuple[Part, ...]:
    """Palm, fingers and forearm of a hand closing on a top edge.

    The palm lies across the edge (half over the top face), the fingers wrap down the side face,
    the forearm rises outwards at ``forearm_deg`` above the horizontal. ``distance`` [m] moves the
    whole hand away from the grasp along the outward normal tilted up by ``elevation_deg`` (default
    0.6 outward + 0.8 up); 0 is the grasp (1.5 mm clear of the surfaces).
    """
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    up = np.array([0.0, 0.0, 1.0])
    edge = np.cross(up, n)
    rot = np.column_stack([edge, n, up])
    c, s = _cos_sin(elevation_deg)
    g = np.asarray(grasp_point, float) + distance * (c * n + s * up)
    gap = 0.0015
    palm = Part("hand_palm", "box", (0.085, 0.10, 0.025), transform(rot, g + up * (gap + 0.0125)), 1000.0)
    fingers = Part(
        "hand_fingers",
        "box",
        (0.08, 0.02, 0.06),
        transform(rot, g + n * (gap + 0.01) + up * (0.025 - 0.03)),
        1000.0,
    )
    c, s = _cos_sin(forearm_deg)
    axis = c * n + s * up
    arm_rot = np.column_stack([edge, np.cross(axis, edge), axis])
    start = g + n * 0.05 + up * (gap + 0.0125)
    forearm = Part("forearm", "cylinder", (0.07, 0.07, 0.28), transform(arm_rot, start + axis * 0.15), 1000.0)
    return palm, fingers, forearm


GRASPABLE_RULE = (
    f"a part fits the open hand when it can be closed across one of its axes (box: x, y, z; "
    f"cylinder: its diameter or its length) at most {HAND_MAX_WIDTH} m wide, on faces at "
    f"least {HAND_MIN_EXTENT} m in both extents; not vertically when it stands on the floor"
)


def graspable(parts: tuple[Part, ...]) -> dict:
    """Whether the open robot hand (Barrett: 0.36 m between the fingers' inner faces, 0.015 m
    clearance each side) fits some part of the object: ``GRASPABLE_RULE``.

    The fingers close along one axis of a part (box: an edge direction; cylinder: across the
    diameter or along the axis); the width along it must be <= ``HAND_MAX_WIDTH`` and the two faces
    they press on >= ``HAND_MIN_EXTENT`` in both extents (a cylinder's curved side counts as its
    diameter x length). A part standing on the floor cannot be closed along the vertical (no finger
    gets under it). A thin table top fits: the fingers close across its thickness.

    Returns:
        {"any": some part fits, "parts": the names of those, "narrowest": {part: the smallest
        width [m] it can be closed across, or None}, "rule": GRASPABLE_RULE, "reason": why not, or
        None}.
    """
    narrowest: dict[str, float | None] = {}
    for p in parts:
        widths = np.asarray(p.size, float)  # a cylinder's (d, d, length) works the same way
        vertical = np.abs(p.pose[2, :3]) > 0.99  # which part axes are vertical
        on_floor = p.mesh()[0][:, 2].min() < 1e-6
        ok = [
            float(widths[a])
            for a in range(3)
            if widths[a] <= HAND_MAX_WIDTH
            and np.delete(widths, a).min() >= HAND_MIN_EXTENT
            and not (on_floor and vertical[a])
        ]
        narrowest[p.name] = min(ok) if ok else None
    fitting = [name for name, w in narrowest.items() if w is not None]
    reason = None
    if not fitting:
        reason = (
            "no part fits the open hand: every way to close the fingers across a part is wider than "
            f"{HAND_MAX_WIDTH} m or presses on a face narrower than {HAND_MIN_EXTENT} m ("
            + "; ".join(f"{p.name} {' x '.join(f'{s:.3f}' for s in p.size)} m" for p in parts)
            + ")"
        )
    return {
        "any": bool(fitting),
        "parts": fitting,
        "narrowest": {k: None if v is None else round(v, 6) for k, v in narrowest.items()},
        "rule": GRASPABLE_RULE,
        "reason": reason,
    }


def _box(name: str, size, rotation: np.ndarray, origin: np.ndarray, center_local, density: float) -> Part:
    """A box part whose centre is ``center_local`` in an object frame (rotation, origin)."""
    return Part(
        name,
        "box",
        tuple(float(s) for s in size),
        transform(rotation, origin + rotation @ np.asarray(center_local, float)),
        density,
    )


def _edge(part: Part, side: str, along: float) -> tuple[np.ndarray, np.ndarray]:
    """(point, outward normal) on the top edge of ``part``'s face ``side`` (+x, -x, +y, -y);
    ``along`` in [-1, 1] slides along the edge from one end to the other."""
    axis = {"x": 0, "y": 1}[side[1]]
    sign = 1.0 if side[0] == "+" else -1.0
    half = np.asarray(part.size) / 2
    local = np.array([0.0, 0.0, half[2]])
    local[axis] = sign * half[axis]
    local[1 - axis] = along * half[1 - axis]
    normal = np.zeros(3)
    normal[axis] = sign
    rot = part.pose[:3, :3]
    return rot @ local + part.pose[:3, 3], rot @ normal


FLOOR = Part("floor", "box", (8.0, 8.0, 0.05), transform(np.eye(3), np.array([0.0, 0.0, -0.025])), 0.0)
DEFAULT_CAMERA = ((0.0, -1.45, 1.15), (0.0, 0.0, 0.2))  # position, target in the world [m]


def box_parts(rotation: np.ndarray, origin: np.ndarray) -> tuple[Part, ...]:
    density = BOX_WEIGHT / GRAVITY / float(np.prod(BOX_SIZE))
    return (_box("box", BOX_SIZE, rotation, origin, (0, 0, BOX_SIZE[2] / 2), density),)


def table_parts(rotation: np.ndarray, origin: np.ndarray) -> tuple[Part, ...]:
    """A 0.90 x 0.55 m top, 0.025 m thick, 0.50 m high, on four 0.045 m square legs."""
    top = (0.90, 0.55, 0.025)
    height, leg, inset = 0.50, 0.045, 0.04
    parts = [_box("top", top, rotation, origin, (0, 0, height - top[2] / 2), WOOD)]
    leg_len = height - top[2]
    for i, (sx, sy) in enumerate([(-1, -1), (1, -1), (1, 1), (-1, 1)]):
        c = (sx * (top[0] / 2 - inset - leg / 2), sy * (top[1] / 2 - inset - leg / 2), leg_len / 2)
        parts.append(_box(f"leg{i}", (leg, leg, leg_len), rotation, origin, c, 500.0))
    return tuple(parts)


def chair_parts(rotation: np.ndarray, origin: np.ndarray) -> tuple[Part, ...]:
    """A 0.42 x 0.40 seat at 0.45 m, a 0.38 m backrest along its +y edge, four legs."""
    seat = (0.42, 0.40, 0.03)
    height, leg = 0.45, 0.035
    back = (0.42, 0.025, 0.38)
    parts = [
        _box("seat", seat, rotation, origin, (0, 0, height - seat[2] / 2), WOOD),
        _box("backrest", back, rotation, origin, (0, seat[1] / 2 - back[1] / 2, height + back[2] / 2), WOOD),
    ]
    leg_len = height - seat[2]
    for i, (sx, sy) in enumerate([(-1, -1), (1, -1), (1, 1), (-1, 1)]):
        c = (sx * (seat[0] / 2 - leg / 2), sy * (seat[1] / 2 - leg / 2), leg_len / 2)
        parts.append(_box(f"leg{i}", (leg, leg, leg_len), rotation, origin, c, 900.0))
    return tuple(parts)


# name: (builder, yaw [deg], origin (x, y) [m], grasped part, side, position along the edge)
SCENES = {
    "box": (box_parts, 20.0, (0.0, 0.0), "box", "-x", 0.0),
    "table_pose1": (table_parts, 0.0, (0.0, 0.1), "top", "-x", 0.2),
    "table_pose2": (table_parts, -35.0, (0.05, 0.15), "top", "+x", 0.3),
    "chair": (chair_parts, 25.0, (0.0, 0.0), "seat", "-x", -0.2),
}


Camera = tuple[tuple[float, float, float], tuple[float, float, float]]


def make_scene(name: str, layout: FrameLayout = FrameLayout(), camera: Camera = DEFAULT_CAMERA) -> Scene:
    """One of ``SCENES`` seen from ``camera`` = (position, target) in the world [m].

    Raises:
        ValueError: unknown scene name, or a camera looking straight up or down.
    """
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r}; one of {sorted(SCENES)}")
    builder, yaw_deg, xy, grasp_part, side, along = SCENES[name]
    parts = builder(yaw(np.radians(yaw_deg)), np.array([xy[0], xy[1], 0.0]))
    part = next(p for p in parts if p.name == grasp_part)
    point, normal = _edge(part, side, along)
    return Scene(
        name,
        parts,
        FLOOR,
        look_at(np.array(camera[0]), np.array(camera[1])),
        point,
        normal,
        grasp_part,
        layout,
    )
