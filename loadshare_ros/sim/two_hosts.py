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
    SETTLE,
    STARTUP,
    Processes,
    cell_params,
    node_command,
    replay_loss,
    replay_overrides,
    to_json,
)
from loadshare_ros.node_table import CAMERA_TOPIC, NODES, share_dir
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
    p.add_argument("--live-qos", action="store_true",
                   help="the live camera's QoS (best effort, the newest two) instead of a lossless replay")
    p.add_argument("--verbose", action="store_true", help="show the nodes' logs")
    p.add_argument("--inside", type=int, help=argparse.SUPPRESS)  # the cell's slot, on its planner host
    return p


def inside_command(cell: Cell, argv: list[str]) -> list[str]:
    """The command that runs the split graph of ``argv`` (this module's options) from the planner
    host of ``cell``."""
    return cell.planner.command([sys.executable, "-m", "loadshare_ros.sim.two_hosts",
                                 "--inside", str(cell.slot), *argv])


def player_command(bag: Path, rate: float, lossless: bool, restamp: bool) -> list[str]:
    """bag_player as loadshare_graph starts it."""
    return [sys.executable, "-m", "loadshare_ros.nodes.bag_player", "--ros-args",
            "-p", f"bag:={bag}", "-p", f"rate:={rate}", "-p", "wait_subscribers:=1",
            "-p", "progress:=false", "-p", f"reliable:={str(lossless).lower()}",
            "-p", f"restamp:={str(restamp).lower()}"]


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
    return [{"node": f"{i.node_namespace.rstrip('/')}/{i.node_name}", "kind": kind,
             "host": "planner" if host_id(i.endpoint_gid) == here else "camera"} for kind, i in infos]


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
    interrupted = threading.Event()
    old = {s: signal.signal(s, lambda *_: interrupted.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        start_nodes(cell, procs, params, qos, quiet=not args.verbose)
        spinner.start()

        def stop() -> bool:
            return interrupted.is_set() or bool(procs.exited("bag_player"))

        missing = observer.wait_for_graph(NODES, timeout=STARTUP, stop=stop)
        if missing:
            for name, why in procs.exited().items():
                print(f"{name} exited during start-up: {why}", file=sys.stderr)
            if not procs.exited():
                print(f"not on the graph after {STARTUP:.0f} s: {sorted(missing)}", file=sys.stderr)
            return 130 if interrupted.is_set() else 2
        here = next(host_id(i.endpoint_gid) for i in observer.get_subscriptions_info_by_topic("/diagnostics")
                    if i.node_name == observer.get_name())
        before = cell.wire()
        player = procs.start("bag_player", cell.camera.command(
            player_command(args.bag, args.rate, lossless, args.restamp)), quiet=not args.verbose)
        start = time.monotonic()
        seen: list[dict] = []
        # the camera topic's endpoints once the player's publisher is on the graph (it ends with
        # the bag); a new participant's node names come a moment after its endpoints
        while not stop() and time.monotonic() - start < min(args.timeout, 10.0) and player.poll() is None:
            seen = endpoints(observer, CAMERA_TOPIC, here)
            if any(e["kind"] == "publisher" for e in seen) and not any(UNKNOWN in e["node"] for e in seen):
                break
            time.sleep(0.05)
        done = observer.wait_for_decision(timeout=args.timeout, stop=stop)
        if done:  # the decision of a recording: once all of it has been seen
            while player.poll() is None and not stop() and time.monotonic() - start < args.timeout:
                time.sleep(0.1)
            left = args.timeout - (time.monotonic() - start)
            observer.wait_until_quiet(SETTLE, timeout=max(SETTLE, left), stop=stop)
        time.sleep(0.5)  # latched outputs matched later than the decision still arrive
        after = cell.wire()
        wire = {k: after[k] - before[k] for k in after}
        print(observer.summary())
        print(f"wire while playing: camera -> planner {wire['camera_to_planner_bytes']} bytes "
              f"({wire['camera_to_planner_packets']} packets), planner -> camera "
              f"{wire['planner_to_camera_bytes']} bytes; camera topic endpoints: "
              + ", ".join(f"{e['node']} {e['kind']} on the {e['host']} host" for e in seen))
        if args.json is not None:
            out = to_json(observer.snapshot())
            out["two_hosts"] = {"wire": wire, "camera_topic": seen,
                                "addresses": {h.role: h.address for h in cell.hosts}}
            args.json.write_text(json.dumps(out, indent=1))
        if interrupted.is_set():
            return 130
        dead = procs.exited("bag_player")
        for name, why in dead.items():
            print(f"{name} stopped before the graph decided: {why}", file=sys.stderr)
        if dead:
            return 3
        if lossless:
            warning = replay_loss(observer.diagnostics.get("cloud_filter"), args.bag)
            if warning:
                print(warning, file=sys.stderr)
        if not done:
            print(f"no decision within {args.timeout:.0f} s", file=sys.stderr)
            return 1
        return 0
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
