"""loadshare_graph: start the whole node graph, optionally play a recording into it, wait for the
decision, print a summary and write a report.

Each node of ``node_table.NODES`` runs in its own process, as ``ros2 run`` would start it (or,
with ``--composed``, all in this process on a multi-threaded executor), with the parameter file.
Every child process is stopped on success, on timeout, on Ctrl-C and when one of them dies: each
gets SIGINT, then SIGKILL after a grace period, by process group, so none is orphaned. A bag is
replayed losslessly (``replay_overrides``) unless ``--live-qos``.

With ``--respawn`` a node that dies is started again, as a launch file's ``respawn`` does; the
detector keeps its latched object in a state file of the run, so that it resumes mid-lift.

    loadshare_graph [--bag bags/table_pose1] [--report out.png] [--timeout 120] [--composed]
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from loadshare_ros.node_table import CAMERA_TOPIC, NAMESPACE, NODES, NodeEntry, prefix, share_dir
from loadshare_ros.processes import Processes, die_with_parent

SETTLE = 1.5  # [s] without a new output after the recording ended: the graph has decided
RESPAWN_GRACE = 20.0  # [s] for a respawned node to take its latched inputs and work again
# [frames] a node may fall behind in a replay: 8 VGA clouds are 39 MB of the 64 MB shared-memory
# segment of config/fastdds_shm.xml
REPLAY_DEPTH = 8
STARTUP = 60.0  # [s] for every node to be discovered (about 1 s each on an idle machine)


def node_command(entry: NodeEntry, params_files: list[Path], ros_args: list[str]) -> list[str]:
    """The command line of one node, as ``ros2 run loadshare_ros <executable>`` would run it
    (later parameter files override earlier ones), under the launch file's prefix."""
    files = [arg for path in params_files for arg in ("--params-file", str(path))]
    return [
        *prefix(entry),
        sys.executable,
        "-m",
        f"loadshare_ros.nodes.{entry.executable}",
        "--ros-args",
        *files,
        *ros_args,
    ]


def state_file(entry: NodeEntry, folder: str) -> list[str]:
    """The ``state_file`` parameter, in ``folder``, of a node that keeps state (the detector's
    latched object, for a respawned node to resume from)."""
    return ["-p", f"state_file:={Path(folder) / entry.executable}.npz"] if entry.keeps_state else []


def cell_params(bag: Path | None) -> list[Path]:
    """The recording's cell configuration, ``<bag>.params.yaml`` beside it, if there is one: what
    belongs to the place it was recorded in (where the arm stands in the camera frame)."""
    if bag is None:
        return []
    path = bag.with_name(bag.name + ".params.yaml")
    return [path] if path.is_file() else []


def replay_overrides(camera_topic: str) -> list[str]:
    """QoS override parameters of a lossless replay: the camera input and the target cloud become
    reliable with a queue of ``REPLAY_DEPTH`` frames instead of the live camera's best effort
    with the newest two. As long as no node falls more than that behind (``replay_loss`` tells),
    every recorded frame is processed whatever the machine's load, so the same recording gives the
    same decision (a live camera drops the frames a busy node cannot take). The player must publish
    reliable: a reliable reader does not match a best-effort writer."""
    target = f"{NAMESPACE}/target_cloud"
    args = []
    for topic, entity in ((camera_topic, "subscription"), (target, "publisher"), (target, "subscription")):
        for policy, value in (("reliability", "reliable"), ("history", "keep_last"), ("depth", REPLAY_DEPTH)):
            args += ["-p", f"qos_overrides.{topic}.{entity}.{policy}:={value}"]
    return args


def replay_loss(cloud_filter: tuple | None, bag: Path) -> str | None:
    """Why a lossless replay lost frames, from cloud_filter's last diagnostic (level, message,
    values): a node fell more than ``REPLAY_DEPTH`` frames behind. None if it did not."""
    from loadshare_ros.core.rosbag import BagReader

    clouds = sum(t.count for t in BagReader(bag).info.topics if t.name == CAMERA_TOPIC)
    seen = int((cloud_filter or (0, "", {}))[2].get("count.clouds", 0))
    if seen >= clouds:
        return None
    return (
        f"warning: cloud_filter processed {seen} of the recording's {clouds} clouds: a node fell "
        f"more than {REPLAY_DEPTH} frames behind, so this replay may not repeat; lower --rate"
    )


def to_json(value):
    """A snapshot (nested dicts, tuples and numpy arrays) as plain JSON values."""
    if isinstance(value, dict):
        return {k: to_json(v) for k, v in value.items() if k != "object_cloud"}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def node_parameter(params_file: Path, node: str, name: str, default):
    """One parameter of a node from a ROS parameter file (``/**/node:`` sections)."""
    import yaml

    for key, section in (yaml.safe_load(params_file.read_text()) or {}).items():
        if key.rsplit("/", 1)[-1] == node:
            return section.get("ros__parameters", {}).get(name, default)
    return default


