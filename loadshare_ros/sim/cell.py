"""The cell of a population scene (``sim.population``): the robot's base across the object from
the human, and the ROS 2 parameter file that tells the nodes where the base and the world's up are.

With n the human side's outward horizontal normal and d = -n, the base (``panda_link0``) stands on
the floor at (e + ``BASE_CLEARANCE``) d, where e is the footprint's farthest extent along d (max
over its corners of c . d), its x axis pointing at the origin (the footprint centre).
"""

from __future__ import annotations

import numpy as np

from loadshare_ros.core.frames import transform
from loadshare_ros.sim.scenes import Part, Scene

BASE_CLEARANCE = 0.30  # [m] from the footprint's farthest corner along d to the robot's base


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


def cell_base_pose(scene: Scene) -> np.ndarray:
    """(7,) x y z [m] qx qy qz qw of ``panda_link0`` in ``camera_depth_optical_frame``.

    Raises:
        ValueError: the scene has no cell (``world_T_base`` is None).
    """
    pose = scene.base_pose  # None without world_T_base
    if pose is None:
        raise ValueError(f"scene {scene.name!r} has no cell (world_T_base)")
    return pose


def cell_params(scene: Scene) -> dict:
    """The ROS 2 parameter file of the scene's cell (``<bag>.params.yaml``): the base pose for
    ``arm_executor``, the world's up in the camera frame for ``cloud_filter``."""
    up = np.linalg.inv(scene.world_T_camera)[:3, :3] @ np.array([0.0, 0.0, 1.0])
    return {
        "/**/arm_executor": {"ros__parameters": {"base_pose": _round(cell_base_pose(scene))}},
        "/**/cloud_filter": {"ros__parameters": {"plane.up": _round(up)}},
    }


def cell_params_yaml(scene: Scene) -> str:
    """``cell_params`` as the text of a parameter file, with a header saying what the cell is."""
    base = _world_T_base(scene)
    yaw_deg = np.degrees(np.arctan2(base[1, 0], base[0, 0]))
    params = cell_params(scene)
    side = (scene.draw or {}).get("grasp_side", "")
    edge = "rim" if side == "rim" else f"{side} top edge".lstrip()
    lines = [
        f"# cell of the population scene {scene.name}: Panda on the floor at world "
        f"({base[0, 3]:.3f}, {base[1, 3]:.3f}, 0), yaw {yaw_deg:.1f} deg,",
        f"# across the object from the human (who holds the {scene.grasp_part}'s {edge}), "
        f"{BASE_CLEARANCE:.2f} m beyond the footprint's",
        "# farthest corner, facing the footprint centre (the world origin).",
        "# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.",
        "# plane.up: the world's up in camera_depth_optical_frame.",
    ]
    for node, section in params.items():
        lines += [f"{node}:", "  ros__parameters:"]
        lines += [
            f"    {k}: [{', '.join(repr(x) for x in v)}]" for k, v in section["ros__parameters"].items()
        ]
    return "\n".join(lines) + "\n"


def _world_T_base(scene: Scene) -> np.ndarray:
    if scene.world_T_base is None:
        raise ValueError(f"scene {scene.name!r} has no cell (world_T_base)")
    return scene.world_T_base


def _round(v) -> list[float]:
    return [round(float(x), 6) + 0.0 for x in np.asarray(v).ravel()]  # + 0.0: no -0.0
