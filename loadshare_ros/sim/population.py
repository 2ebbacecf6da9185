"""A seeded random population of plausible load-sharing scenes (numpy only, no ROS).

``draw(seed)`` draws one ``SceneDraw`` from ``np.random.default_rng(seed)``: a kind (box, table,
round_table, bench, stool, chair, crate, uniformly) with its dimensions and densities over the
ranges of ``RANGES``, a yaw over the full turn, the human's grasp on a top edge of the grasped part
(``GRASPS``) at [-0.6, 0.6] of the edge's half length (a round top: a rim point), the hand's
approach elevation and forearm angle, the camera and the noise model. ``build(draw)`` turns it
into a ``Scene`` with the cell: the robot (``panda_link0``) on the floor across the object from
the human.

World frame: z up, floor z = 0, the object's footprint centre at the origin. The cell: with n the
human side's outward horizontal normal and d = -n, the base stands at (e + 0.30) d, where e is the
footprint's farthest extent along d (max over its corners of c . d), its x axis pointing at the
origin. The camera looks across the human-robot line from the side: its horizontal direction from
the object is perpendicular to d (side drawn) turned by up to +-30 deg, 1.0-2.5 m away, 1.1-1.6 m
high, looking at the footprint centre at 60-90 % of the object's height; a view is redrawn (same
rng) until the object's bounding box lies in the VGA image, no corner is nearer than 0.6 m and
the camera sees the human's hand (``grasp_visible``: no part, e.g. a chair's backrest, hides it).
So the grasped side's normal is always 60-120 deg from the direction to the camera (rule: 30-120).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from loadshare_ros.core.frames import transform
from loadshare_ros.sim.camera import KinectModel
from loadshare_ros.sim.scenes import (
    FLOOR,
    FrameLayout,
    Part,
    Scene,
    _box,
    _edge,
    look_at,
    yaw,
)

KINDS = ("box", "table", "round_table", "bench", "stool", "chair", "crate")
POPULATION_LAYOUT = FrameLayout(alone=30, approach=6, hold=12)
NOISE_MODELS = {"static": 1.0, "independent": 0.0}  # KinectModel.noise_persistence
VGA = KinectModel()  # fx = fy = 525, 640 x 480: the image every view must fit in
BASE_CLEARANCE = 0.30  # [m] from the footprint's farthest corner along d to the robot's base
MIN_DEPTH = 0.6  # [m] nearest allowed bounding-box corner (the Kinect sees from 0.5 m)
MAX_VIEWS = 200  # view redraws per grasp side before the side is redrawn
MAX_SIDES = 20

WOOD = (500.0, 800.0)  # [kg/m^3]
# [m] unless named otherwise; every range is uniform. (lo, hi) per field of SceneDraw.
RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "box": {"length": (0.25, 0.60), "width": (0.15, 0.30), "height": (0.15, 0.35),
            "mass": (1.0, 8.0),  # [kg], at most BOX_MAX_DENSITY x volume
            "density": (1.0 / (0.60 * 0.30 * 0.35), 400.0)},
    "table": {"length": (0.60, 1.20), "width": (0.40, 0.80), "height": (0.40, 0.75),
              "thickness": (0.018, 0.030), "leg": (0.035, 0.060), "leg_inset": (0.0, 0.06),
              "density": WOOD, "leg_density": WOOD},
    "round_table": {"length": (0.50, 0.90), "height": (0.45, 0.75), "thickness": (0.018, 0.030),
                    "leg_pedestal": (0.06, 0.10),  # column diameter
                    "foot_fraction": (0.5, 0.7),  # foot disk diameter / top diameter
                    "foot_thickness": (0.02, 0.04),
                    "leg_legs": (0.035, 0.05), "leg_inset": (0.02, 0.08), "leg_count": (3, 4),
                    "density": WOOD, "leg_density": WOOD},
    "bench": {"length": (1.00, 1.50), "width": (0.25, 0.40), "height": (0.40, 0.50),
              "thickness": (0.025, 0.040),
              "leg_slabs": (0.025, 0.040),  # slab thickness along the bench
              "leg_legs": (0.04, 0.06), "leg_inset": (0.05, 0.15),  # from the ends
              "density": WOOD, "leg_density": WOOD},
    "stool": {"length": (0.30, 0.40),  # square side or diameter
              "height": (0.40, 0.65), "thickness": (0.025, 0.040), "leg": (0.03, 0.045),
              "leg_inset": (0.01, 0.04), "leg_count": (3, 4), "density": WOOD, "leg_density": WOOD},
    "chair": {"length": (0.38, 0.48), "width": (0.38, 0.48),  # seat width (x), depth (y)
              "height": (0.42, 0.48),  # seat height
              "thickness": (0.02, 0.04), "back_height": (0.30, 0.45), "back_thickness": (0.02, 0.03),
              "leg": (0.03, 0.045), "density": WOOD, "leg_density": WOOD},
    "crate": {"length": (0.35, 0.60), "width": (0.25, 0.40),  # width <= length
              "height": (0.20, 0.35), "thickness": (0.012, 0.018),  # walls and bottom
              "handle_drop": (0.03, 0.05),  # the short (+-x) walls are this much lower: handle holes
              "density": (300.0, 500.0)},  # light wood (poplar, pine)
    "view": {"camera_distance": (1.0, 2.5), "camera_height": (1.1, 1.6), "camera_azimuth_deg": (-30.0, 30.0),
             "target_fraction": (0.6, 0.9)},
    "hand": {"approach_elevation_deg": (35.0, 70.0), "forearm_deg": (25.0, 50.0),
             "grasp_along": (-0.6, 0.6)},
}
BOX_MAX_DENSITY = 400.0  # [kg/m^3] cardboard with contents (a box of paper)
# (grasped part, side) the human may hold; "rim": a point on a round top's rim. The chair's +y
# seat edge carries the backrest.
GRASPS = {
    "box": [("box", s) for s in ("+x", "-x", "+y", "-y")],
    "table": [("top", s) for s in ("+x", "-x", "+y", "-y")],
    "round_table": [("top", "rim")],
    "bench": [("seat", s) for s in ("+x", "-x", "+y", "-y")],
    "stool": [("seat", s) for s in ("+x", "-x", "+y", "-y")],  # round seat: rim
    "chair": [("seat", s) for s in ("+x", "-x", "-y")],
    "crate": [("end_+x", "+x"), ("end_-x", "-x"), ("side_+y", "+y"), ("side_-y", "-y")],
}
HUMAN_SIDE_DEG = (30.0, 120.0)  # angle between the grasped side's normal and the direction to the camera


@dataclasses.dataclass(frozen=True)
class SceneDraw:
    """Everything a population scene is built from (plain numbers and strings: JSON-ready).

    Lengths [m], angles [deg], densities [kg/m^3]; a field a kind does not use is 0 or "".

    Attributes:
        seed: the rng seed it was drawn from.
        kind: one of ``KINDS``.
        style: round_table ``pedestal`` | ``legs``; bench ``slabs`` | ``legs``; stool ``square`` |
            ``round``; others "".
        length, width: footprint of the box / top / seat along the object's x, y (round: diameter).
        height: height of the top surface (chair: of the seat; crate, box: overall).
        thickness: of the top / seat; crate: of its walls and bottom.
        leg: leg side (square legs) or diameter (round legs, pedestal column); bench slabs: their
            thickness.
        leg_count: legs (0 for box and crate, 1 for a pedestal, 2 slabs).
        leg_inset: [m] from the top's edge to the legs' outer faces (bench: from its ends).
        foot_diameter, foot_thickness: a pedestal's round foot.
        back_height, back_thickness: a chair's backrest above the seat.
        handle_drop: how much lower a crate's short (+-x) walls are (its handle holes).
        density, leg_density: of the box / top / seat / crate, of the legs (and pedestal).
        yaw_deg: the object's rotation about the world z.
        grasp_part, grasp_side: the part the human holds and the side of its top edge (``+x``,
            ``-x``, ``+y``, ``-y`` in the part's frame, or ``rim``).
        grasp_along: [-0.6, 0.6] position along the edge, in half lengths (rim: 0).
        grasp_angle_deg: a rim point's angle about the part's z from its x axis (else 0).
        approach_elevation_deg, forearm_deg: the hand's approach and forearm above the horizontal.
        camera_side: +1 / -1, which perpendicular to d the camera's nominal direction is (+1 = z x d).
        camera_azimuth_deg: the camera's direction from the object, from its nominal direction.
        camera_distance: horizontal, from the footprint centre; camera_height: above the floor.
        target_fraction: the camera looks at the footprint centre at this fraction of the height.
        view_redraws: views drawn and rejected before this one (image bounds, 0.6 m, the hand
            hidden).
        noise_persistence: ``KinectModel.noise_persistence`` (1 static field, 0 independent).
    """

    seed: int
    kind: str
    style: str
    length: float
    width: float
    height: float
    thickness: float
    leg: float
    leg_count: int
    leg_inset: float
    foot_diameter: float
    foot_thickness: float
    back_height: float
    back_thickness: float
    handle_drop: float
    density: float
    leg_density: float
    yaw_deg: float
    grasp_part: str
    grasp_side: str
    grasp_along: float
    grasp_angle_deg: float
    approach_elevation_deg: float
    forearm_deg: float
    camera_side: int
    camera_azimuth_deg: float
    camera_distance: float
    camera_height: float
    target_fraction: float
    view_redraws: int
    noise_persistence: float

    @property
    def name(self) -> str:
        return f"{self.kind}_{self.seed}"

    @classmethod
    def from_dict(cls, values: dict) -> SceneDraw:
        """The draw back from ``dataclasses.asdict`` (e.g. the ground truth's ``population``
        section; other keys such as ``cell`` are ignored)."""
        return cls(**{f.name: values[f.name] for f in dataclasses.fields(cls)})


_OBJECT_FIELDS = ("style", "length", "width", "height", "thickness", "leg", "leg_count", "leg_inset",
                  "foot_diameter", "foot_thickness", "back_height", "back_thickness", "handle_drop",
                  "density", "leg_density")


def _draw_object(kind: str, rng: np.random.Generator) -> dict:
    """The object fields of a ``SceneDraw`` (``_OBJECT_FIELDS``) for ``kind``."""
    r = RANGES[kind]
    f = dict.fromkeys(_OBJECT_FIELDS, 0.0) | {"style": "", "leg_count": 0}

    def u(key: str) -> float:
        return float(rng.uniform(*r[key]))

    if kind == "box":
        f |= {k: u(k) for k in ("length", "width", "height")}
        volume = f["length"] * f["width"] * f["height"]
        mass = rng.uniform(r["mass"][0], min(r["mass"][1], BOX_MAX_DENSITY * volume))  # >= 2.25 kg cap
        f["density"] = float(mass / volume)
    elif kind == "table":
        f |= {k: u(k) for k in ("length", "width", "height", "thickness", "leg", "leg_inset", "density",
                                "leg_density")}
        f["leg_count"] = 4
    elif kind == "round_table":
        f |= {k: u(k) for k in ("length", "height", "thickness", "density", "leg_density")}
        f["width"] = f["length"]
        f["style"] = str(rng.choice(["pedestal", "legs"]))
        if f["style"] == "pedestal":
            f |= {"leg": u("leg_pedestal"), "leg_count": 1, "foot_diameter": u("foot_fraction") * f["length"],
                  "foot_thickness": u("foot_thickness")}
        else:
            f |= {"leg": u("leg_legs"), "leg_inset": u("leg_inset"), "leg_count": int(rng.integers(3, 5))}
    elif kind == "bench":
        f |= {k: u(k) for k in ("length", "width", "height", "thickness", "leg_inset", "density",
                                "leg_density")}
        f["style"] = str(rng.choice(["slabs", "legs"]))
        f |= {"leg": u(f"leg_{f['style']}"), "leg_count": 2 if f["style"] == "slabs" else 4}
    elif kind == "stool":
        f |= {k: u(k) for k in ("length", "height", "thickness", "leg", "leg_inset", "density",
                                "leg_density")}
        f["width"] = f["length"]
        f["style"] = str(rng.choice(["square", "round"]))
        f["leg_count"] = 4 if f["style"] == "square" else int(rng.integers(3, 5))
    elif kind == "chair":
        f |= {k: u(k) for k in ("length", "width", "height", "thickness", "back_height", "back_thickness",
                                "leg", "density", "leg_density")}
        f["leg_count"] = 4
    elif kind == "crate":
        f |= {k: u(k) for k in ("length", "height", "thickness", "handle_drop", "density")}
        f["width"] = float(rng.uniform(r["width"][0], min(r["width"][1], f["length"])))
    else:
        raise ValueError(f"unknown kind {kind!r}; one of {KINDS}")
    return f


def _cyl(name: str, diameter: float, length: float, rotation: np.ndarray, center_local,
         density: float) -> Part:
    """A vertical cylinder part centred at ``center_local`` in the object frame (origin at 0)."""
    return Part(name, "cylinder", (float(diameter), float(diameter), float(length)),
                transform(rotation, rotation @ np.asarray(center_local, float)), density)


def object_parts(d: SceneDraw) -> tuple[Part, ...]:
    """The object's parts in the world: footprint centre at the origin, turned by ``d.yaw_deg``."""
    rot = yaw(np.radians(d.yaw_deg))
    o = np.zeros(3)
    L, W, H, t = d.length, d.width, d.height, d.thickness
    parts: list[Part] = []
    if d.kind == "box":
        return (_box("box", (L, W, H), rot, o, (0, 0, H / 2), d.density),)
    if d.kind in ("table", "chair", "bench") or (d.kind == "stool" and d.style == "square"):
        name = "top" if d.kind == "table" else "seat"
        parts.append(_box(name, (L, W, t), rot, o, (0, 0, H - t / 2), d.density))
        if d.kind == "chair":
            b = (L, d.back_thickness, d.back_height)
            parts.append(_box("backrest", b, rot, o, (0, W / 2 - b[1] / 2, H + b[2] / 2), d.density))
        leg_len = H - t
        if d.kind == "bench" and d.style == "slabs":
            for i, sx in enumerate((-1, 1)):  # slabs across the seat, inset from its ends
                c = (sx * (L / 2 - d.leg_inset - d.leg / 2), 0, leg_len / 2)
                parts.append(_box(f"slab{i}", (d.leg, W - 0.02, leg_len), rot, o, c, d.leg_density))
            return tuple(parts)
        # four square legs at the corners (bench: inset from its ends, 0.02 from its long edges)
        inset_x, inset_y = d.leg_inset, (0.02 if d.kind == "bench" else d.leg_inset)
        for i, (sx, sy) in enumerate([(-1, -1), (1, -1), (1, 1), (-1, 1)]):
            c = (sx * (L / 2 - inset_x - d.leg / 2), sy * (W / 2 - inset_y - d.leg / 2), leg_len / 2)
            parts.append(_box(f"leg{i}", (d.leg, d.leg, leg_len), rot, o, c, d.leg_density))
        return tuple(parts)
    if d.kind in ("round_table", "stool"):  # round top or seat
        name = "top" if d.kind == "round_table" else "seat"
        parts.append(_cyl(name, L, t, rot, (0, 0, H - t / 2), d.density))
        if d.style == "pedestal":
            column = H - t - d.foot_thickness
            parts.append(_cyl("column", d.leg, column, rot, (0, 0, d.foot_thickness + column / 2),
                              d.leg_density))
            parts.append(_cyl("foot", d.foot_diameter, d.foot_thickness, rot, (0, 0, d.foot_thickness / 2),
                              d.leg_density))
            return tuple(parts)
        radius = L / 2 - d.leg_inset - d.leg / 2
        ang = 2 * np.pi * np.arange(d.leg_count) / d.leg_count
        for i, a in enumerate(ang):
            c = (radius * np.cos(a), radius * np.sin(a), (H - t) / 2)
            parts.append(_cyl(f"leg{i}", d.leg, H - t, rot, c, d.leg_density))
        return tuple(parts)
    if d.kind == "crate":
        wall = H - t
        parts.append(_box("bottom", (L, W, t), rot, o, (0, 0, t / 2), d.density))
        for sy in (1, -1):  # long walls over the full length
            parts.append(_box(f"side_{'+' if sy > 0 else '-'}y", (L, t, wall), rot, o,
                              (0, sy * (W / 2 - t / 2), t + wall / 2), d.density))
        low = wall - d.handle_drop
        for sx in (1, -1):  # short walls between them, lower: the handle holes
            parts.append(_box(f"end_{'+' if sx > 0 else '-'}x", (t, W - 2 * t, low), rot, o,
                              (sx * (L / 2 - t / 2), 0, t + low / 2), d.density))
        return tuple(parts)
    raise ValueError(f"unknown kind {d.kind!r}; one of {KINDS}")


def _rim(part: Part, angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(point, outward radial normal) on the top rim of a vertical cylinder part."""
    a = np.radians(angle_deg)
    radial = np.array([np.cos(a), np.sin(a), 0.0])
    local = np.array([0.0, 0.0, part.size[2] / 2]) + radial * part.size[0] / 2
    rot = part.pose[:3, :3]
    return rot @ local + part.pose[:3, 3], rot @ radial


def grasp(d: SceneDraw, parts: tuple[Part, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(point (3,), outward horizontal normal (3,)) of the human's grasp in the world [m]."""
    part = next(p for p in parts if p.name == d.grasp_part)
    if d.grasp_side == "rim":
        return _rim(part, d.grasp_angle_deg)
    return _edge(part, d.grasp_side, d.grasp_along)


def footprint_extent(parts: tuple[Part, ...], direction: np.ndarray) -> float:
    """max over the footprint of c . direction [m] (the origin is the footprint centre):
    box parts by their corners, vertical cylinders by centre + radius."""
    u = np.asarray(direction, float)
    ext = []
    for p in parts:
        if p.shape == "cylinder":
            ext.append(float(p.center @ u + p.size[0] / 2))
        else:
            ext.append(float((p.mesh()[0] @ u).max()))
    return max(ext)


def cell_world_T_base(parts: tuple[Part, ...], normal: np.ndarray) -> np.ndarray:
    """(4, 4) world_T_base of ``panda_link0``: on the floor along d = -normal (horizontal),
    ``BASE_CLEARANCE`` beyond the footprint's farthest corner along d, x axis at the origin."""
    d = -np.asarray(normal, float) * np.array([1.0, 1.0, 0.0])
    d /= np.linalg.norm(d)
    position = (footprint_extent(parts, d) + BASE_CLEARANCE) * d
    x = -d
    z = np.array([0.0, 0.0, 1.0])
    return transform(np.column_stack([x, np.cross(z, x), z]), position)


def _camera(d: SceneDraw, parts: tuple[Part, ...], normal: np.ndarray) -> np.ndarray:
    """(4, 4) world_T_camera of the draw's view."""
    away = -np.asarray(normal, float) * np.array([1.0, 1.0, 0.0])
    away /= np.linalg.norm(away)
    nominal = d.camera_side * np.cross([0.0, 0.0, 1.0], away)  # perpendicular to the human-robot line
    a = np.radians(d.camera_azimuth_deg)
    direction = yaw(a) @ nominal
    top = max(float(p.mesh()[0][:, 2].max()) for p in parts)
    position = direction * d.camera_distance + np.array([0.0, 0.0, d.camera_height])
    return look_at(position, np.array([0.0, 0.0, d.target_fraction * top]))


def bbox_corners(parts: tuple[Part, ...], yaw_deg: float) -> np.ndarray:
    """(8, 3) world corners of the object's bounding box in its own (yawed) frame [m]."""
    rot = yaw(np.radians(yaw_deg))
    local = np.vstack([p.mesh()[0] for p in parts]) @ rot  # rows: rot.T @ v
    lo, hi = local.min(0), local.max(0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return corners @ rot.T


def view_fits(world_T_camera: np.ndarray, corners: np.ndarray, model: KinectModel = VGA) -> bool:
    """Every (N, 3) world corner at least ``MIN_DEPTH`` ahead and inside the image."""
    cam_T_world = np.linalg.inv(world_T_camera)
    p = corners @ cam_T_world[:3, :3].T + cam_T_world[:3, 3]
    if (p[:, 2] < MIN_DEPTH).any():
        return False
    uv = model.project(p)
    return bool(((uv >= 0) & (uv <= [model.width - 1, model.height - 1])).all())


def grasp_visible(world_T_camera: np.ndarray, point: np.ndarray, normal: np.ndarray,
                  parts: tuple[Part, ...]) -> bool:
    """Whether the camera sees the human's hand at ``point``: the segment from the camera to the
    point 2 cm out along the grasped side's normal and 2 cm up crosses no part (a chair's
    backrest hides its seat's far edge)."""
    eye = world_T_camera[:3, 3]
    hand = np.asarray(point, float) + 0.02 * np.asarray(normal, float) + np.array([0.0, 0.0, 0.02])
    ray = hand - eye
    for part in parts:  # Moller-Trumbore against every triangle of the part at once
        vertices, tris = part.mesh()
        v0, e1, e2 = vertices[tris[:, 0]], *(vertices[tris[:, k]] - vertices[tris[:, 0]] for k in (1, 2))
        h = np.cross(ray, e2)
        det = np.einsum("ij,ij->i", e1, h)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = eye - v0
        u = inv * np.einsum("ij,ij->i", s, h)
        q = np.cross(s, e1)
        v = inv * (q @ ray)
        t = inv * np.einsum("ij,ij->i", e2, q)
        if np.any(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < 1)):
            return False
    return True


def human_side_angle(normal: np.ndarray, world_T_camera: np.ndarray) -> float:
    """[deg] between the grasped side's outward normal and the horizontal direction from the
    footprint centre (the origin) to the camera."""
    to_cam = world_T_camera[:3, 3] * np.array([1.0, 1.0, 0.0])
    n = np.asarray(normal, float) * np.array([1.0, 1.0, 0.0])
    c = to_cam @ n / (np.linalg.norm(to_cam) * np.linalg.norm(n))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def draw(seed: int, noise_persistence: float | None = None) -> SceneDraw:
    """One scene of the population, deterministic from ``seed``.

    Args:
        seed: the integer seed (``np.random.default_rng(seed)``).
        noise_persistence: the noise model (``NOISE_MODELS``); None draws it in [0, 1]. It is drawn
            last either way, so the scene itself does not depend on it.
    Raises:
        RuntimeError: no view fits (never seen: the ranges leave room).
    """
    rng = np.random.default_rng(seed)
    kind = str(KINDS[rng.integers(len(KINDS))])
    obj = _draw_object(kind, rng)
    yaw_deg = float(rng.uniform(0.0, 360.0))  # the full turn (symmetric kinds too: simpler)
    hand = RANGES["hand"]
    elevation = float(rng.uniform(*hand["approach_elevation_deg"]))
    forearm = float(rng.uniform(*hand["forearm_deg"]))
    round_top = kind == "round_table" or (kind == "stool" and obj["style"] == "round")
    view = RANGES["view"]
    redraws = 0
    for _ in range(MAX_SIDES):
        # the human's side (its top edge), then views around it until one fits
        part, side = GRASPS[kind][rng.integers(len(GRASPS[kind]))]
        along = float(rng.uniform(*hand["grasp_along"]))
        angle = float(rng.uniform(0.0, 360.0))
        if round_top:
            side, along = "rim", 0.0
        else:
            angle = 0.0
        base = SceneDraw(seed, kind, **obj, yaw_deg=yaw_deg, grasp_part=part, grasp_side=side,
                         grasp_along=along, grasp_angle_deg=angle, approach_elevation_deg=elevation,
                         forearm_deg=forearm, camera_side=1, camera_azimuth_deg=0.0, camera_distance=0.0,
                         camera_height=0.0, target_fraction=0.0, view_redraws=0, noise_persistence=1.0)
        parts = object_parts(base)
        corners = bbox_corners(parts, yaw_deg)
        point, normal = grasp(base, parts)
        for _ in range(MAX_VIEWS):
            cand = dataclasses.replace(
                base, camera_side=int(rng.choice([-1, 1])),
                camera_azimuth_deg=float(rng.uniform(*view["camera_azimuth_deg"])),
                camera_distance=float(rng.uniform(*view["camera_distance"])),
                camera_height=float(rng.uniform(*view["camera_height"])),
                target_fraction=float(rng.uniform(*view["target_fraction"])), view_redraws=redraws)
            cam = _camera(cand, parts, normal)
            angle_ok = HUMAN_SIDE_DEG[0] <= human_side_angle(normal, cam) <= HUMAN_SIDE_DEG[1]
            if angle_ok and view_fits(cam, corners) and grasp_visible(cam, point, normal, parts):
                p = float(rng.uniform(0.0, 1.0))
                return dataclasses.replace(cand, noise_persistence=p if noise_persistence is None
                                           else float(noise_persistence))
            redraws += 1
    raise RuntimeError(f"seed {seed}: no view of the {kind} fits the image after {redraws} draws")


def build(d: SceneDraw, layout: FrameLayout = POPULATION_LAYOUT) -> Scene:
    """The ``Scene`` of a draw (name ``<kind>_<seed>``), with its cell and the draw itself."""
    parts = object_parts(d)
    point, normal = grasp(d, parts)
    return Scene(d.name, parts, FLOOR, _camera(d, parts, normal), point, normal, d.grasp_part, layout,
                 approach_elevation=d.approach_elevation_deg, forearm_angle=d.forearm_deg,
                 world_T_base=cell_world_T_base(parts, normal), draw=dataclasses.asdict(d))


def cell_base_pose(scene: Scene) -> np.ndarray:
    """(7,) x y z [m] qx qy qz qw of ``panda_link0`` in ``camera_depth_optical_frame``.

    Raises:
        ValueError: the scene has no cell (``world_T_base`` is None).
    """
    if scene.world_T_base is None:
        raise ValueError(f"scene {scene.name!r} has no cell (world_T_base)")
    return scene.base_pose


def cell_params(scene: Scene) -> dict:
    """The ROS 2 parameter file of the scene's cell (``<bag>.params.yaml``): the base pose for
    ``arm_executor``, the world's up in the camera frame for ``cloud_filter``."""
    up = np.linalg.inv(scene.world_T_camera)[:3, :3] @ np.array([0.0, 0.0, 1.0])
    return {"/**/arm_executor": {"ros__parameters": {"base_pose": _round(cell_base_pose(scene))}},
            "/**/cloud_filter": {"ros__parameters": {"plane.up": _round(up)}}}


def cell_params_yaml(scene: Scene) -> str:
    """``cell_params`` as the text of a parameter file, with a header saying what the cell is."""
    base = scene.world_T_base
    yaw_deg = np.degrees(np.arctan2(base[1, 0], base[0, 0]))
    params = cell_params(scene)
    side = (scene.draw or {}).get("grasp_side", "")
    edge = "rim" if side == "rim" else f"{side} top edge".lstrip()
    lines = [f"# cell of the population scene {scene.name}: Panda on the floor at world "
             f"({base[0, 3]:.3f}, {base[1, 3]:.3f}, 0), yaw {yaw_deg:.1f} deg,",
             f"# across the object from the human (who holds the {scene.grasp_part}'s {edge}), "
             f"{BASE_CLEARANCE:.2f} m beyond the footprint's",
             "# farthest corner, facing the footprint centre (the world origin).",
             "# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.",
             "# plane.up: the world's up in camera_depth_optical_frame."]
    for node, section in params.items():
        lines += [f"{node}:", "  ros__parameters:"]
        lines += [f"    {k}: [{', '.join(repr(x) for x in v)}]"
                  for k, v in section["ros__parameters"].items()]
    return "\n".join(lines) + "\n"


def kinect_model(d: SceneDraw, model: KinectModel = VGA) -> KinectModel:
    """``model`` with the draw's ``noise_persistence``."""
    return dataclasses.replace(model, noise_persistence=d.noise_persistence)


def _round(v) -> list[float]:
    return [round(float(x), 6) + 0.0 for x in np.asarray(v).ravel()]  # + 0.0: no -0.0
