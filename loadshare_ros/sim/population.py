"""A seeded random population of plausible load-sharing scenes (numpy only, no ROS).

``draw(seed)`` draws one ``SceneDraw`` from ``np.random.default_rng(seed)``: a kind (box, table,
round_table, bench, stool, chair, crate, uniformly) with its dimensions and densities over the
ranges of ``RANGES``, a yaw over the full turn, the human's grasp on a top edge of the grasped part
(``GRASPS``) at [-0.6, 0.6] of the edge's half length (a round top: a rim point), the hand's
approach elevation and forearm angle, the camera and the noise model. A view is redrawn (same
rng) until it fits the image and shows the human's hand (``sim.views``), so the grasped side's
normal is always 60-120 deg from the direction to the camera (rule: 30-120). ``build(draw)`` turns
it into a ``Scene`` of the object's parts (``sim.objects``) with its cell (``sim.cell``): the
robot (``panda_link0``) on the floor across the object from the human.

World frame: z up, floor z = 0, the object's footprint centre at the origin.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from loadshare_ros.sim.camera import KinectModel
from loadshare_ros.sim.cell import cell_world_T_base
from loadshare_ros.sim.objects import KINDS, grasp, object_parts
from loadshare_ros.sim.scenes import FLOOR, FrameLayout, Scene
from loadshare_ros.sim.views import VGA, bbox_corners, camera_pose, grasp_visible, human_side_angle, view_fits

POPULATION_LAYOUT = FrameLayout(alone=30, approach=6, hold=12)
NOISE_MODELS = {"static": 1.0, "independent": 0.0}  # KinectModel.noise_persistence
MAX_VIEWS = 200  # view redraws per grasp side before the side is redrawn
MAX_SIDES = 20

WOOD = (500.0, 800.0)  # [kg/m^3]
# [m] unless named otherwise; every range is uniform. (lo, hi) per field of SceneDraw.
RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "box": {
        "length": (0.25, 0.60),
        "width": (0.15, 0.30),
        "height": (0.15, 0.35),
        "mass": (1.0, 8.0),  # [kg], at most BOX_MAX_DENSITY x volume
        "density": (1.0 / (0.60 * 0.30 * 0.35), 400.0),
    },
    "table": {
        "length": (0.60, 1.20),
        "width": (0.40, 0.80),
        "height": (0.40, 0.75),
        "thickness": (0.018, 0.030),
        "leg": (0.035, 0.060),
        "leg_inset": (0.0, 0.06),
        "density": WOOD,
        "leg_density": WOOD,
    },
    "round_table": {
        "length": (0.50, 0.90),
        "height": (0.45, 0.75),
        "thickness": (0.018, 0.030),
        "leg_pedestal": (0.06, 0.10),  # column diameter
        "foot_fraction": (0.5, 0.7),  # foot disk diameter / top diameter
        "foot_thickness": (0.02, 0.04),
        "leg_legs": (0.035, 0.05),
        "leg_inset": (0.02, 0.08),
        "leg_count": (3, 4),
        "density": WOOD,
        "leg_density": WOOD,
    },
    "bench": {
        "length": (1.00, 1.50),
        "width": (0.25, 0.40),
        "height": (0.40, 0.50),
        "thickness": (0.025, 0.040),
        "leg_slabs": (0.025, 0.040),  # slab thickness along the bench
        "leg_legs": (0.04, 0.06),
        "leg_inset": (0.05, 0.15),  # from the ends
        "density": WOOD,
        "leg_density": WOOD,
    },
    "stool": {
        "length": (0.30, 0.40),  # square side or diameter
        "height": (0.40, 0.65),
        "thickness": (0.025, 0.040),
        "leg": (0.03, 0.045),
        "leg_inset": (0.01, 0.04),
        "leg_count": (3, 4),
        "density": WOOD,
        "leg_density": WOOD,
    },
    "chair": {
        "length": (0.38, 0.48),
        "width": (0.38, 0.48),  # seat width (x), depth (y)
        "height": (0.42, 0.48),  # seat height
        "thickness": (0.02, 0.04),
        "back_height": (0.30, 0.45),
        "back_thickness": (0.02, 0.03),
        "leg": (0.03, 0.045),
        "density": WOOD,
        "leg_density": WOOD,
    },
    "crate": {
        "length": (0.35, 0.60),
        "width": (0.25, 0.40),  # width <= length
        "height": (0.20, 0.35),
        "thickness": (0.012, 0.018),  # walls and bottom
        "handle_drop": (0.03, 0.05),  # the short (+-x) walls are this much lower: handle holes
        "density": (300.0, 500.0),
    },  # light wood (poplar, pine)
    "view": {
        "camera_distance": (1.0, 2.5),
        "camera_height": (1.1, 1.6),
        "camera_azimuth_deg": (-30.0, 30.0),
        "target_fraction": (0.6, 0.9),
    },
    "hand": {"approach_elevation_deg": (35.0, 70.0), "forearm_deg": (25.0, 50.0), "grasp_along": (-0.6, 0.6)},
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


_OBJECT_FIELDS = (
    "style",
    "length",
    "width",
    "height",
    "thickness",
    "leg",
    "leg_count",
    "leg_inset",
    "foot_diameter",
    "foot_thickness",
    "back_height",
    "back_thickness",
    "handle_drop",
    "density",
    "leg_density",
)


def _draw_object(kind: str, rng: np.random.Generator) -> dict:
    """The object fields of a ``SceneDraw`` (``_OBJECT_FIELDS``) for ``kind``."""
    r = RANGES[kind]
    f: dict[str, Any] = dict.fromkeys(_OBJECT_FIELDS, 0.0) | {"style": "", "leg_count": 0}

    def u(key: str) -> float:
        return float(rng.uniform(*r[key]))

    if kind == "box":
        f |= {k: u(k) for k in ("length", "width", "height")}
        volume = f["length"] * f["width"] * f["height"]
        mass = rng.uniform(r["mass"][0], min(r["mass"][1], BOX_MAX_DENSITY * volume))  # >= 2.25 kg cap
        f["density"] = float(mass / volume)
    elif kind == "table":
        f |= {
            k: u(k)
            for k in ("length", "width", "height", "thickness", "leg", "leg_inset", "density", "leg_density")
        }
        f["leg_count"] = 4
    elif kind == "round_table":
        f |= {k: u(k) for k in ("length", "height", "thickness", "density", "leg_density")}
        f["width"] = f["length"]
        f["style"] = str(rng.choice(["pedestal", "legs"]))
        if f["style"] == "pedestal":
            f |= {
                "leg": u("leg_pedestal"),
                "leg_count": 1,
                "foot_diameter": u("foot_fraction") * f["length"],
                "foot_thickness": u("foot_thickness"),
            }
        else:
            f |= {"leg": u("leg_legs"), "leg_inset": u("leg_inset"), "leg_count": int(rng.integers(3, 5))}
    elif kind == "bench":
        f |= {
            k: u(k) for k in ("length", "width", "height", "thickness", "leg_inset", "density", "leg_density")
        }
        f["style"] = str(rng.choice(["slabs", "legs"]))
        f |= {"leg": u(f"leg_{f['style']}"), "leg_count": 2 if f["style"] == "slabs" else 4}
    elif kind == "stool":
        f |= {
            k: u(k) for k in ("length", "height", "thickness", "leg", "leg_inset", "density", "leg_density")
        }
        f["width"] = f["length"]
        f["style"] = str(rng.choice(["square", "round"]))
        f["leg_count"] = 4 if f["style"] == "square" else int(rng.integers(3, 5))
    elif kind == "chair":
        f |= {
            k: u(k)
            for k in (
                "length",
                "width",
                "height",
                "thickness",
                "back_height",
                "back_thickness",
                "leg",
                "density",
                "leg_density",
            )
        }
        f["leg_count"] = 4
    elif kind == "crate":
        f |= {k: u(k) for k in ("length", "height", "thickness", "handle_drop", "density")}
        f["width"] = float(rng.uniform(r["width"][0], min(r["width"][1], f["length"])))
    else:
        raise ValueError(f"unknown kind {kind!r}; one of {KINDS}")
    return f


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
        base = SceneDraw(
            seed,
            kind,
            **obj,
            yaw_deg=yaw_deg,
            grasp_part=part,
            grasp_side=side,
            grasp_along=along,
            grasp_angle_deg=angle,
            approach_elevation_deg=elevation,
            forearm_deg=forearm,
            camera_side=1,
            camera_azimuth_deg=0.0,
            camera_distance=0.0,
            camera_height=0.0,
            target_fraction=0.0,
            view_redraws=0,
            noise_persistence=1.0,
        )
        parts = object_parts(base)
        corners = bbox_corners(parts, yaw_deg)
        point, normal = grasp(base, parts)
        for _ in range(MAX_VIEWS):
            cand = dataclasses.replace(
                base,
                camera_side=int(rng.choice([-1, 1])),
                camera_azimuth_deg=float(rng.uniform(*view["camera_azimuth_deg"])),
                camera_distance=float(rng.uniform(*view["camera_distance"])),
                camera_height=float(rng.uniform(*view["camera_height"])),
                target_fraction=float(rng.uniform(*view["target_fraction"])),
                view_redraws=redraws,
            )
            cam = camera_pose(cand, parts, normal)
            angle_ok = HUMAN_SIDE_DEG[0] <= human_side_angle(normal, cam) <= HUMAN_SIDE_DEG[1]
            if angle_ok and view_fits(cam, corners) and grasp_visible(cam, point, normal, parts):
                p = float(rng.uniform(0.0, 1.0))
                return dataclasses.replace(
                    cand, noise_persistence=p if noise_persistence is None else float(noise_persistence)
                )
            redraws += 1
    raise RuntimeError(f"seed {seed}: no view of the {kind} fits the image after {redraws} draws")


def build(d: SceneDraw, layout: FrameLayout = POPULATION_LAYOUT) -> Scene:
    """The ``Scene`` of a draw (name ``<kind>_<seed>``), with its cell and the draw itself."""
    parts = object_parts(d)
    point, normal = grasp(d, parts)
    return Scene(
        d.name,
        parts,
        FLOOR,
        camera_pose(d, parts, normal),
        point,
        normal,
        d.grasp_part,
        layout,
        approach_elevation=d.approach_elevation_deg,
        forearm_angle=d.forearm_deg,
        world_T_base=cell_world_T_base(parts, normal),
        draw=dataclasses.asdict(d),
    )


def kinect_model(d: SceneDraw, model: KinectModel = VGA) -> KinectModel:
    """``model`` with the draw's ``noise_persistence``."""
    return dataclasses.replace(model, noise_persistence=d.noise_persistence)
