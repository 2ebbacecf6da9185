"""Fuzzing the five nodes at rate: malformed messages of every kind (``loadshare_ros.sim.fuzz``)
into every input of every node, interleaved with valid ones that must be answered, and random
parameter changes, valid and invalid, at run time.

Each node runs in its own process and namespace (``/fuzz_<node>``, its ``/tf_static`` too), with
config/loadshare.yaml and the recording's cell parameters, all five at once. Per node, in turn:

1. a burst of ``--burst`` malformed messages at ``--rate`` Hz, every input and kind in turn
   (a shuffled round of all pairs, again and again), with ``--params`` random set_parameters
   calls among them: a drawn kind of change (a valid value, out of range, NaN, wrong type...)
   whose outcome is predicted from the config dataclass (and rclpy's own type and range checks);
   the node must accept exactly the predicted ones and reject the others with a reason;
2. the changed parameters set back (one atomic call, which must be accepted), then a pause until
   the node has published no diagnostic for ``QUIET`` s;
3. a probe: valid inputs made from the recording by the offline chain (cloud_filter: a camera
   frame; the detector: a looped replay of 13 target clouds; the planners and the executor: their
   inputs for the latched object), which must be answered within ``ANSWER_TIMEOUT`` with the
   output the core computes for them (same stamp, same values).

Counted as failures: a node process that exits (crash), a probe not answered within
``ANSWER_TIMEOUT`` (hang) or answered wrongly, an ERROR diagnostic reporting a bug (an exception
the node's callback guard caught), an output with a non-finite value, a point beyond ``FAR`` or a
non-unit quaternion, a parameter outcome other than predicted, and a VmRSS growth of
``RSS_LIMIT`` or more over the second half of the run. The first half is the warm-up: every
input's queue is first filled with its largest malformed message (Fast DDS keeps a buffer per
queue slot, grown to the largest sample it held), and the allocators reach their high-water
marks (a ranking of thousands of candidates, a rebuilt arm model); a leak goes on growing. The
camera and target_cloud subscriptions are made reliable with a queue (the replay's QoS
overrides), so that no probe is lost in transport.

    python bench/bench_fuzz.py [--messages 2000] [--rate 30] [--burst 40] [--params 2]
                               [--seed 0] [--nodes cloud_filter ...] [--quick]
"""

from __future__ import annotations

import argparse
import collections
import copy
import dataclasses
import importlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config" / "fastdds_shm.xml"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", "62")

import rclpy  # noqa: E402
from bench_graph import rss_kb  # noqa: E402 (after this benchmark's DDS env)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, WrenchStamped  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from loadshare_ros.core.frames import frame_from_z, matrix_to_quat, quat_to_matrix  # noqa: E402
from loadshare_ros.core.grasps import plan_grasps  # noqa: E402
from loadshare_ros.core.human_grasp import DetectorState, step  # noqa: E402
from loadshare_ros.core.loadshare import rank_about  # noqa: E402
from loadshare_ros.core.params import param_specs  # noqa: E402
from loadshare_ros.core.pointcloud import Field, cloud_view, table_buffer, xyz_buffer, xyz_view  # noqa: E402
from loadshare_ros.core.rosbag import BagReader, decode  # noqa: E402
from loadshare_ros.core.target import extract_target  # noqa: E402
from loadshare_ros.graph import cell_params  # noqa: E402
from loadshare_ros.node_table import CAMERA_TOPIC, CANDIDATE_FIELDS, NODES, RANKING_FIELDS, prefix  # noqa: E402
from loadshare_ros.nodes.conversions import cloud_to_array, cloud_to_xyz, stamp_ns  # noqa: E402
from loadshare_ros.processes import child_env, stop_stuck  # noqa: E402
from loadshare_ros.sim import fuzz  # noqa: E402
from loadshare_ros.sim.offline import load_configs  # noqa: E402

BAG = ROOT / "bags" / "box"
PARAMS = ROOT / "config" / "loadshare.yaml"
CLOCK_START = 1_700_000_100 * 10**9  # [ns] the stamps of the valid messages start here
MAX_STAMP = (2**31 - 1) * 10**9 + 999_999_999  # the largest builtin_interfaces/Time
QUEUE = 8  # the reliable camera and target_cloud queues (graph.REPLAY_DEPTH)
QUIET = 0.3  # [s] without a diagnostic: the node has worked off its queue
# [s] a node busier than this is hung (a planner given thousands of candidates works for
# seconds per replan: the answer times are in the report)
QUIET_TIMEOUT = 60.0
ANSWER_TIMEOUT = 60.0
START_TIMEOUT = 60.0  # [s] for the nodes to start and match
RSS_LIMIT = 0.05  # growth


