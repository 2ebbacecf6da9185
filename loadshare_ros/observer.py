"""An rclpy node that listens to every output of the graph, like RViz or another stack would, and
keeps the latest of each: what loadshare_graph summarises and reports."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from loadshare_ros.node_table import NAMESPACE, NodeEntry
from loadshare_ros.nodes.common import LATCHED_QOS
from loadshare_ros.nodes.conversions import point_to_array, pose_array_to_arrays, pose_to_arrays

# topic -> type
OUTPUTS = {
    "support_plane": PoseStamped,
    "object_cloud": PointCloud2,
    "object_cog": PointStamped,
    "human_grasp": PointStamped,
    "grasp_candidates": PoseArray,
    "ranked_grasps": PoseArray,
    "ranked_costs": Float64MultiArray,
    "ranked_details": Float64MultiArray,
    "robot_wrench": WrenchStamped,
    "selected_grasp": PoseStamped,
    "joint_trajectory": JointTrajectory,
    "expected_wrench": WrenchStamped,
}


def wants(nodes: tuple[NodeEntry, ...]) -> tuple[str, ...]:
    """The outputs that mark the end of a run of these nodes: the trajectory when the executor
    runs, else the ranking."""
    names = {n.executable for n in nodes}
    return ("selected_grasp", "joint_trajectory") if "arm_executor" in names else ("ranked_details",)


class Observer(Node):
    def __init__(self, expect: tuple[str, ...]) -> None:
        super().__init__("loadshare_observer", namespace=NAMESPACE)
        self.expect = expect
        self._lock = threading.Lock()
        self._latest: dict[str, object] = {}
        self._received_at: dict[str, float] = {}
        self.diagnostics: dict[str, tuple[int, str, dict[str, str]]] = {}
        self._reported_at: dict[str, float] = {}  # node -> time.monotonic() of its last diagnostic
        for topic, msg_type in OUTPUTS.items():
            self.create_subscription(msg_type, topic, self._keeper(topic), LATCHED_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)

    def _keeper(self, topic: str):
        def keep(msg) -> None:
            with self._lock:
                self._latest[topic] = msg
                self._received_at[topic] = time.monotonic()

        return keep

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        with self._lock:
            for status in msg.status:
                if status.name.startswith(NAMESPACE + "/"):
                    name = status.name.rsplit("/", 1)[-1]
                    self._reported_at[name] = time.monotonic()
                    self.diagnostics[name] = (
                        status.level[0] if isinstance(status.level, bytes) else int(status.level),
                        status.message,
                        {kv.key: kv.value for kv in status.values},
                    )

    def wait_for_graph(
        self, nodes: tuple[NodeEntry, ...], timeout: float, stop: Callable[[], bool]
    ) -> set[str]:
        """Wait until every one of ``nodes`` is on the graph (or ``stop()``); returns the ones
        still missing."""
        missing = {n.executable for n in nodes}
        deadline = time.monotonic() + timeout
        while missing and time.monotonic() < deadline and not stop():
            missing -= {name for name, ns in self.get_node_names_and_namespaces() if ns == NAMESPACE}
            time.sleep(0.1)
        return missing

    def missing(self) -> list[str]:
        """The outputs of ``expect`` not received yet."""
        with self._lock:
            return [t for t in self.expect if t not in self._latest]

    def wait_for_decision(self, timeout: float, stop: Callable[[], bool]) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not stop():
            if not self.missing():
                return True
            time.sleep(0.05)
        return False

    def wait_for_reports(self, since: dict[str, float], timeout: float, stop: Callable[[], bool]) -> bool:
        """Wait until every node of ``since`` (name -> time.monotonic()) has published, after its
        time, a diagnostic that is not "waiting for" an input (or ``stop()``): a respawned node's
        first reports come before discovery has matched it to the latched inputs it needs."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not stop():
            with self._lock:
                if all(
                    self._reported_at.get(name, 0.0) > t
                    and not self.diagnostics[name][1].startswith("waiting for")
                    for name, t in since.items()
                ):
                    return True
            time.sleep(0.05)
        return False

    def wait_until_quiet(self, quiet: float, timeout: float, stop: Callable[[], bool]) -> bool:
        """Wait until no output has arrived for ``quiet`` seconds: the graph has settled."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not stop():
            with self._lock:
                last = max(self._received_at.values(), default=0.0)
            if time.monotonic() - last >= quiet:
                return True
            time.sleep(0.05)
        return False

    def has_ranking(self) -> bool:
        with self._lock:
            return "ranked_details" in self._latest

    def snapshot(self) -> dict:
        """The latest outputs as numpy arrays (absent ones left out)."""
        with self._lock:
            latest = dict(self._latest)
            diagnostics = dict(self.diagnostics)
        snap: dict[str, object] = {"diagnostics": diagnostics}
        for topic in ("object_cog", "human_grasp"):
            if topic in latest:
                snap[topic] = point_to_array(latest[topic].point)
        if "support_plane" in latest:
            snap["support_plane"] = pose_to_arrays(latest["support_plane"].pose)
        for topic in ("grasp_candidates", "ranked_grasps"):
            if topic in latest:
                snap[topic] = pose_array_to_arrays(latest[topic])
        for topic in ("ranked_costs", "ranked_details"):
            if topic in latest:
                snap[topic] = np.asarray(latest[topic].data)
        if "selected_grasp" in latest:
            snap["selected_grasp"] = pose_to_arrays(latest["selected_grasp"].pose)
        if "joint_trajectory" in latest:
            traj = latest["joint_trajectory"]
            snap["joint_trajectory"] = (
                list(traj.joint_names),
                np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in traj.points]),
                np.array([p.positions for p in traj.points]),
            )
        if "object_cloud" in latest:
            from loadshare_ros.nodes.conversions import cloud_to_xyz

            xyz = cloud_to_xyz(latest["object_cloud"]).reshape(-1, 3)
            snap["object_cloud"] = xyz[np.all(np.isfinite(xyz), axis=1)]
        return snap

    def summary(self) -> str:
        """What the graph decided and why, for a terminal."""
        snap = self.snapshot()
        lines = ["loadshare_ros decision", "======================"]
        fmt = lambda p: "(" + ", ".join(f"{v:.3f}" for v in p) + ") m"  # noqa: E731
        for key, label in (("object_cog", "centre of gravity"), ("human_grasp", "human grasp")):
            lines.append(f"{label:18s}: {fmt(snap[key]) if key in snap else 'not received'}")
        if "grasp_candidates" in snap:
            lines.append(f"{'candidates':18s}: {len(snap['grasp_candidates'][0])}")
        details = snap.get("ranked_details")
        if details is not None and len(details):
            rows = details.reshape(-1, 4)
            lines.append(f"{'ranked':18s}: {len(rows)} (best first)")
            lines.append("   rank  cand      cost  robot share")
            for r, (cost, share, _, idx) in enumerate(rows[:5]):
                lines.append(f"   {r:4d}  {int(idx):4d}  {cost:8.3f}  {share:10.1%}")
        else:
            lines.append(f"{'ranked':18s}: none")
        if "selected_grasp" in snap:
            pos, _ = snap["selected_grasp"]
            lines.append(f"{'selected grasp':18s}: {fmt(pos)}")
        for name, (level, message, _) in sorted(snap["diagnostics"].items()):
            lines.append(f"[{('OK', 'WARN', 'ERROR', 'STALE')[min(level, 3)]:5s}] {name}: {message}")
        return "\n".join(lines)