def composed_nodes(entries: tuple[NodeEntry, ...]) -> list:
    """One instance of each node's LoadshareNode subclass, for a single-process executor."""
    from loadshare_ros.nodes.common import LoadshareNode

    nodes = []
    for entry in entries:
        module = importlib.import_module(f"loadshare_ros.nodes.{entry.executable}")
        cls = next(
            c
            for _, c in inspect.getmembers(module, inspect.isclass)
            if issubclass(c, LoadshareNode) and c is not LoadshareNode and c.__module__ == module.__name__
        )
        nodes.append(cls())
    return nodes


def parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag", type=Path, help="a rosbag2 recording to play into the graph")
    parser.add_argument("--rate", type=float, default=1.0, help="bag playback rate")
    parser.add_argument("--params-file", type=Path, default=share_dir() / "config" / "loadshare.yaml")
    parser.add_argument("--report", type=Path, help="write the decision's PNG report here")
    parser.add_argument("--json", type=Path, help="write the decision's outputs here as JSON")
    parser.add_argument("--timeout", type=float, default=120.0, help="give up after this many s")
    parser.add_argument(
        "--composed", action="store_true", help="run every node in this process on a multi-threaded executor"
    )
    parser.add_argument("--camera-topic", default=None, help="remap /camera/depth/points")
    parser.add_argument(
        "--restamp",
        action="store_true",
        help="the player stamps every header with the time it is published, as a live driver does",
    )
    parser.add_argument(
        "--live-qos",
        action="store_true",
        help="play the bag with the live camera's QoS (best effort, the newest two "
        "frames: a node that falls behind drops frames) instead of a lossless replay",
    )
    parser.add_argument(
        "--nodes",
        nargs="+",
        choices=[n.executable for n in NODES],
        default=[n.executable for n in NODES],
        help="run only these nodes of the graph (the others' inputs come from elsewhere)",
    )
    parser.add_argument(
        "--respawn", action="store_true", help="start a node that dies again (a launch file's respawn)"
    )
    parser.add_argument("--verbose", action="store_true", help="show the nodes' logs")
    return parser


def player_command(
    bag: Path, rate: float, lossless: bool, restamp: bool, remaps: tuple[str, ...] | list[str] = ()
) -> list[str]:
    """bag_player's command line: ``bag`` at ``rate``, reliable for a lossless replay, stamped
    afresh with ``restamp``."""
    return [
        sys.executable,
        "-m",
        "loadshare_ros.nodes.bag_player",
        "--ros-args",
        "-p",
        f"bag:={bag}",
        "-p",
        f"rate:={rate}",
        "-p",
        "wait_subscribers:=1",
        "-p",
        "progress:=false",
        "-p",
        f"reliable:={str(lossless).lower()}",
        "-p",
        f"restamp:={str(restamp).lower()}",
        *remaps,
    ]


def wait_for_decision(
    observer, procs: Processes, player: subprocess.Popen | None, timeout: float, stop
) -> bool:
    """Wait for the decision; with a recording, until all of it has been seen and the graph has
    settled: the human grasp is refined frame by frame and every planner replans."""
    start = time.monotonic()
    done = observer.wait_for_decision(timeout=timeout, stop=stop)
    if done and player is not None:
        while player.poll() is None and not stop() and time.monotonic() - start < timeout:
            time.sleep(0.1)
        # a respawned node is back once it works again: its outputs belong to the decision (one
        # whose inputs never come waits RESPAWN_GRACE at most)
        left = timeout - (time.monotonic() - start)
        observer.wait_for_reports(procs.respawned_at, timeout=min(RESPAWN_GRACE, left), stop=stop)
        left = timeout - (time.monotonic() - start)
        observer.wait_until_quiet(SETTLE, timeout=max(SETTLE, left), stop=stop)
    time.sleep(0.5)  # latched outputs matched later than the decision still arrive
    return done


def write_outputs(observer, procs: Processes, args: argparse.Namespace) -> None:
    """The summary on stdout, the report and the JSON snapshot where asked."""
    print(observer.summary())
    if procs.respawns:
        print("respawned: " + ", ".join(f"{n} x{k}" for n, k in procs.respawns.items()))
    if args.report is not None and observer.has_ranking():
        from loadshare_ros.report import write_report

        write_report(
            observer.snapshot(),
            args.report,
            epsilon=node_parameter(args.params_file, "qp_postplanner", "epsilon", 1.0),
        )
        print(f"report written to {args.report}")
    if args.json is not None:
        args.json.write_text(json.dumps(to_json(observer.snapshot()), indent=1))


