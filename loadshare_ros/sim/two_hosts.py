"""The graph split across the two hosts of a cell built on this machine (``sim.netns``): the camera
host plays the recording and runs cloud_filter, the planner host runs the other four nodes and
reads the decision; DDS between them over UDP, with each host's Fast DDS profile. Root only.

    python -m loadshare_ros.sim.two_hosts --bag bags/box [--rate 0.2] [--live-qos] [--restamp]
                                          [--json out.json] [--timeout 120] [--verbose]

What ``loadshare_graph --bag`` does on one host, with its node commands, QoS overrides and
lossless replay: the decision is the planner host's once the recording has been played. The JSON
(``--json``) has the graph's outputs and ``two_hosts``: the veth's counters while the recording
played (``wire``) and every endpoint of the camera topic with the host it is on.

The process that builds the cell runs this module again on the planner host (``--inside``), where
it starts the planner nodes, and the camera host's processes with ``ip netns exec``.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from loadshare_ros.graph import (
    STARTUP,
    Watchdog,
    cell_params,
    exit_code,
    node_command,
    player_command,
    replay_loss,
    replay_overrides,
    startup_failure,
    to_json,
    wait_for_decision,
)
from loadshare_ros.node_table import CAMERA_TOPIC, NODES, share_dir
from loadshare_ros.processes import Processes
from loadshare_ros.sim.netns import Cell, unavailable

CAMERA_NODES = tuple(n for n in NODES if n.reads_camera)  # with the camera, on the camera host
PLANNER_NODES = tuple(n for n in NODES if not n.reads_camera)
EXIT_NO_CELL = 4
UNKNOWN = "_NODE_NAME_UNKNOWN_"  # rmw's name of an endpoint whose node is not yet known


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bag", type=Path, required=True, help="the recording the camera host plays")
    p.add_argument("--rate", type=float, default=1.0, help="bag playback rate")
    p.add_argument("--params-file", type=Path, default=share_dir() / "config" / "loadshare.yaml")
    p.add_argument("--json", type=Path, help="write the decision's outputs and the wire's figures here")
    p.add_argument("--timeout", type=float, default=120.0, help="give up after this many s")
    p.add_argument("--restamp", action="store_true", help="fresh header stamps, as a live driver gives")
    p.add_argument(
        "--live-qos",
        action="store_true",
        help="the live camera's QoS (best effort, the newest two) instead of a lossless replay",
    )
    p.add_argument("--verbose", action="store_true", help="show the nodes' logs")
    p.add_argument("--inside", type=int, help=argparse.SUPPRESS)  # the cell's slot, on its planner host
    return p


def inside_command(cell: Cell, argv: list[str]) -> list[str]:
    """The command that runs the split graph of ``argv`` (this module's options) from the planner
    host of ``cell``."""
    return cell.planner.command(
        [sys.executable, "-m", "loadshare_ros.sim.two_hosts", "--inside", str(cell.slot), *argv]
    )


def start_nodes(cell: Cell, procs: Processes, params: list[Path], ros_args: list[str], quiet: bool) -> None:
    """Every node of the graph on its host, from the planner host: ``CAMERA_NODES`` on the camera
    host, the others here."""
    for entry in NODES:
        cmd = node_command(entry, params, ros_args)
        procs.start(entry.executable, cell.camera.command(cmd) if entry in CAMERA_NODES else cmd, quiet=quiet)


def host_id(gid) -> bytes:
    """The host part of a Fast DDS endpoint GID: its GUID prefix's bytes 2-3, which Fast DDS
    derives from the host's IPv4 addresses (so two namespaces differ as two hosts do)."""
    return bytes(gid)[2:4]


def endpoints(node, topic: str, here: bytes) -> list[dict]:
    """Every publisher and subscription of ``topic`` that ``node`` sees, with its host: "planner"
    when its GID's host id is ``here`` (the planner host's), else "camera"."""
    infos = [("publisher", i) for i in node.get_publishers_info_by_topic(topic)]
    infos += [("subscription", i) for i in node.get_subscriptions_info_by_topic(topic)]
    return [
        {
            "node": f"{i.node_namespace.rstrip('/')}/{i.node_name}",
            "kind": kind,
            "host": "planner" if host_id(i.endpoint_gid) == here else "camera",
        }
        for kind, i in infos
    ]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parser().parse_args(argv)
    if args.inside is not None:
        return inside(args)
    reason = unavailable()
    if reason:
        print(f"cannot build the two-host cell: {reason}", file=sys.stderr)
        return EXIT_NO_CELL
    with Cell() as cell:
        return subprocess.call(inside_command(cell, argv))


def camera_endpoints(
    observer, here: bytes, player: subprocess.Popen, watchdog: Watchdog, timeout: float
) -> list[dict]:
    """The camera topic's endpoints once the player's publisher is on the graph (it ends with the
    bag); a new participant's node names come a moment after its endpoints."""
    seen: list[dict] = []
    deadline = time.monotonic() + timeout
    while not watchdog() and time.monotonic() < deadline and player.poll() is None:
        seen = endpoints(observer, CAMERA_TOPIC, here)
        if any(e["kind"] == "publisher" for e in seen) and not any(UNKNOWN in e["node"] for e in seen):
            break
        time.sleep(0.05)
    return seen


def report(observer, cell: Cell, wire: dict, seen: list[dict], out: Path | None) -> None:
    """The summary and the wire's figures on stdout, the JSON where asked."""
    print(observer.summary())
    print(
        f"wire while playing: camera -> planner {wire['camera_to_planner_bytes']} bytes "
        f"({wire['camera_to_planner_packets']} packets), planner -> camera "
        f"{wire['planner_to_camera_bytes']} bytes; camera topic endpoints: "
        + ", ".join(f"{e['node']} {e['kind']} on the {e['host']} host" for e in seen)
    )
    if out is not None:
        snapshot = to_json(observer.snapshot())
        snapshot["two_hosts"] = {
            "wire": wire,
            "camera_topic": seen,
            "addresses": {h.role: h.address for h in cell.hosts},
        }
        out.write_text(json.dumps(snapshot, indent=1))


def inside(args: argparse.Namespace) -> int:
    """The split graph, from the planner host of the cell in slot ``args.inside``."""
    import rclpy
    from rclpy.executors import MultiThreadedExecutor

    from loadshare_ros.observer import Observer, wants

    cell = Cell.attach(args.inside)
    procs = Processes()
    params = [args.params_file, *cell_params(args.bag)]
    lossless = not args.live_qos
    qos = replay_overrides(CAMERA_TOPIC) if lossless else []
    rclpy.init()
    observer = Observer(expect=wants(NODES))
    executor = MultiThreadedExecutor(num_threads=4)
    executor.add_node(observer)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    watchdog = Watchdog(procs, respawn=False)
    old = {
        sig: signal.signal(sig, lambda *_: watchdog.interrupted.set())
        for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        start_nodes(cell, procs, params, qos, quiet=not args.verbose)
        spinner.start()
        missing = observer.wait_for_graph(NODES, timeout=STARTUP, stop=watchdog)
        if missing:
            return startup_failure(missing, watchdog)
        here = next(
            host_id(i.endpoint_gid)
            for i in observer.get_subscriptions_info_by_topic("/diagnostics")
            if i.node_name == observer.get_name()
        )
        before = cell.wire()
        command = player_command(args.bag, args.rate, lossless, args.restamp)
        player = procs.start("bag_player", cell.camera.command(command), quiet=not args.verbose)
        seen = camera_endpoints(observer, here, player, watchdog, min(args.timeout, 10.0))
        done = wait_for_decision(observer, procs, player, args.timeout, watchdog)
        after = cell.wire()
        report(observer, cell, {k: after[k] - before[k] for k in after}, seen, args.json)
        loss = replay_loss(observer.diagnostics.get("cloud_filter"), args.bag) if lossless else None
        return exit_code(watchdog, done, args.timeout, loss, observer.missing())
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        procs.stop()
        executor.shutdown()
        if spinner.is_alive():
            spinner.join(timeout=5.0)
        observer.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
