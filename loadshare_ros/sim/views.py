"""The camera's view of a population scene (``sim.population``) and the checks a view must pass.

The camera looks across the human-robot line from the side: its horizontal direction from the
object is perpendicular to d (the direction from the human's side to the robot, the side drawn)
turned by up to +-30 deg, 1.0-2.5 m away, 1.1-1.6 m high, looking at the footprint centre at
60-90 % of the object's height. A view fits when the object's bounding box lies in the VGA image
and no corner is nearer than ``MIN_DEPTH`` (``view_fits``), and the camera sees the human's hand
and the edge it holds (``grasp_visible``: no part, e.g. a chair's backrest, hides them).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from loadshare_ros.sim.camera import KinectModel
from loadshare_ros.sim.scenes import Part, look_at, yaw

if TYPE_CHECKING:  # population imports this module
    from loadshare_ros.sim.population import SceneDraw

VGA = KinectModel()  # fx = fy = 525, 640 x 480: the image every view must fit in
MIN_DEPTH = 0.6  # [m] nearest allowed bounding-box corner (the Kinect sees from 0.5 m)
# Where the held edge must be seen: on the held face this far in from the edge (a voxel of the
# chain's default grid, the least it resolves), this far above it (clear of the face itself).
EDGE_INSIDE = 0.01
EDGE_ABOVE = 0.003


def camera_pose(d: SceneDraw, parts: tuple[Part, ...], normal: np.ndarray) -> np.ndarray:
    """(4, 4) world_T_camera of the draw's view, the human's side having the outward normal
    ``normal``."""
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


def grasp_visible(
    world_T_camera: np.ndarray, point: np.ndarray, normal: np.ndarray, parts: tuple[Part, ...]
) -> bool:
    """Whether the camera sees the human's hand at ``point`` and the edge it holds: the segments
    from the camera to the point 2 cm out along the grasped side's normal and 2 cm up (the hand),
    and to the held face ``EDGE_INSIDE`` in from the edge (the human holds an edge the camera can
    see), cross no part. A chair's backrest hides its seat's far edge; seen from behind and above
    the backrest, the seat's side edges too, while the hand beside them shows."""
    point, normal = np.asarray(point, float), np.asarray(normal, float)
    up = np.array([0.0, 0.0, 1.0])
    hand = point + 0.02 * normal + 0.02 * up
    edge = point - EDGE_INSIDE * normal + EDGE_ABOVE * up
    return all(_unobstructed(world_T_camera[:3, 3], target, parts) for target in (hand, edge))


def _unobstructed(eye: np.ndarray, target: np.ndarray, parts: tuple[Part, ...]) -> bool:
    """Whether the segment from ``eye`` to ``target`` crosses no triangle of the parts."""
    ray = target - eye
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
