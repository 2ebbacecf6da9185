"""The object of a population scene (``sim.population``): its parts from a ``SceneDraw``, and
the point on a top edge (or a round top's rim) where the human holds it.

World frame: z up, floor z = 0, the object's footprint centre at the origin, the object turned
by the draw's yaw about z.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from loadshare_ros.core.frames import transform
from loadshare_ros.sim.scenes import Part, _box, _edge, yaw

if TYPE_CHECKING:  # population imports this module
    from loadshare_ros.sim.population import SceneDraw

KINDS = ("box", "table", "round_table", "bench", "stool", "chair", "crate")


def _cyl(
    name: str, diameter: float, length: float, rotation: np.ndarray, center_local, density: float
) -> Part:
    """A vertical cylinder part centred at ``center_local`` in the object frame (origin at 0)."""
    return Part(
        name,
        "cylinder",
        (float(diameter), float(diameter), float(length)),
        transform(rotation, rotation @ np.asarray(center_local, float)),
        density,
    )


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
                slab = (sx * (L / 2 - d.leg_inset - d.leg / 2), 0, leg_len / 2)
                parts.append(_box(f"slab{i}", (d.leg, W - 0.02, leg_len), rot, o, slab, d.leg_density))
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
            parts.append(
                _cyl("column", d.leg, column, rot, (0, 0, d.foot_thickness + column / 2), d.leg_density)
            )
            parts.append(
                _cyl(
                    "foot",
                    d.foot_diameter,
                    d.foot_thickness,
                    rot,
                    (0, 0, d.foot_thickness / 2),
                    d.leg_density,
                )
            )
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
            parts.append(
                _box(
                    f"side_{'+' if sy > 0 else '-'}y",
                    (L, t, wall),
                    rot,
                    o,
                    (0, sy * (W / 2 - t / 2), t + wall / 2),
                    d.density,
                )
            )
        low = wall - d.handle_drop
        for sx in (1, -1):  # short walls between them, lower: the handle holes
            parts.append(
                _box(
                    f"end_{'+' if sx > 0 else '-'}x",
                    (t, W - 2 * t, low),
                    rot,
                    o,
                    (sx * (L / 2 - t / 2), 0, t + low / 2),
                    d.density,
                )
            )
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