class Watchdog:
    """What ends a run early, as a ``stop()`` predicate: Ctrl-C or SIGTERM, a node that died (with
    ``respawn`` it is started again instead), a composed node's callback that raised."""

    def __init__(self, procs: Processes, respawn: bool) -> None:
        self.procs, self.respawn = procs, respawn
        self.interrupted = threading.Event()
        self.failure: list[BaseException] = []

    def dead(self) -> dict[str, str]:
        """The nodes that died (the player exits when the bag ends): name -> why."""
        if self.respawn:
            for name in self.procs.respawn("bag_player"):
                print(f"{name} died: started again", file=sys.stderr)
        dead = self.procs.exited("bag_player")
        if self.failure:
            dead["the composed graph"] = f"a callback raised {self.failure[0]!r}"
        return dead

    def __call__(self) -> bool:
        return self.interrupted.is_set() or bool(self.dead())


def startup_failure(missing: set[str], watchdog: Watchdog) -> int:
    """The exit code of a graph that did not come up, with why on stderr."""
    if watchdog.interrupted.is_set():
        return 130
    dead = watchdog.dead()
    for name, why in dead.items():
        print(f"{name} exited during start-up: {why}", file=sys.stderr)
    if not dead:
        print(f"not on the graph after {STARTUP:.0f} s: {sorted(missing)}", file=sys.stderr)
    return 2


def exit_code(
    watchdog: Watchdog, done: bool, timeout: float, loss: str | None, missing: Sequence[str] = ()
) -> int:
    """The exit code once the run is over (see docs/deployment.md), with why on stderr
    (``missing``: the expected outputs that never came)."""
    if watchdog.interrupted.is_set():
        return 130
    dead = watchdog.dead()
    for name, why in dead.items():
        print(f"{name} stopped before the graph decided: {why}", file=sys.stderr)
    if dead:
        return 3
    if loss:
        print(loss, file=sys.stderr)
    if not done:
        never = f": no {', '.join(missing)} received" if missing else ""
        print(f"no decision within {timeout:.0f} s{never}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    die_with_parent()
    args = parser().parse_args(argv)
    nodes = tuple(n for n in NODES if n.executable in args.nodes)
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(share_dir() / "config" / "fastdds_shm.xml"))

    import rclpy
    from rclpy.executors import MultiThreadedExecutor

    from loadshare_ros.observer import Observer, wants

    procs = Processes()
    run_dir = tempfile.TemporaryDirectory(prefix="loadshare_graph_")
    params = [args.params_file, *cell_params(args.bag)]
    remaps = ["-r", f"{CAMERA_TOPIC}:={args.camera_topic}"] if args.camera_topic else []
    lossless = args.bag is not None and not args.live_qos
    qos = replay_overrides(args.camera_topic or CAMERA_TOPIC) if lossless else []
    # composed: the parameter files, the remapping and the QoS apply to every node of this process
    rclpy.init(
        args=["--ros-args", *[a for p in params for a in ("--params-file", str(p))], *remaps, *qos]
        if args.composed
        else None
    )
    observer = Observer(expect=wants(nodes))
    executor = MultiThreadedExecutor(num_threads=4)
    executor.add_node(observer)
    composed = []
    watchdog = Watchdog(procs, args.respawn)

    def spin() -> None:  # a composed node's callback that raises ends the executor: report it
        try:
            executor.spin()
        except Exception as exc:
            watchdog.failure.append(exc)

    spinner = threading.Thread(target=spin, daemon=True)
    # Ctrl-C or SIGTERM: stop waiting, clean up below
    old_int = signal.signal(signal.SIGINT, lambda *_: watchdog.interrupted.set())
    old_term = signal.signal(signal.SIGTERM, lambda *_: watchdog.interrupted.set())
    try:
        if args.composed:
            composed = composed_nodes(nodes)
            for node in composed:
                executor.add_node(node)
        else:
            for entry in nodes:
                ros_args = (remaps if entry.reads_camera else []) + qos + state_file(entry, run_dir.name)
                procs.start(entry.executable, node_command(entry, params, ros_args), quiet=not args.verbose)
        spinner.start()
        missing = observer.wait_for_graph(nodes, timeout=STARTUP, stop=watchdog)
        if missing:
            return startup_failure(missing, watchdog)
        player = None
        if args.bag is not None:
            command = player_command(args.bag, args.rate, lossless, args.restamp, remaps)
            player = procs.start("bag_player", command, quiet=not args.verbose)
        done = wait_for_decision(observer, procs, player, args.timeout, watchdog)
        write_outputs(observer, procs, args)
        loss = replay_loss(observer.diagnostics.get("cloud_filter"), args.bag) if lossless else None
        return exit_code(watchdog, done, args.timeout, loss, observer.missing())
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
        procs.stop()
        run_dir.cleanup()
        executor.shutdown()
        if spinner.is_alive():
            spinner.join(timeout=5.0)
        for node in [observer, *composed]:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
