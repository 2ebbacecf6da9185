"""A scene's frame sequence, its ground truth, and its recording as a rosbag2.

The ground truth is a JSON file beside the bag (``<bag>.ground_truth.json``), never a topic the
nodes could read; its schema is ``GROUND_TRUTH_SCHEMA`` (documented in bags/README.md).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from loadshare_ros.core.bag_writer import BagWriter, stamps_ns
from loadshare_ros.core.frames import matrix_to_quat
from loadshare_ros.core.pointcloud import openni_buffer
from loadshare_ros.core.rosbag import CLOUD_FRAME, CLOUD_TOPIC, POINTCLOUD2, cloud_message
from loadshare_ros.sim.camera import DepthFrame, KinectModel, Raycast, cast, expose
from loadshare_ros.sim.scenes import FrameLayout, Part, Scene, graspable

GROUND_TRUTH_SCHEMA = "loadshare_ros/scene_ground_truth/1"
RATE_HZ = 30.0
START_NS = 1_700_000_000_000_000_000  # fixed first stamp: the same seed gives the same bytes


def simulate(
    scene: Scene, model: KinectModel, seed: int, frames: range | None = None
) -> Iterator[DepthFrame]:
    """The depth frames of ``scene`` (all of them by default), reproducible from ``seed``.

    Mesh index in ``DepthFrame.part_ids``: 0 the floor, 1..len(scene.parts) the object's parts
    in order, then the hand's parts (palm, fingers, forearm).
    """
    static = np.random.default_rng(seed).standard_normal((model.height, model.width))
    fixed = [scene.floor.mesh(), *(p.mesh() for p in scene.parts)]
    casts: dict[float | None, Raycast] = {}  # by hand distance: the geometry of every still frame
    for k in frames if frames is not None else range(scene.layout.count):
        hand = scene.layout.hand_distance(k)
        if hand not in casts:
            casts[hand] = cast(model, fixed + [p.mesh() for p in scene.hand(k)], scene.world_T_camera)
        yield expose(model, casts[hand], static, np.random.default_rng([seed, k]))


def ground_truth(
    scene: Scene, model: KinectModel, seed: int, start_ns: int = START_NS, rate_hz: float = RATE_HZ
) -> dict:
    """The ground truth of a recording, in the camera frame unless a key says ``world``."""
    cam_T_world = np.linalg.inv(scene.world_T_camera)

    def cam(p: np.ndarray) -> list[float]:
        return _round(cam_T_world[:3, :3] @ p + cam_T_world[:3, 3])

    def cam_dir(v: np.ndarray) -> list[float]:
        return _round(cam_T_world[:3, :3] @ v)

    def part(p: Part) -> dict:
        rot = cam_T_world[:3, :3] @ p.pose[:3, :3]
        return {
            "name": p.name,
            "shape": p.shape,
            "size": list(p.size),
            "density": p.density,
            "volume": round(p.volume, 9),
            "mass": round(p.mass, 6),
            "center": cam(p.center),
            "quaternion": _round(matrix_to_quat(rot)),
            "center_world": _round(p.center),
        }

    cog = scene.cog
    foot = np.array([cog[0], cog[1], 0.0])
    up = cam_T_world[:3, :3] @ np.array([0.0, 0.0, 1.0])
    lay = scene.layout
    truth = {
        "schema": GROUND_TRUTH_SCHEMA,
        "scene": scene.name,
        "seed": seed,
        "frame_id": CLOUD_FRAME,
        "topic": CLOUD_TOPIC,
        "units": {"length": "m", "mass": "kg", "force": "N", "time": "ns"},
        "frames": _frames(lay, rate_hz, start_ns),
        "camera": {
            **{k: v for k, v in dataclasses.asdict(model).items()},
            "position_world": _round(scene.world_T_camera[:3, 3]),
            "quaternion_world": _round(matrix_to_quat(scene.world_T_camera[:3, :3])),
            "world_T_camera": [_round(r) for r in scene.world_T_camera],
        },
        "support_plane": {
            "normal": cam_dir(np.array([0.0, 0.0, 1.0])),
            "offset": round(float(-up @ cam(np.zeros(3))), 6),
            "point": cam(foot),
        },
        "object": {
            "mass": round(scene.mass, 6),
            "weight": round(scene.mass * 9.81, 6),
            "cog": cam(cog),
            "cog_world": _round(cog),
            "parts": [part(p) for p in scene.parts],
        },
        "human_grasp": {
            "point": cam(scene.grasp_point),
            "point_world": _round(scene.grasp_point),
            "face_normal": cam_dir(scene.grasp_normal),
            "part": scene.grasp_part,
            "hand_parts": [part(p) for p in scene.hand(lay.touch)],
        },
        "graspable": graspable(scene.parts),
    }
    if scene.draw is not None:  # a population scene: what it was drawn from, and its cell
        truth["population"] = dict(scene.draw)
        if scene.world_T_base is not None:
            truth["population"]["cell"] = {
                "base_pose": _round(scene.base_pose),
                "world_T_base": [_round(r) for r in scene.world_T_base],
            }
    return truth


def _frames(lay: FrameLayout, rate_hz: float, start_ns: int) -> dict:
    """The ground truth's frame ranges (inclusive): the object alone, the approach, the touch,
    the hold."""
    first = int(stamps_ns(lay.count, rate_hz, start_ns)[0])
    return {
        "count": lay.count,
        "rate_hz": rate_hz,
        "first_stamp_ns": first,
        "alone": [0, lay.alone - 1],
        "approach": [lay.alone, lay.touch - 1],
        "touch": lay.touch,
        "hold": [lay.touch, lay.count - 1],
    }


def _round(v) -> list[float]:
    return [round(float(x), 6) for x in np.asarray(v).ravel()]


def ground_truth_path(bag: str | Path) -> Path:
    """Where the ground truth of ``bag`` lives: ``<bag>.ground_truth.json`` beside it."""
    bag = Path(bag)
    return bag.with_name(bag.name + ".ground_truth.json")


KINECT = KinectModel()


def write_scene_bag(
    path: str | Path,
    scene: Scene,
    model: KinectModel = KINECT,
    seed: int = 0,
    storage: str = "mcap",
    compress: bool = True,
    rate_hz: float = RATE_HZ,
    start_ns: int = START_NS,
) -> dict:
    """Record ``scene`` as a rosbag2 at ``path`` with its ground truth beside it.

    Returns:
        The ground truth (also written to ``ground_truth_path(path)``).
    Raises:
        BagError: ``path`` exists already.
    """
    truth = ground_truth(scene, model, seed, start_ns, rate_hz)
    stamps = stamps_ns(scene.layout.count, rate_hz, start_ns)
    with BagWriter(path, storage, compress) as bag:
        bag.add_topic(CLOUD_TOPIC, POINTCLOUD2)
        bag.set_custom_data("loadshare_ros.scene", scene.name)
        bag.set_custom_data("loadshare_ros.seed", str(seed))
        bag.set_custom_data("loadshare_ros.ground_truth", ground_truth_path(path).name)
        for stamp, frame in zip(stamps, simulate(scene, model, seed)):
            data = cloud_message(openni_buffer(frame.xyz), int(stamp))
            bag.write(CLOUD_TOPIC, int(stamp), data)
    ground_truth_path(path).write_text(json.dumps(truth, indent=1) + "\n")
    return truth