def qos(depth: int, reliable: bool = True, latched: bool = True) -> QoSProfile:
    return QoSProfile(
        depth=depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


LATCHED, PER_FRAME, PLANE = qos(1), qos(30), qos(16)
SENSOR_RELIABLE = qos(QUEUE, latched=False)
SENSOR = qos(2, reliable=False, latched=False)
TF_STATIC = qos(100)


def msg_class(msgtype: str) -> type:
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


# ---- the valid messages and what the core answers to them --------------------------------------


def _xyz(msg) -> np.ndarray:
    fields = [Field(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    return xyz_view(
        cloud_view(fields, msg.point_step, msg.row_step, msg.height, msg.width, msg.is_bigendian, msg.data)
    )


def plane_pose(target) -> tuple[np.ndarray, np.ndarray]:
    """support_plane's pose as cloud_filter publishes it."""
    return target.foot, matrix_to_quat(frame_from_z(target.plane[:3], x_hint=(1.0, 0.0, 0.0)))


def plane_of(pose: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(point, normal) of a support_plane pose, as the nodes read it."""
    return np.asarray(pose[0], float), quat_to_matrix(np.asarray(pose[1], float))[:, 2]


@dataclasses.dataclass
class Scenario:
    """The valid inputs of every node, from one recording, and the core's answers to them."""

    frame: str
    configs: object
    params_files: list[Path]
    camera: list  # VGA camera clouds (rosbags messages)
    camera_targets: list[int]  # target points cloud_filter finds in each
    episode: list[tuple[np.ndarray, tuple]]  # the detector's replay: (target points, plane pose)
    latch: int  # the episode frame the detector latches on
    first_grasp: int  # the episode frame it first reports the grasp on
    cog: np.ndarray
    grasp: np.ndarray
    object_points: np.ndarray
    plane: tuple[np.ndarray, np.ndarray]  # the latching frame's support_plane pose
    cand_pos: np.ndarray
    cand_quat: np.ndarray
    opening: np.ndarray
    ranking: object
    axes: np.ndarray
    ranking_table: np.ndarray  # qp_postplanner's ranking rows
    home: tuple
    selected: np.ndarray  # (4, 4) the pose arm_executor selects

    @classmethod
    def load(cls, bag: Path = BAG) -> Scenario:
        truth = json.loads(bag.with_name(bag.name + ".ground_truth.json").read_text())
        params_files = [PARAMS, *cell_params(bag)]
        configs = load_configs(*params_files)
        camera = [decode(data, fuzz.POINTCLOUD2) for _, _, data in BagReader(bag).messages([CAMERA_TOPIC])]
        targets = [extract_target(_xyz(m), configs.cloud_filter) for m in camera]
        alone, touch = truth["frames"]["alone"], truth["frames"]["touch"]
        picked = [*range(alone[0], alone[0] + configs.detector.reference_frames), touch, touch + 1, touch + 2]
        episode = [(targets[k].points.astype(np.float32), plane_pose(targets[k])) for k in picked]
        state, latch, first_grasp, grasp = DetectorState(), None, None, None
        for i, (points, pose) in enumerate(episode):
            state, update = step(state, points, plane_of(pose), configs.detector)
            if update.latched:
                latch = i
            if update.grasp is not None and first_grasp is None:
                first_grasp, grasp = i, update.grasp
        if latch is None or first_grasp is None:
            raise RuntimeError(f"{bag}: the detector neither latches nor reports a grasp on frames {picked}")
        ref = state.reference
        plane = episode[latch][1]
        plan = plan_grasps(ref.cloud.reshape(-1, 3), plane_of(plane), configs.preplanner, grasp)
        if not len(plan):
            raise RuntimeError(f"{bag}: no grasp candidates")
        axes = quat_to_matrix(np.asarray(plane[1], float))
        ranking = rank_about(configs.postplanner, ref.cog, axes, grasp, plan.positions)
        order = ranking.order
        wrenches = ranking.wrenches[order] @ np.kron(np.eye(2), axes.T)
        table = np.column_stack(
            [
                plan.positions[order],
                plan.quats[order],
                ranking.costs[order],
                ranking.robot_share[order],
                ranking.internal_force[order],
                plan.opening[order],
                wrenches[:, -1],
                order,
            ]
        )
        from loadshare_ros.core.arm import ArmModel, grasp_transforms, scene_of

        home = tuple(configs.arm.home)
        arm_plan, _ = ArmModel(configs.arm).select(
            grasp_transforms(plan.positions[order], plan.quats[order]),
            scene_of(plane[0], axes, ref.cloud.reshape(-1, 3)),
            start=np.array(home),
        )
        if arm_plan is None:
            raise RuntimeError(f"{bag}: the arm reaches no ranked grasp")
        return cls(
            truth["frame_id"],
            configs,
            params_files,
            [camera[k] for k in (0, 10, 20)],
            [len(targets[k].points) for k in (0, 10, 20)],
            episode,
            latch,
            first_grasp,
            ref.cog,
            grasp,
            ref.cloud.reshape(-1, 3),
            plane,
            plan.positions,
            plan.quats,
            plan.opening,
            ranking,
            axes,
            table,
            home,
            arm_plan.pose,
        )


# ---- outputs: the answers and the checks every output passes -----------------------------------

FAR = 1e6  # [m] an output point this far is input garbage passed through


def finite(values, bound: float | None = FAR) -> bool:
    values = np.asarray(values, dtype=float)
    return bool(np.all(np.isfinite(values)) and (bound is None or np.all(np.abs(values) < bound)))


def unit(quat) -> bool:
    return finite(quat) and abs(float(np.linalg.norm(quat)) - 1.0) < 1e-6


def pose_values(p) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.array([p.position.x, p.position.y, p.position.z]),
        np.array([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]),
    )


def vec(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def check_cloud(msg: PointCloud2) -> str | None:
    pts = cloud_to_xyz(msg).reshape(-1, 3)
    return None if finite(pts) else f"{len(pts)} points, not all finite and within {FAR:g} m"


def check_pose(msg: PoseStamped) -> str | None:
    position, quat = pose_values(msg.pose)
    return None if finite(position) and unit(quat) else f"pose {position} {quat}"


def check_point(msg: PointStamped) -> str | None:
    return None if finite(vec(msg.point)) else f"point {vec(msg.point)}"


def check_poses(msg: PoseArray) -> str | None:
    bad = [i for i, p in enumerate(msg.poses) if not (finite(pose_values(p)[0]) and unit(pose_values(p)[1]))]
    return f"poses {bad[:5]} of {len(msg.poses)} not finite unit poses" if bad else None


def check_wrench(msg: WrenchStamped) -> str | None:
    w = np.r_[vec(msg.wrench.force), vec(msg.wrench.torque)]
    return None if finite(w, None) else f"wrench {w}"


def check_table(columns: tuple[str, ...], may_be_nan: tuple[str, ...] = ()) -> Callable:
    def check(msg: PointCloud2) -> str | None:
        rows = cloud_to_array(msg, columns).reshape(-1)
        bad = [c for c in columns if c not in may_be_nan and not finite(rows[c], FAR if c in "xyz" else None)]
        return f"columns {bad} not finite" if bad else None

    return check


def check_trajectory(msg: JointTrajectory) -> str | None:
    q = np.array([p.positions for p in msg.points], dtype=float)
    return None if len(q) and finite(q) else f"{len(q)} points, not all finite"


# (output topic, type, QoS, check) of every node
OUTPUTS: dict[str, list[tuple[str, type, QoSProfile, Callable]]] = {
    "cloud_filter": [
        ("target_cloud", PointCloud2, SENSOR_RELIABLE, check_cloud),
        ("support_plane", PoseStamped, LATCHED, check_pose),
    ],
    "human_grasp_detector": [
        ("object_cloud", PointCloud2, LATCHED, check_cloud),
        ("object_cog", PointStamped, LATCHED, check_point),
        ("human_grasp", PointStamped, LATCHED, check_point),
    ],
    "ega_preplanner": [
        ("grasp_candidates", PoseArray, LATCHED, check_poses),
        ("candidates", PointCloud2, LATCHED, check_table(CANDIDATE_FIELDS)),
    ],
    "qp_postplanner": [
        ("ranking", PointCloud2, LATCHED, check_table(RANKING_FIELDS, ("opening",))),
        ("ranked_grasps", PoseArray, LATCHED, check_poses),
        ("robot_wrench", WrenchStamped, LATCHED, check_wrench),
        ("human_wrench", WrenchStamped, LATCHED, check_wrench),
    ],
    "arm_executor": [
        ("selected_grasp", PoseStamped, LATCHED, check_pose),
        ("joint_trajectory", JointTrajectory, LATCHED, check_trajectory),
        ("hand_trajectory", JointTrajectory, LATCHED, check_trajectory),
        ("expected_wrench", WrenchStamped, LATCHED, check_wrench),
    ],
}


# ---- the inputs of each node, their valid messages, and the probes -----------------------------


@dataclasses.dataclass
class Input:
    """One subscription of a node: its topic (relative to the node's namespace, or absolute),
    message type, the QoS to publish with and its valid message at a stamp."""

    topic: str
    msgtype: str
    qos: QoSProfile
    valid: Callable[[int], object]


class Target:
    """One node under fuzz: its inputs, and the probe that proves it still answers."""

    def __init__(self, entry, scenario: Scenario) -> None:
        self.entry, self.sc = entry, scenario
        self.name = entry.executable
        self.ns = f"/fuzz_{self.name}"
        self.fqn = f"{self.ns}/{self.name}"
        self.inputs: dict[str, Input] = {}
        self.answers: dict[str, dict[int, object]] = collections.defaultdict(dict)  # topic -> stamp -> msg

    def ros_args(self) -> list[str]:
        return ["-r", f"__ns:={self.ns}", "-r", f"/tf_static:={self.ns}/tf_static"]

    def add(self, topic: str, msgtype: str, qos_: QoSProfile, valid: Callable[[int], object]) -> None:
        self.inputs[topic] = Input(topic, msgtype, qos_, valid)

    def resolve(self, topic: str) -> str:
        return topic if topic.startswith("/") else f"{self.ns}/{topic}"

    def header(self, stamp: int):
        return fuzz.header(self.sc.frame, stamp)

    def add_tf(self) -> None:
        """/tf_static (the nodes that read the base's pose from TF): the configured base pose."""
        pose = self.sc.configs.arm.base_pose
        self.add(
            "tf_static",
            fuzz.TF_MESSAGE,
            TF_STATIC,
            lambda s: fuzz.tf_message(
                [fuzz.transform_stamped(self.header(s), "panda_link0", pose[:3], pose[3:])]
            ),
        )

    def probe(self, stamp: int) -> list[list[tuple[str, object]]]:
        """The phases of valid messages (published in order, the node quiet between phases)."""
        raise NotImplementedError

    def pause(self, topic: str) -> float:
        """[s] after a probe's message on ``topic``: a moment, so that they come in order."""
        return 0.003

    def ready(self, phase: int, stamp: int) -> bool:
        """Whether the probe's phases before ``phase`` were answered (beyond the node's quiet)."""
        return True

    def answered(self, stamp: int) -> str | None:
        """'' when the probe of ``stamp`` was answered as the core answers it, None while not
        yet, else what is wrong with the answer."""
        raise NotImplementedError

    def record(self, topic: str, msg) -> None:
        table = self.answers[topic]
        table[stamp_ns(msg.header.stamp)] = msg
        while len(table) > 64:
            del table[next(iter(table))]


def _close(a, b, atol=1e-6) -> bool:
    return bool(np.allclose(np.asarray(a, float), np.asarray(b, float), atol=atol, rtol=0.0))


class CloudFilterTarget(Target):
    def __init__(self, entry, sc: Scenario) -> None:
        super().__init__(entry, sc)
        self.frames: dict[int, int] = {}
        self.add(CAMERA_TOPIC, fuzz.POINTCLOUD2, SENSOR_RELIABLE, lambda s: self.camera(s, 0))

    def ros_args(self) -> list[str]:
        args = super().ros_args()
        for entity, topic in (("subscription", CAMERA_TOPIC), ("publisher", f"{self.ns}/target_cloud")):
            for policy, value in (("reliability", "reliable"), ("history", "keep_last"), ("depth", QUEUE)):
                args += ["-p", f"qos_overrides.{topic}.{entity}.{policy}:={value}"]
        return args

    def camera(self, stamp: int, k: int):
        msg = copy.copy(self.sc.camera[k])
        msg.header = self.header(stamp)
        return msg

    def probe(self, stamp):
        k = len(self.frames) % len(self.sc.camera)
        self.frames[stamp] = k
        return [[(CAMERA_TOPIC, self.camera(stamp, k))]]

    def answered(self, stamp):
        target, plane = self.answers["target_cloud"].get(stamp), self.answers["support_plane"].get(stamp)
        if target is None or plane is None:
            return None
        n, want = len(cloud_to_xyz(target).reshape(-1, 3)), self.sc.camera_targets[self.frames[stamp]]
        return "" if n == want else f"target of {n} points, the core's has {want}"


class DetectorTarget(Target):
    def __init__(self, entry, sc: Scenario) -> None:
        super().__init__(entry, sc)
        self.add("support_plane", fuzz.POSE_STAMPED, PLANE, lambda s: self.plane(s, 0))
        self.add("target_cloud", fuzz.POINTCLOUD2, SENSOR_RELIABLE, lambda s: self.cloud(s, 0))

    def ros_args(self) -> list[str]:
        args = super().ros_args()
        for policy, value in (("reliability", "reliable"), ("history", "keep_last"), ("depth", QUEUE)):
            args += ["-p", f"qos_overrides.{self.ns}/target_cloud.subscription.{policy}:={value}"]
        return args

    def plane(self, stamp: int, k: int):
        position, quat = self.sc.episode[k][1]
        return fuzz.pose_stamped(self.header(stamp), position, quat)

    def cloud(self, stamp: int, k: int):
        return fuzz.cloud(self.header(stamp), xyz_buffer(self.sc.episode[k][0]))

    def probe(self, stamp):
        # the replay of a looped bag: the largest stamp first, so that the replay's first frame
        # jumps back from whatever came before and the detector starts over
        phases = [[("target_cloud", self.cloud(MAX_STAMP, 0))]]
        frames = []
        for k in range(len(self.sc.episode)):
            s = self.episode_stamp(stamp, k)
            frames += [("support_plane", self.plane(s, k)), ("target_cloud", self.cloud(s, k))]
        return phases + [frames]

    def pause(self, topic: str) -> float:
        return 1.0 / 30.0 if topic == "target_cloud" else 0.003  # the replay at the camera's rate

    @staticmethod
    def episode_stamp(stamp: int, k: int) -> int:
        return stamp + k * 33_333_333

    def answered(self, stamp):
        cog = self.answers["object_cog"].get(self.episode_stamp(stamp, self.sc.latch))
        grasp = self.answers["human_grasp"].get(self.episode_stamp(stamp, self.sc.first_grasp))
        if cog is None or grasp is None:
            return None
        if not _close(vec(cog.point), self.sc.cog, 1e-5) or not _close(vec(grasp.point), self.sc.grasp, 1e-5):
            return f"CoG {vec(cog.point)} grasp {vec(grasp.point)}, the core's {self.sc.cog} {self.sc.grasp}"
        return ""


class PlannerTarget(Target):
    """Shared by the planners and the executor: the latched object's inputs."""

    def plane_msg(self, s):
        return fuzz.pose_stamped(self.header(s), *self.sc.plane)

    def human(self, s):
        return fuzz.point_stamped(self.header(s), self.sc.grasp)

    def cog(self, s):
        return fuzz.point_stamped(self.header(s), self.sc.cog)

    def object_cloud(self, s):
        return fuzz.cloud(self.header(s), xyz_buffer(self.sc.object_points.astype(np.float32)))

    def candidates(self, s):
        return fuzz.pose_array(self.header(s), self.sc.cand_pos, self.sc.cand_quat)

    def candidates_table(self, s):
        table = np.column_stack([self.sc.cand_pos, self.sc.cand_quat, self.sc.opening])
        return fuzz.cloud(self.header(s), table_buffer(CANDIDATE_FIELDS, table))

    def ranked(self, s):
        order = self.sc.ranking.order
        return fuzz.pose_array(self.header(s), self.sc.cand_pos[order], self.sc.cand_quat[order])

    def ranking_table(self, s):
        return fuzz.cloud(self.header(s), table_buffer(RANKING_FIELDS, self.sc.ranking_table))

    def robot_wrench(self, s):
        row = self.sc.ranking_table[0]
        names = list(RANKING_FIELDS)
        return fuzz.wrench_stamped(
            self.header(s),
            row[names.index("fx") : names.index("fx") + 3],
            row[names.index("tx") : names.index("tx") + 3],
        )

    def joint_state(self, s):
        from loadshare_ros.core.arm import ARM_JOINTS

        return fuzz.joint_state(self.header(s), ARM_JOINTS, self.sc.home)


class PreplannerTarget(PlannerTarget):
    def __init__(self, entry, sc: Scenario) -> None:
        super().__init__(entry, sc)
        self.add("object_cloud", fuzz.POINTCLOUD2, LATCHED, self.object_cloud)
        self.add("support_plane", fuzz.POSE_STAMPED, PER_FRAME, self.plane_msg)
        self.add("human_grasp", fuzz.POINT_STAMPED, PER_FRAME, self.human)

    def probe(self, s):
        # in the order of a lift: the plane (stamped back in time, it forgets every input), the
        # object latched, then the human's grasp
        return [
            [("support_plane", self.plane_msg(s))],
            [("object_cloud", self.object_cloud(s))],
            [("human_grasp", self.human(s))],
        ]

    def ready(self, phase, s):
        # the human's grasp comes once the latched object was planned, as in a lift: a busy node
        # is quiet too, and would take the messages of both phases in either order
        return phase < 2 or s in self.answers["grasp_candidates"]

    def answered(self, s):
        msg = self.answers["grasp_candidates"].get(s)
        if msg is None:
            return None
        pos = np.array([pose_values(p)[0] for p in msg.poses]).reshape(-1, 3)
        if pos.shape != self.sc.cand_pos.shape or not _close(pos, self.sc.cand_pos):
            return f"{len(pos)} candidates, the core has {len(self.sc.cand_pos)} (or other positions)"
        return ""


class PostplannerTarget(PlannerTarget):
    def __init__(self, entry, sc: Scenario) -> None:
        super().__init__(entry, sc)
        self.add("human_grasp", fuzz.POINT_STAMPED, PER_FRAME, self.human)
        self.add("object_cog", fuzz.POINT_STAMPED, LATCHED, self.cog)
        self.add("grasp_candidates", fuzz.POSE_ARRAY, LATCHED, self.candidates)
        self.add("support_plane", fuzz.POSE_STAMPED, PER_FRAME, self.plane_msg)
        self.add("candidates", fuzz.POINTCLOUD2, LATCHED, self.candidates_table)

    def probe(self, s):
        return [
            [("support_plane", self.plane_msg(s))],
            [("object_cog", self.cog(s))],
            [("human_grasp", self.human(s)), ("candidates", self.candidates_table(s))],
            [("grasp_candidates", self.candidates(s))],
        ]

    def answered(self, s):
        msg = self.answers["ranking"].get(s)
        if msg is None:
            return None
        rows = cloud_to_array(msg, RANKING_FIELDS).reshape(-1)
        want = self.sc.ranking_table
        got = np.column_stack([rows[c] for c in RANKING_FIELDS]) if len(rows) else np.zeros((0, len(want.T)))
        if got.shape != want.shape or not np.allclose(got, want, rtol=1e-6, atol=1e-9, equal_nan=True):
            return f"ranking of {len(rows)} rows differs from the core's {len(want)}"
        return ""


class ExecutorTarget(PlannerTarget):
    def __init__(self, entry, sc: Scenario) -> None:
        super().__init__(entry, sc)
        self.add("ranked_grasps", fuzz.POSE_ARRAY, LATCHED, self.ranked)
        self.add("support_plane", fuzz.POSE_STAMPED, PER_FRAME, self.plane_msg)
        self.add("object_cloud", fuzz.POINTCLOUD2, LATCHED, self.object_cloud)
        self.add("robot_wrench", fuzz.WRENCH_STAMPED, LATCHED, self.robot_wrench)
        self.add("ranking", fuzz.POINTCLOUD2, LATCHED, self.ranking_table)
        self.add("/joint_states", fuzz.JOINT_STATE, SENSOR, self.joint_state)
        self.trajectories: collections.deque = collections.deque(maxlen=16)

    def probe(self, s):
        # joint states are best effort: sent three times, a phase apart (a driver streams them)
        return [
            [("support_plane", self.plane_msg(s))],
            *[[("/joint_states", self.joint_state(s))]] * 3,
            [
                ("object_cloud", self.object_cloud(s)),
                ("robot_wrench", self.robot_wrench(s)),
                ("ranking", self.ranking_table(s)),
            ],
            [("ranked_grasps", self.ranked(s))],
        ]

    def record(self, topic, msg):
        if topic == "joint_trajectory":
            self.trajectories.append(msg)
        super().record(topic, msg)

    def answered(self, s):
        msg = self.answers["selected_grasp"].get(s)
        if msg is None or not self.trajectories:
            return None
        position, quat = pose_values(msg.pose)
        want = self.sc.selected
        if not _close(position, want[:3, 3]) or not _close(quat_to_matrix(quat), want[:3, :3]):
            return f"selected {position}, the core selects {want[:3, 3]}"
        start = np.array(self.trajectories[-1].points[0].positions)
        if not _close(start, self.sc.home):
            return f"the trajectory starts at {start}, not at the joint state {self.sc.home}"
        return ""


# each node's field of offline.Configs
CONFIGS = {
    "cloud_filter": "cloud_filter",
    "human_grasp_detector": "detector",
    "ega_preplanner": "preplanner",
    "qp_postplanner": "postplanner",
    "arm_executor": "arm",
}
TARGETS = {
    "cloud_filter": CloudFilterTarget,
    "human_grasp_detector": DetectorTarget,
    "ega_preplanner": PreplannerTarget,
    "qp_postplanner": PostplannerTarget,
    "arm_executor": ExecutorTarget,
}


# ---- parameters ----------------------------------------------------------------------------------

PARAM_KINDS = (
    "valid",
    "out_of_range",
    "nan",
    "inf",
    "wrong_type",
    "bad_choice",
    "wrong_length",
    "undeclared",
    "unknown_type",
    "not_set",
)


def ros_value(value) -> ParameterValue:
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    if isinstance(value, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    return ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[float(v) for v in value]
    )


def declared_type(spec) -> int:
    return ros_value(spec.default).type


class ParamFuzz:
    """Random parameter changes of one node, and their outcome as the node must decide it: rclpy
    rejects undeclared names, unknown or other types and values outside a scalar's advertised
    range; the config dataclass then accepts or rejects the whole config (``LoadshareNode``)."""

    def __init__(self, config) -> None:
        self.original = self.config = config
        self.specs = {s.name: s for s in param_specs(type(config))}
        self.changed: set[str] = set()

    def draw(self, rng: np.random.Generator) -> tuple[str, str, ParameterValue, object]:
        """(kind, name, ROS value, python value or None)."""
        kind = PARAM_KINDS[int(rng.integers(len(PARAM_KINDS)))]
        if rng.random() < 0.35:
            kind = "valid"
        spec = list(self.specs.values())[int(rng.integers(len(self.specs)))]
        default = spec.default
        if kind == "undeclared":
            name = str(
                fuzz.choice(rng, ("no_such_parameter", "", "crop", spec.name + ".x", spec.name.upper()))
            )
            return kind, name, ros_value(1.0), 1.0
        if kind == "unknown_type":
            return kind, spec.name, ParameterValue(type=int(rng.integers(10, 256))), None
        if kind == "not_set":
            return kind, spec.name, ParameterValue(type=ParameterType.PARAMETER_NOT_SET), None
        if kind == "wrong_type":
            options = [
                v for v in (True, 3, 2.5, "text", (1.0, 2.0, 3.0)) if declared_type(spec) != ros_value(v).type
            ]
            value = options[int(rng.integers(len(options)))]
            return kind, spec.name, ros_value(value), value
        value = self.valid_value(spec, rng)
        if kind == "out_of_range" and spec.low is not None and not isinstance(default, (bool, str)):
            value = self._out_of_range(spec, value, rng)
        elif kind in ("nan", "inf") and isinstance(default, (float, tuple)):
            bad = np.nan if kind == "nan" else float(fuzz.choice(rng, (np.inf, -np.inf)))
            if isinstance(default, tuple):
                values = list(value)
                values[int(rng.integers(len(values)))] = bad
                value = tuple(values)
            else:
                value = bad
        elif kind == "bad_choice" and isinstance(default, str):
            value = str(fuzz.choice(rng, ("", "dance", spec.default.upper(), spec.default + " ")))
        elif kind == "wrong_length" and isinstance(default, tuple):
            n = len(default)
            value = tuple(value[: int(rng.integers(0, n))]) if rng.random() < 0.5 else (*value, 0.5)
        else:
            kind = "valid"
        return kind, spec.name, ros_value(value), value

    @staticmethod
    def valid_value(spec, rng: np.random.Generator):
        """A value within the range, near the default (within a decade): the node stays usable."""
        default, low, high = spec.default, spec.low, spec.high
        if isinstance(default, bool):
            return bool(rng.random() < 0.5)
        if isinstance(default, str):
            return (
                str(fuzz.choice(rng, spec.choices))
                if spec.choices
                else str(fuzz.choice(rng, ("", "panda_link0", "fuzz_frame")))
            )
        if isinstance(default, tuple):
            noise = rng.normal(scale=0.05, size=len(default)) * (np.abs(default) + 0.1)
            values = np.asarray(default, float) + noise
            if low is not None:
                values = np.clip(values, low, high)
            return tuple(float(v) for v in values)
        lo = low if low is not None else -abs(default) - 1.0
        hi = high if high is not None else abs(default) + 1.0
        if default > 0:
            lo, hi = max(lo, default / 10.0), min(hi, default * 10.0)
            value = float(np.exp(rng.uniform(np.log(lo), np.log(hi))) if lo > 0 else rng.uniform(lo, hi))
        else:
            value = float(rng.uniform(lo, min(hi, lo + 1.0)))
        if isinstance(default, int):
            return int(
                np.clip(round(value), -(2**31) if low is None else low, 2**31 if high is None else high)
            )
        return float(np.clip(value, lo, hi))

    @staticmethod
    def _out_of_range(spec, value, rng):
        span = (spec.high - spec.low) if spec.high is not None else 1.0
        delta = max(1.0, span) * float(rng.uniform(0.01, 1.0))
        below = rng.random() < 0.5 or spec.high is None
        if isinstance(spec.default, tuple):
            values = list(value)
            values[int(rng.integers(len(values)))] = spec.low - delta if below else spec.high + delta
            return tuple(values)
        bad = spec.low - delta if below else spec.high + delta
        return int(np.floor(bad) if below else np.ceil(bad)) if isinstance(spec.default, int) else bad

    def expect(self, name: str, ros: ParameterValue, value) -> bool:
        """Whether the node must accept the change."""
        spec = self.specs.get(name)
        if spec is None or ros.type != declared_type(spec):
            return False
        scalar = not isinstance(spec.default, (bool, str, tuple))
        if scalar and spec.low is not None and spec.high is not None and not spec.low <= value <= spec.high:
            return False  # rclpy's range check (NaN fails it too)
        try:
            dataclasses.replace(self.config, **{spec.field: value})
        except (ValueError, TypeError):
            return False
        return True

    def accept(self, name: str, value) -> None:
        spec = self.specs[name]
        self.config = dataclasses.replace(self.config, **{spec.field: value})
        self.changed.add(name)

    def restore(self) -> list[ParameterMsg]:
        """The changed parameters at their original values (for one atomic call)."""
        out = [
            ParameterMsg(name=n, value=ros_value(getattr(self.original, self.specs[n].field)))
            for n in sorted(self.changed)
        ]
        self.config, self.changed = self.original, set()
        return out


# ---- the run ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class NodeStats:
    sent: collections.Counter = dataclasses.field(default_factory=collections.Counter)  # kind -> n
    by_input: collections.Counter = dataclasses.field(default_factory=collections.Counter)
    probes: int = 0
    answered: int = 0
    answer_s: list = dataclasses.field(default_factory=list)
    params: collections.Counter = dataclasses.field(default_factory=collections.Counter)
    failures: list = dataclasses.field(default_factory=list)
    bugs: int = 0
    crashed: str = ""
    stop_code: int = 0  # the exit code on SIGINT at the end
    rss_start_kb: int = 0
    rss_end_kb: int = 0
    rss_max_kb: int = 0
    anon_start_kb: int = 0
    anon_end_kb: int = 0
    rss_kb: list = dataclasses.field(default_factory=list)  # after every probe
    parts_kb: list = dataclasses.field(default_factory=list)  # (RssAnon, RssFile, RssShmem) with it
    unfuzzed: list = dataclasses.field(default_factory=list)
    last_kinds: collections.deque = dataclasses.field(default_factory=lambda: collections.deque(maxlen=4))

    def fail(self, what: str) -> None:
        self.failures.append(f"{what} (last sent: {', '.join(self.last_kinds) or 'nothing'})")


@dataclasses.dataclass
class Settings:
    messages: int = 2000  # malformed messages per node
    rate: float = 30.0  # [Hz] per node
    burst: int = 40
    params: int = 2  # parameter changes per burst
    seed: int = 0
    inputs: tuple[str, ...] = ()  # fuzz only these topics (all: empty)


class Fuzz:
    """Starts the nodes, fuzzes them (``run``), stops them. rclpy must be initialised."""

    def __init__(self, scenario: Scenario, settings: Settings, nodes: tuple[str, ...] | None = None) -> None:
        self.sc, self.settings = scenario, settings
        entries = [n for n in NODES if nodes is None or n.executable in nodes]
        self.targets = [TARGETS[e.executable](e, scenario) for e in entries]
        self.stats = {t.name: NodeStats() for t in self.targets}
        self.logs: dict[str, Path] = {}
        self.procs: dict[str, subprocess.Popen] = {}
        self._logdir = tempfile.TemporaryDirectory(prefix="bench_fuzz_")
        self._lock = threading.Lock()
        self.last_diag: dict[str, float] = {}
        self.recent = {t.name: collections.deque(maxlen=3) for t in self.targets}  # diagnostic messages
        self.seconds = 0.0

    # -- processes

    def _start(self) -> None:
        for t in self.targets:
            entry = t.entry._replace(idle=False)  # robustness, not scheduling, is measured here
            files = [a for p in self.sc.params_files for a in ("--params-file", str(p))]
            cmd = [
                *prefix(entry),
                sys.executable,
                "-m",
                f"loadshare_ros.nodes.{t.name}",
                "--ros-args",
                *files,
                *t.ros_args(),
            ]
            log = Path(self._logdir.name) / f"{t.name}.log"
            self.logs[t.name] = log
            with open(log, "wb") as out:
                self.procs[t.name] = subprocess.Popen(
                    cmd,
                    stdin=subprocess.DEVNULL,
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    cwd=ROOT,
                    process_group=0,
                    env=child_env(),
                )

    def _stop(self) -> None:
        """SIGINT, as Ctrl-C or a launch file stops them: each node must exit with 0."""
        running = {name for name, proc in self.procs.items() if proc.poll() is None}
        for name in running:
            os.killpg(self.procs[name].pid, signal.SIGINT)
        for name, proc in self.procs.items():
            stop_stuck(proc, 10.0)  # one that hangs writes its stacks into its log first
            if name in running and proc.returncode != 0:
                self.stats[name].stop_code = proc.returncode
                self.stats[name].fail(f"exit code {proc.returncode} on SIGINT:\n{self.log_tail(name)}")

    def log_tail(self, name: str, chars: int = 3000) -> str:
        return self.logs[name].read_text(errors="replace")[-chars:]

    # -- the ROS side

    def _connect(self) -> None:
        node = self.node = rclpy.create_node("bench_fuzz")
        self.pubs: dict[tuple[str, str], object] = {}
        self.set_params: dict[str, object] = {}
        self.set_atomic: dict[str, object] = {}
        self.get_params: dict[str, object] = {}
        for t in self.targets:
            for topic, inp in t.inputs.items():
                self.pubs[t.name, topic] = node.create_publisher(
                    msg_class(inp.msgtype), t.resolve(topic), inp.qos
                )
            for topic, cls, qos_, check in OUTPUTS[t.name]:
                node.create_subscription(cls, t.resolve(topic), self._on_output(t, topic, check), qos_)
            self.set_params[t.name] = node.create_client(SetParameters, f"{t.fqn}/set_parameters")
            self.set_atomic[t.name] = node.create_client(
                SetParametersAtomically, f"{t.fqn}/set_parameters_atomically"
            )
            self.get_params[t.name] = node.create_client(GetParameters, f"{t.fqn}/get_parameters")
        node.create_subscription(
            DiagnosticArray, "/diagnostics", self._on_diagnostics, qos(1000, latched=False)
        )
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        self.spinner = threading.Thread(target=self.executor.spin, daemon=True)
        self.spinner.start()

    def _on_output(self, target: Target, topic: str, check: Callable) -> Callable:
        def callback(msg) -> None:
            try:
                problem = check(msg)
            except ValueError as exc:  # an output whose layout does not describe its data
                problem = f"unreadable: {exc}"
            if problem:
                self.stats[target.name].fail(f"{topic}: {problem}")
            with self._lock:
                target.record(topic, msg)

        return callback

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for status in msg.status:
            for t in self.targets:
                if status.name == t.fqn:
                    self.last_diag[t.name] = now
                    self.recent[t.name].append(status.message[:200])
                    if status.level == DiagnosticStatus.ERROR and "bug while handling" in status.message:
                        self.stats[t.name].bugs += 1
                        self.stats[t.name].fail(f"bug report: {status.message}")

    def _wait_matched(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT
        while time.monotonic() < deadline:
            self._check_alive()
            names = set(self.node.get_node_names_and_namespaces())
            clients = (*self.set_params.values(), *self.set_atomic.values(), *self.get_params.values())
            if (
                all(p.get_subscription_count() > 0 for p in self.pubs.values())
                and all(c.service_is_ready() for c in clients)
                and all((t.name, t.ns) in names for t in self.targets)
            ):
                break
            time.sleep(0.1)
        else:
            missing = [k for k, p in self.pubs.items() if p.get_subscription_count() == 0]
            raise RuntimeError(f"not matched within {START_TIMEOUT} s: {missing}")
        for t in self.targets:  # every subscription of the node must be fuzzed
            subs = self.node.get_subscriber_names_and_types_by_node(t.name, t.ns)
            if (f"{t.ns}/tf_static", [fuzz.TF_MESSAGE]) in [(n, list(types)) for n, types in subs]:
                t.add_tf()  # the nodes that read the base's pose from TF
                self.pubs[t.name, "tf_static"] = self.node.create_publisher(
                    msg_class(fuzz.TF_MESSAGE), t.resolve("tf_static"), TF_STATIC
                )
            fuzzed = {t.resolve(topic) for topic in t.inputs}
            self.stats[t.name].unfuzzed = sorted(name for name, _ in subs if name not in fuzzed)
        deadline = time.monotonic() + START_TIMEOUT
        while any(p.get_subscription_count() == 0 for p in self.pubs.values()):
            if time.monotonic() > deadline:
                raise RuntimeError("/tf_static not matched")
            time.sleep(0.1)

    def _check_alive(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is not None and not self.stats[name].crashed:
                self.stats[name].crashed = f"exit code {proc.returncode}"
                self.stats[name].fail(
                    f"the process exited with code {proc.returncode}:\n{self.log_tail(name)}"
                )

    # -- one node's work

    def clock(self) -> int:
        return CLOCK_START + time.monotonic_ns() - self._t0

    def _call(self, client, request, timeout: float = ANSWER_TIMEOUT):
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.002)
        return future.result() if future.done() else None

    def _param_step(self, t: Target, pf: ParamFuzz, rng) -> None:
        st = self.stats[t.name]
        kind, name, ros, value = pf.draw(rng)
        expected = pf.expect(name, ros, value)
        st.last_kinds.append(f"parameter {name} ({kind})")
        response = self._call(
            self.set_params[t.name], SetParameters.Request(parameters=[ParameterMsg(name=name, value=ros)])
        )
        st.params[f"{kind} sent"] += 1
        if response is None or len(response.results) != 1:
            st.fail(f"set_parameters {name} ({kind}) not answered")
            return
        result = response.results[0]
        st.params["accepted" if result.successful else "rejected"] += 1
        if result.successful != expected:
            outcome = "accepted" if result.successful else "rejected"
            st.fail(
                f"parameter {name} = {value!r} ({kind}) was {outcome}, the config says "
                f"{'valid' if expected else 'invalid'}: {result.reason!r}"
            )
        elif not result.successful and not result.reason:
            st.fail(f"parameter {name} ({kind}) rejected without a reason")
        if result.successful and name in pf.specs:
            pf.accept(name, value)

    def _restore(self, t: Target, pf: ParamFuzz) -> None:
        params = pf.restore()
        if not params:
            return
        st = self.stats[t.name]
        response = self._call(self.set_atomic[t.name], SetParametersAtomically.Request(parameters=params))
        st.params["restores"] += 1
        if response is None or not response.result.successful:
            st.fail(
                f"restoring {[p.name for p in params]} failed: "
                f"{response.result.reason if response else 'no answer'}"
            )

    def _quiet(self, t: Target, since: float) -> bool:
        deadline = time.monotonic() + QUIET_TIMEOUT
        while time.monotonic() < deadline:
            now = time.monotonic()
            if now - max(since, self.last_diag.get(t.name, 0.0)) >= QUIET:
                return True
            time.sleep(0.02)
        return False

    def _barrier(self, t: Target) -> bool:
        """Whether the node answered a get_parameters call: its executor takes the subscriptions'
        messages that are waiting before a service's request, so the phase before was taken (a
        busy node is quiet too)."""
        name = param_specs(type(getattr(self.sc.configs, CONFIGS[t.name])))[0].name
        return self._call(self.get_params[t.name], GetParameters.Request(names=[name])) is not None

    def _publish(self, t: Target, topic: str, msg) -> None:
        self.pubs[t.name, topic].publish(fuzz.serialize(msg))

    def _probe(self, t: Target) -> None:
        st = self.stats[t.name]
        stamp = self.clock()
        phases = t.probe(stamp)
        for i, phase in enumerate(phases):
            if i and not (self._quiet(t, time.monotonic()) and self._barrier(t)):
                st.fail(f"still busy {QUIET_TIMEOUT} s into probe phase {i}")
            deadline = time.monotonic() + ANSWER_TIMEOUT
            while not t.ready(i, stamp) and time.monotonic() < deadline:
                time.sleep(0.01)
            for topic, msg in phase:
                self._publish(t, topic, msg)
                time.sleep(t.pause(topic))
        st.probes += 1
        start = time.monotonic()
        verdict = None
        while time.monotonic() < start + ANSWER_TIMEOUT and t.name not in self._dead():
            with self._lock:
                verdict = t.answered(stamp)
            if verdict == "":
                st.answered += 1
                st.answer_s.append(time.monotonic() - start)
                return
            time.sleep(0.01)
        if t.name not in self._dead():
            st.fail(
                f"probe {st.probes} "
                + (f"answered wrongly: {verdict}" if verdict else f"not answered within {ANSWER_TIMEOUT} s")
                + f"; the node's last diagnostics: {list(self.recent[t.name])}"
            )

    def _send(self, t: Target, topic: str, kind: str, data: bytes) -> None:
        st = self.stats[t.name]
        self.pubs[t.name, topic].publish(data)
        st.sent[kind] += 1
        st.by_input[topic] += 1
        st.last_kinds.append(f"{topic} {kind}")

    def _fill_queues(self, t: Target, rng) -> None:
        """The warm-up: every input's queue filled with its largest malformed message, at the rate.
        Fast DDS keeps a buffer per queue slot, grown to the largest sample it held, and the
        allocator its high-water mark: the memory the node's later growth is measured from."""
        for topic, inp in t.inputs.items():
            if self.settings.inputs and topic not in self.settings.inputs:
                continue
            made = [(k, fuzz.mutate(k, inp.valid(self.clock()), rng)) for k in fuzz.kinds_for(inp.msgtype)]
            kind, data = max(made, key=lambda m: len(m[1]))
            for _ in range(inp.qos.depth):
                self._send(t, topic, kind, data)
                time.sleep(1.0 / self.settings.rate)
        self._quiet(t, time.monotonic())

    def _dead(self) -> set[str]:
        return {n for n, p in self.procs.items() if p.poll() is not None}

    def _work(self, t: Target) -> None:
        s, st = self.settings, self.stats[t.name]
        rng = np.random.default_rng([s.seed, list(TARGETS).index(t.name)])  # one node alone draws the same
        pairs = [
            (topic, k)
            for topic, inp in t.inputs.items()
            for k in fuzz.kinds_for(inp.msgtype)
            if not s.inputs or topic in s.inputs
        ]
        pf = ParamFuzz(getattr(self.sc.configs, CONFIGS[t.name]))
        schedule: list = []
        while len(schedule) < s.messages:
            schedule += [pairs[i] for i in rng.permutation(len(pairs))]
        schedule = schedule[: s.messages]
        sent = 0
        try:
            self._probe(t)  # answered before any garbage: the node is up
            self._fill_queues(t, rng)
            warm = max(len(pairs), s.messages // 2)
            while sent < len(schedule) and t.name not in self._dead():
                burst = schedule[sent : sent + s.burst]
                params_at = set(rng.choice(len(burst), min(s.params, len(burst)), replace=False).tolist())
                due = time.perf_counter()
                for j, (topic, kind) in enumerate(burst):
                    if j in params_at:
                        self._param_step(t, pf, rng)
                    data = fuzz.mutate(kind, t.inputs[topic].valid(self.clock()), rng)
                    time.sleep(max(0.0, due - time.perf_counter()))
                    due = max(due + 1.0 / s.rate, time.perf_counter() - 1.0 / s.rate)
                    self._send(t, topic, kind, data)
                sent += len(burst)
                self._restore(t, pf)
                if not self._quiet(t, time.monotonic()):
                    st.fail(f"still publishing diagnostics {QUIET_TIMEOUT} s after a burst")
                self._probe(t)
                pid = self.procs[t.name].pid
                st.rss_kb.append(rss_kb(pid))
                st.parts_kb.append(tuple(rss_kb(pid, f) for f in ("RssAnon", "RssFile", "RssShmem")))
                st.rss_max_kb = max(st.rss_max_kb, st.rss_kb[-1])
                if not st.rss_start_kb and sent >= warm:
                    st.rss_start_kb, st.anon_start_kb = rss_kb(pid), rss_kb(pid, "RssAnon")
            pid = self.procs[t.name].pid
            st.rss_end_kb, st.anon_end_kb = rss_kb(pid), rss_kb(pid, "RssAnon")
        except Exception as exc:  # a fault of this harness: reported, the other nodes go on
            st.fail(f"the fuzzer failed: {exc!r}")
            raise

    def run(self) -> dict[str, NodeStats]:
        start = time.monotonic()
        self._start()
        try:
            self._connect()
            self._wait_matched()
            self._t0 = time.monotonic_ns()
            workers = [threading.Thread(target=self._work, args=(t,), daemon=True) for t in self.targets]
            for w in workers:
                w.start()
            while any(w.is_alive() for w in workers):
                self._check_alive()
                time.sleep(0.2)
            self._check_alive()
        finally:
            if hasattr(self, "executor"):
                self.executor.shutdown()
                self.spinner.join(timeout=5)
                self.node.destroy_node()
            self._stop()
            self.seconds = time.monotonic() - start
        for t in self.targets:  # a traceback in the log is a bug, reported or not
            log = self.logs[t.name].read_text(errors="replace")
            if "Traceback" in log and not self.stats[t.name].bugs:
                self.stats[t.name].fail(f"a traceback in the log:\n{log[log.index('Traceback') :][:3000]}")
        return self.stats


SHORT = {"human_grasp_detector": "detector", "ega_preplanner": "ega", "qp_postplanner": "qp"}


def rss_growth(st: NodeStats) -> float:
    return st.rss_end_kb / st.rss_start_kb - 1.0 if st.rss_start_kb else float("nan")


def failures(stats: dict[str, NodeStats], rss_limit: float = RSS_LIMIT) -> list[str]:
    out = [f"{name}: {f}" for name, st in stats.items() for f in st.failures]
    out += [f"{name}: subscribes to {st.unfuzzed}, not fuzzed" for name, st in stats.items() if st.unfuzzed]
    out += [
        f"{name}: RSS grew {100 * rss_growth(st):.1f}%"
        for name, st in stats.items()
        if not rss_growth(st) < rss_limit
    ]
    return out


def report(
    stats: dict[str, NodeStats], settings: Settings, seconds: float, rss_limit: float = RSS_LIMIT
) -> str:
    """The figures of a run, as the benchmark prints them."""
    names = list(stats)
    kinds = [k for k in fuzz.KINDS if any(st.sent[k] for st in stats.values())]
    total = sum(sum(st.sent.values()) for st in stats.values())
    short = {n: SHORT.get(n, n) for n in names}
    width = max(len(k) for k in kinds) + 2
    lines = [
        f"{total:,} malformed messages into {len(names)} nodes at {settings.rate:.0f} Hz each, "
        f"{len(kinds)} kinds, seed {settings.seed}: {seconds:.0f} s",
        "",
        "malformed messages per kind and node:",
        "kind".ljust(width) + "".join(f"{short[n]:>14}" for n in names) + f"{'total':>9}",
    ]
    for k in kinds:
        row = [stats[n].sent[k] for n in names]
        lines.append(k.ljust(width) + "".join(f"{v:>14}" for v in row) + f"{sum(row):>9}")
    lines.append(
        "total".ljust(width) + "".join(f"{sum(stats[n].sent.values()):>14}" for n in names) + f"{total:>9}"
    )
    lines += [
        "",
        "per input: "
        + "; ".join(
            f"{short[n]} {topic} {count}" for n in names for topic, count in stats[n].by_input.items()
        ),
    ]
    lines.append(
        "crashes: "
        + ", ".join(f"{short[n]} {1 if stats[n].crashed else 0}" for n in names)
        + f"; total {sum(bool(st.crashed) for st in stats.values())}"
    )
    lines.append(
        "bug reports (exceptions the callback guard caught): "
        + ", ".join(f"{short[n]} {stats[n].bugs}" for n in names)
    )
    lines.append(
        "valid probes answered / sent: "
        + ", ".join(f"{short[n]} {stats[n].answered}/{stats[n].probes}" for n in names)
        + f"; total {sum(st.answered for st in stats.values())}/{sum(st.probes for st in stats.values())}"
    )
    lines.append(
        "answer time, max [s]: "
        + ", ".join(f"{short[n]} {max(stats[n].answer_s):.2f}" for n in names if stats[n].answer_s)
    )
    lines.append(
        "VmRSS after warm-up -> end [MB] (growth; largest after a probe): "
        + ", ".join(
            f"{short[n]} {stats[n].rss_start_kb / 1024:.1f} -> {stats[n].rss_end_kb / 1024:.1f} "
            f"({100 * rss_growth(stats[n]):+.1f}%; {stats[n].rss_max_kb / 1024:.1f})"
            for n in names
        )
    )
    lines.append(
        "of it RssAnon, the process's own memory [MB]: "
        + ", ".join(
            f"{short[n]} {stats[n].anon_start_kb / 1024:.1f} -> {stats[n].anon_end_kb / 1024:.1f}"
            for n in names
        )
    )
    for n in names:
        p = stats[n].params
        kinds_sent = ", ".join(f"{k[:-5]} {v}" for k, v in sorted(p.items()) if k.endswith(" sent"))
        lines.append(
            f"parameter changes {short[n]}: {p['accepted']} accepted, {p['rejected']} rejected "
            f"({kinds_sent}); {p['restores']} restores"
        )
    bad = failures(stats, rss_limit)
    lines.append(f"failures: {len(bad)} (RSS growth limit {100 * rss_limit:.0f}%)")
    lines += [f"  {f}" for f in bad[:40]]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=2000, help="malformed messages per node")
    parser.add_argument("--rate", type=float, default=30.0, help="[Hz] per node")
    parser.add_argument("--burst", type=int, default=40, help="malformed messages between probes")
    parser.add_argument("--params", type=int, default=2, help="parameter changes per burst")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--nodes", nargs="+", choices=list(TARGETS), default=list(TARGETS))
    parser.add_argument("--bag", type=Path, default=BAG)
    parser.add_argument(
        "--quick",
        action="store_true",
        help="300 messages per node; the RSS may grow 50%% (too short a run for 5%%)",
    )
    args = parser.parse_args()
    settings = Settings(300 if args.quick else args.messages, args.rate, args.burst, args.params, args.seed)
    rss_limit = 0.5 if args.quick else RSS_LIMIT
    scenario = Scenario.load(args.bag)
    rclpy.init()
    try:
        fz = Fuzz(scenario, settings, tuple(args.nodes))
        stats = fz.run()
    finally:
        rclpy.try_shutdown()
    print(report(stats, settings, fz.seconds, rss_limit))
    return 1 if failures(stats, rss_limit) else 0


if __name__ == "__main__":
    sys.exit(main())
