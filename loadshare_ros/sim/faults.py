"""Faults injected into the running graph mid-lift, and what the graph decided despite them.

``run(bag, fault)`` plays a recording into ``loadshare_graph --respawn`` as a live camera feeds it
(30 Hz, best effort, fresh stamps) and applies one fault:

- ``kill:<node>``: SIGKILL of that node's process once the human grasp has been reported; the
  graph starts it again (a launch file's respawn) and the detector resumes from its state file;
- ``pause:camera``: the player stops for ``PAUSE`` seconds once the human grasp has been
  reported (a camera that stalls, then streams on);
- ``pause:<node>``: the node stops for ``PAUSE`` seconds from the latch of the object, so that
  the human grasp comes while it is stopped (a planner that is slow for a while).

It reports the decision (the graph's ``--json``), when the faulty part was back (its output's
first message after the fault), the outputs published after the fault, any output whose stamp
is not that of an input it came from (a stale decision passed off as fresh), and the processes of
the run still alive after the graph exited (orphans).
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from loadshare_ros.node_table import NAMESPACE, NODES
from loadshare_ros.processes import child_env

PAUSE = 3.0  # [s]
FAULTS = (*(f"kill:{n.executable}" for n in NODES), "pause:camera", "pause:qp_postplanner")
DELAY = 0.3  # [s] after the trigger's first message
CAMERA = "bag_player"
# the output that shows a part of the graph is back: its own, republished every frame or on replan
OUTPUT_OF = {
    "camera": "support_plane",
    "cloud_filter": "support_plane",
    "human_grasp_detector": "object_cog",
    "ega_preplanner": "grasp_candidates",
    "qp_postplanner": "ranked_grasps",
    "arm_executor": "selected_grasp",
}


def trigger(fault: str) -> str:
    """The output whose first message starts ``fault`` (after ``DELAY``)."""
    kind, name = fault.split(":", 1)
    return "object_cog" if kind == "pause" and name != "camera" else "human_grasp"


@dataclasses.dataclass
class FaultRun:
    """One run of the graph with (or without) a fault.

    Attributes:
        fault: the fault applied, or None.
        returncode: loadshare_graph's exit code.
        decision: its ``--json`` snapshot ({} when it wrote none).
        back_s: from the fault to the faulty process's first diagnostic afterwards [s].
        after: per output topic, the messages received after the fault.
        stale: outputs whose stamps no input of theirs carries.
        orphans: pids of the run's node processes alive after loadshare_graph exited.
        output: loadshare_graph's stdout and stderr.
    """

    fault: str | None
    returncode: int
    decision: dict
    back_s: float | None
    after: dict[str, int]
    stale: list[str]
    orphans: list[int]
    output: str


def _children(root: int) -> dict[int, str]:
    """pid -> command line of every descendant of ``root``."""
    parents, commands = {}, {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            commands[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:  # exited meanwhile
            continue
        parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, frontier = {}, [root]
    while frontier:
        pid = frontier.pop()
        for child, parent in parents.items():
            if parent == pid and child not in out:
                out[child] = commands[child]
                frontier.append(child)
    return out


def _process(root: int, name: str) -> int | None:
    """The pid of ``loadshare_ros.nodes.<name>`` under ``root``."""
    return next((pid for pid, cmd in _children(root).items() if f"loadshare_ros.nodes.{name} " in cmd), None)


def _domain_processes() -> list[int]:
    """Node processes of this ROS domain (their environment names it)."""
    domain = f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}".encode()
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            if (
                entry.name.isdigit()
                and b"loadshare_ros.nodes." in (entry / "cmdline").read_bytes()
                and domain in (entry / "environ").read_bytes().split(b"\0")
            ):
                pids.append(int(entry.name))
        except OSError:
            continue
    return pids


class _Watcher:
    """Records, with receipt times, the outputs and diagnostics the fault is judged by."""

    TOPICS = (
        "support_plane",
        "object_cog",
        "human_grasp",
        "grasp_candidates",
        "ranked_grasps",
        "selected_grasp",
        "joint_trajectory",
    )

    def __init__(self) -> None:
        import rclpy
        import rclpy.executors
        from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped
        from rclpy.qos import QoSProfile
        from trajectory_msgs.msg import JointTrajectory

        from loadshare_ros.nodes.common import LATCHED_QOS

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("loadshare_fault_watcher", context=self.context)
        self.lock = threading.Lock()
        self.messages: dict[str, list[tuple[float, object]]] = {t: [] for t in self.TOPICS}
        # every message, not the last one: a ranking replaced before this process took it would
        # leave its selected grasp looking stale
        qos = QoSProfile(depth=1000, reliability=LATCHED_QOS.reliability, durability=LATCHED_QOS.durability)
        types = {
            "support_plane": PoseStamped,
            "object_cog": PointStamped,
            "human_grasp": PointStamped,
            "grasp_candidates": PoseArray,
            "ranked_grasps": PoseArray,
            "selected_grasp": PoseStamped,
            "joint_trajectory": JointTrajectory,
        }
        for topic, msg_type in types.items():
            self.node.create_subscription(msg_type, f"{NAMESPACE}/{topic}", self._keeper(topic), qos)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _keeper(self, topic: str):
        def keep(msg) -> None:
            with self.lock:
                self.messages[topic].append((time.monotonic(), msg))

        return keep

    def first(self, topic: str) -> float | None:
        with self.lock:
            return self.messages[topic][0][0] if self.messages[topic] else None

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def stale_outputs(messages: dict[str, list[tuple[float, object]]]) -> list[str]:
    """Outputs stamped otherwise than an input they come from: a selected grasp whose stamp no
    ranked_grasps carried, a trajectory not stamped zero ("start on arrival")."""
    from loadshare_ros.nodes.conversions import stamp_ns

    ranked = {stamp_ns(m.header.stamp) for _, m in messages["ranked_grasps"]}
    out = [
        f"selected_grasp stamped {stamp_ns(m.header.stamp)} ns: no ranked_grasps carried it"
        for _, m in messages["selected_grasp"]
        if stamp_ns(m.header.stamp) not in ranked
    ]
    out += [
        f"joint_trajectory stamped {stamp_ns(m.header.stamp)} ns, not zero"
        for _, m in messages["joint_trajectory"]
        if stamp_ns(m.header.stamp)
    ]
    return out


def run(bag: Path, fault: str | None, folder: Path, timeout: float = 90.0) -> FaultRun:
    """Play ``bag`` live into ``loadshare_graph --respawn``, applying ``fault`` mid-lift."""
    if fault is not None and fault not in FAULTS and not fault.startswith(("kill:", "pause:")):
        raise ValueError(f"unknown fault {fault!r}: one of {', '.join(FAULTS)}")
    decision = folder / f"decision_{(fault or 'none').replace(':', '_')}.json"
    watcher = _Watcher()
    cmd = [
        sys.executable,
        "-m",
        "loadshare_ros.graph",
        "--bag",
        str(bag),
        "--rate",
        "1.0",
        "--live-qos",
        "--restamp",
        "--respawn",
        "--timeout",
        str(timeout),
        "--json",
        str(decision),
    ]
    graph = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        stdin=subprocess.DEVNULL,
        env=child_env(),
    )
    output: list[str] = []
    reader = threading.Thread(target=lambda: output.extend(graph.stdout), daemon=True)
    reader.start()
    fault_at = None
    try:
        deadline = time.monotonic() + timeout
        while fault is not None and fault_at is None and graph.poll() is None and time.monotonic() < deadline:
            first = watcher.first(trigger(fault))
            if first is not None and time.monotonic() >= first + DELAY:
                fault_at = _apply(graph.pid, fault)
            time.sleep(0.02)
        graph.wait(timeout=max(1.0, deadline - time.monotonic() + 30.0))
    finally:
        if graph.poll() is None:
            graph.send_signal(signal.SIGINT)
            graph.wait(timeout=30)
        reader.join(timeout=5)
        watcher.close()
    orphans = _domain_processes()
    with watcher.lock:
        messages = {t: list(m) for t, m in watcher.messages.items()}
    back = None
    if fault_at is not None:
        settled = fault_at + (PAUSE if fault.startswith("pause:") else 0.0)
        shows = OUTPUT_OF[fault.split(":", 1)[1]]
        back = next((t - fault_at for t, _ in messages[shows] if t > settled), None)
    after = {t: sum(1 for r, _ in m if fault_at is not None and r > fault_at) for t, m in messages.items()}
    snapshot = json.loads(decision.read_text()) if decision.exists() else {}
    return FaultRun(
        fault, graph.returncode, snapshot, back, after, stale_outputs(messages), orphans, "".join(output)
    )


def _apply(graph_pid: int, fault: str) -> float:
    """Apply ``fault`` to the graph's process; the time it was applied (monotonic)."""
    kind, name = fault.split(":", 1)
    pid = _process(graph_pid, CAMERA if name == "camera" else name)
    if pid is None:
        raise RuntimeError(f"{fault}: no such process under loadshare_graph")
    start = time.monotonic()
    if kind == "kill":
        os.kill(pid, signal.SIGKILL)
    else:
        os.kill(pid, signal.SIGSTOP)
        time.sleep(PAUSE)
        os.kill(pid, signal.SIGCONT)
    return start
