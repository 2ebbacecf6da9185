"""The node graph as plain data: read by launch/loadshare.launch.py and by loadshare_graph, so
the two cannot drift apart. ROS-free (importable without rclpy or launch)."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple


class NodeEntry(NamedTuple):
    """One node of the graph.

    Attributes:
        executable: its name under ``ros2 run loadshare_ros``.
        config: "module:Class" of the core config dataclass its parameters come from.
        reads_camera: True for the node that subscribes the camera topic (remapped by the
            launch file's ``camera_topic`` argument).
        idle: True to run it under Linux's SCHED_IDLE policy once it has started (``IDLE_ENV``
            in its environment; allowed without privileges): it gets a core only when no
            ordinary process of its session wants it. The planners work once per grasp and the
            perception nodes on every frame: on a machine with fewer cores than busy nodes, the
            planners wait so that cloud_filter keeps the camera's rate. Linux schedules each
            session as a group (autogroup) and a policy ranks only the processes within one:
            the graph's nodes share its session (``processes.Processes``).
        keeps_state: True for the node with a ``state_file`` parameter: what it latched
            survives a respawn (``human_grasp_detector``).
    """

    executable: str
    config: str
    reads_camera: bool = False
    idle: bool = False
    keeps_state: bool = False


# Every node runs numpy single-threaded: its arrays are small per call, and OpenBLAS's idle
# worker threads spin, taking the cores the other nodes need (bench_graph: 0 of 900 frames
# dropped at 30 Hz with this, 6 of 1,800 without)
NODE_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
# Set to 1, the node puts itself under SCHED_IDLE once built (``nodes.common.idle_once_started``)
IDLE_ENV = "LOADSHARE_SCHED_IDLE"

NODES: tuple[NodeEntry, ...] = (
    NodeEntry("cloud_filter", "loadshare_ros.core.target:CloudFilterConfig", reads_camera=True),
    NodeEntry("human_grasp_detector", "loadshare_ros.core.human_grasp:HumanGraspConfig", keeps_state=True),
    NodeEntry("ega_preplanner", "loadshare_ros.core.grasps:PrePlannerConfig", idle=True),
    NodeEntry("qp_postplanner", "loadshare_ros.core.loadshare:PostPlannerConfig", idle=True),
    NodeEntry("arm_executor", "loadshare_ros.core.arm:ArmConfig", idle=True),
)

CAMERA_TOPIC = "/camera/depth/points"  # docs/interface.md: openni2 / depth_image_proc convention


# The fields of ega_preplanner's ``candidates`` (a PointCloud2 table, one FLOAT64 point per
# candidate, in grasp_candidates' order and header): the pose and the hand's opening [m].
CANDIDATE_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw", "opening")
# The fields of qp_postplanner's ``ranking`` (a PointCloud2 table, one FLOAT64 point per ranked
# candidate, best first, the candidates' header): the pose, the QP's figures, the opening (NaN
# without a matching ``candidates`` table) and the robot's optimal wrench (force, torque about the
# grasp point, header frame axes) at the first task pose.
RANKING_FIELDS = (
    "x",
    "y",
    "z",
    "qx",
    "qy",
    "qz",
    "qw",
    "cost",
    "robot_share",
    "internal_force",
    "opening",
    "fx",
    "fy",
    "fz",
    "tx",
    "ty",
    "tz",
    "candidate_index",
)

NAMESPACE = "/loadshare"  # docs/interface.md: every node starts here unless -r __ns:= says otherwise


def prefix(entry: NodeEntry) -> list[str]:
    """The command the node's command line runs under (a launch file's ``prefix``): ``env`` with
    ``NODE_ENV``, and ``IDLE_ENV=1`` for an idle node."""
    idle = {IDLE_ENV: "1"} if entry.idle else {}
    return ["env", *(f"{k}={v}" for k, v in {**NODE_ENV, **idle}.items())]


def launch_nodes() -> list[dict]:
    """What the launch file starts: one dict per node (executable, the camera topic to remap or
    None, the prefix command)."""
    return [
        {
            "executable": n.executable,
            "camera_remap": CAMERA_TOPIC if n.reads_camera else None,
            "prefix": " ".join(prefix(n)),
            "keeps_state": n.keeps_state,
        }
        for n in NODES
    ]


def config_class(entry: NodeEntry) -> type:
    """The config dataclass of a node entry."""
    import importlib

    module, name = entry.config.split(":")
    return getattr(importlib.import_module(module), name)


def share_dir() -> Path:
    """The package's share directory (config/, launch/, urdf/): the installed one when the
    package is in the ament index, else the source tree."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        return Path(get_package_share_directory("loadshare_ros"))
    except (ImportError, PackageNotFoundError, OSError):  # OSError: no AMENT_PREFIX_PATH at all
        return Path(__file__).resolve().parents[1]
