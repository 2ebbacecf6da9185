"""Two hosts at 30 Hz: the graph split across a cell built on this machine (loadshare_ros/sim/
netns.py: two network namespaces joined by a veth pair), the camera host playing a recording with
the live camera's QoS and fresh stamps (loadshare_graph's ``--live-qos --restamp``) into
cloud_filter, the planner host running the other four nodes, DDS over UDP between them.

Each pass plays the recording once as a fresh lift (every node's ``~/reset`` first). For every
topic that crosses the wire: messages sent (cloud_filter's own counters) and received on the
planner host (losses), their size, the latency from the header stamp (when the player published
the frame; both hosts share the clock) to the receipt on the planner host, p50 and p99, and the
wire's part of it (receipt on the planner host minus receipt by a listener on the camera host);
the veth's bytes per second each way while streaming and while idle (discovery alone); and the
decision time, from the frame that completed the human grasp (its header stamp) to selected_grasp
and joint_trajectory on the planner host. ``--raw`` subscribes the raw camera cloud from the
planner host as well, to show what bringing it across costs; ``--one-host`` runs the same
measurement on one host (shared memory, no cell) for comparison. Root only, but ``--one-host``.

    sudo python bench/bench_two_hosts.py [--bag bags/box] [--passes 5] [--raw] [--one-host]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("ROS_DOMAIN_ID", "63")

from loadshare_ros.core.rosbag import BagReader  # noqa: E402
from loadshare_ros.graph import cell_params, player_command  # noqa: E402
from loadshare_ros.node_table import CAMERA_TOPIC, NAMESPACE, NODES  # noqa: E402
from loadshare_ros.nodes.conversions import cdr_stamp_ns  # noqa: E402
from loadshare_ros.processes import Processes  # noqa: E402
from loadshare_ros.sim.netns import Cell, unavailable  # noqa: E402
from loadshare_ros.sim.two_hosts import endpoints, host_id, start_nodes  # noqa: E402

TARGET, PLANE = f"{NAMESPACE}/target_cloud", f"{NAMESPACE}/support_plane"
CAMERA_SIDE = ("cloud_filter", "bag_player")  # the /diagnostics that cross, by node name
SAMPLE = 0.05  # [s] between two reads of the veth's counters
DECIDE = 20.0  # [s] at most for a pass's decision after the player ended
QUIET = 1.0  # [s] without a decision output: the pass is over


def percentiles(ms: list[float]) -> str:
    return f"{np.percentile(ms, 50):6.1f} {np.percentile(ms, 99):6.1f}" if len(ms) else "     -      -"


def udp_counters() -> dict[str, int]:
    """This network namespace's UDP counters (/proc/net/snmp): datagrams in, and those dropped
    for a full socket receive buffer."""
    lines = [
        line.split() for line in Path("/proc/net/snmp").read_text().splitlines() if line.startswith("Udp:")
    ]
    return {k: int(v) for k, v in zip(lines[0][1:], lines[1][1:])}


def probe(out: Path) -> int:
    """On the camera host: when each target_cloud (by stamp) reached a listener there; written
    to ``out`` on SIGINT."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import PointCloud2

    from loadshare_ros.nodes.common import SENSOR_QOS

    rclpy.init()
    node = rclpy.create_node("bench_two_hosts_probe")
    got: dict[int, int] = {}
    node.create_subscription(
        PointCloud2,
        TARGET,
        lambda d: got.setdefault(cdr_stamp_ns(d), time.time_ns()),
        QoSProfile(depth=64, reliability=SENSOR_QOS.reliability),
        raw=True,
    )
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    out.write_text(json.dumps({str(k): v for k, v in got.items()}))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


class Recorder:
    """What the planner host receives, with the receipt times [ns since the epoch]."""

    def __init__(self, node, raw: bool) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped, PoseStamped
        from rclpy.qos import QoSProfile
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import PointCloud2
        from trajectory_msgs.msg import JointTrajectory

        from loadshare_ros.nodes.common import LATCHED_QOS, SENSOR_QOS

        self.lock = threading.Lock()
        self.got: dict[str, list[tuple[int, int, int]]] = {}  # topic -> (stamp, receipt, bytes)
        self.counts: dict[str, dict[str, int]] = {}  # node -> its latest diagnostic counters
        self.filter_ms: list[float] = []
        deep = QoSProfile(depth=64, reliability=SENSOR_QOS.reliability)  # no loss in this process's queue
        reliable = QoSProfile(
            depth=100, reliability=LATCHED_QOS.reliability, durability=LATCHED_QOS.durability
        )
        topics = {
            TARGET: (PointCloud2, deep),
            PLANE: (PoseStamped, reliable),
            f"{NAMESPACE}/human_grasp": (PointStamped, reliable),
            f"{NAMESPACE}/selected_grasp": (PoseStamped, reliable),
            f"{NAMESPACE}/joint_trajectory": (JointTrajectory, reliable),
        }
        if raw:
            topics[CAMERA_TOPIC] = (PointCloud2, deep)
        for topic, (cls, qos) in topics.items():
            node.create_subscription(cls, topic, self._keeper(topic), qos, raw=True)

        def on_diagnostics(data: bytes) -> None:
            now = time.time_ns()
            msg = deserialize_message(data, DiagnosticArray)
            for status in msg.status:
                name = status.name.rsplit("/", 1)[-1]
                values = {kv.key: kv.value for kv in status.values}
                with self.lock:
                    self.counts[name] = {k: int(v) for k, v in values.items() if k.startswith("count.")}
                    if name in CAMERA_SIDE:
                        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                        self.got.setdefault("/diagnostics", []).append((stamp, now, len(data)))
                    if name == "cloud_filter" and "ms.publish" in values:
                        self.filter_ms.append(
                            sum(float(values[k]) for k in ("ms.convert", "ms.total", "ms.publish"))
                        )

        node.create_subscription(
            DiagnosticArray, "/diagnostics", on_diagnostics, QoSProfile(depth=100), raw=True
        )

    def _keeper(self, topic: str):
        def keep(data: bytes) -> None:
            now = time.time_ns()
            with self.lock:
                self.got.setdefault(topic, []).append((cdr_stamp_ns(data), now, len(data)))

        return keep

    def since(self, topic: str, t_ns: int) -> list[tuple[int, int, int]]:
        with self.lock:
            return [m for m in self.got.get(topic, []) if m[1] >= t_ns]

    def last_output(self, t_ns: int) -> int:
        """The latest receipt of a decision output (human grasp, selected grasp, trajectory) since
        ``t_ns``, or ``t_ns``."""
        with self.lock:
            return max(
                [
                    r
                    for topic, got in self.got.items()
                    if "grasp" in topic or "trajectory" in topic
                    for _, r, _ in got
                    if r >= t_ns
                ],
                default=t_ns,
            )

    def count(self, node: str, key: str) -> int:
        with self.lock:
            return self.counts.get(node, {}).get(f"count.{key}", 0)


class Wire:
    """The veth's counters, read every ``SAMPLE`` s from the planner host's end (its /sys, as
    ``ip netns exec`` mounts it): rx is camera -> planner."""

    def __init__(self, device: str) -> None:
        self.path = Path(f"/sys/class/net/{device}/statistics")
        self.samples: list[tuple[int, int, int]] = []  # (time ns, camera -> planner, planner -> camera)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _read(self, name: str) -> int:
        return int((self.path / name).read_text())

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((time.time_ns(), self._read("rx_bytes"), self._read("tx_bytes")))
            time.sleep(SAMPLE)

    def rate(self, t0: int, t1: int) -> tuple[float, float]:
        """Bytes per second each way between the samples nearest ``t0`` and ``t1`` [ns]."""
        s = np.array(self.samples, dtype=np.int64)
        a, b = (int(np.abs(s[:, 0] - t).argmin()) for t in (t0, t1))
        dt = max(s[b, 0] - s[a, 0], 1) / 1e9
        return (s[b, 1] - s[a, 1]) / dt, (s[b, 2] - s[a, 2]) / dt

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


def measure(args: argparse.Namespace, cell) -> dict:
    """Start the graph (split across ``cell``, or on this host), play ``args.passes`` lifts,
    return what was received."""
    import rclpy
    from bench_graph import wait_idle, wait_until
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    procs = Processes()
    params = [ROOT / "config" / "loadshare.yaml", *cell_params(args.bag)]
    rclpy.init()
    node = rclpy.create_node("bench_two_hosts")
    rec = Recorder(node, args.raw)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    wire = Wire(cell.planner.device) if args.inside is not None else None
    probe_file = Path(f"/tmp/bench_two_hosts_probe_{os.getpid()}.json")
    passes = []
    load = os.getloadavg()[0]
    try:
        start_nodes(cell, procs, params, [], quiet=not args.verbose)
        procs.start("probe", cell.camera.command([sys.executable, __file__, "--probe", str(probe_file)]))
        names = {n.executable for n in NODES}

        def up() -> bool:
            on_graph = {n for n, ns in node.get_node_names_and_namespaces() if ns == NAMESPACE}
            return names <= on_graph and node.count_publishers(TARGET) > 0

        if not wait_until(up, 60, 0.1):
            raise SystemExit(f"the graph did not come up: {procs.exited()}")
        wait_idle(procs, timeout=60)
        here = next(
            host_id(i.endpoint_gid)
            for i in node.get_subscriptions_info_by_topic(TARGET)
            if i.node_name == node.get_name()
        )
        resets = {n: node.create_client(Trigger, f"{NAMESPACE}/{n}/reset") for n in names}
        udp_before = udp_counters()
        idle_from = time.time_ns()
        time.sleep(2.0)  # the veth with the graph up and idle: discovery alone
        idle = wire.rate(idle_from, time.time_ns()) if wire else None
        ends: list[dict] = []
        for k in range(args.passes):
            for name, client in resets.items():
                if not client.wait_for_service(timeout_sec=10):
                    raise SystemExit(f"{name}'s ~/reset is not there")
                done = client.call_async(Trigger.Request())
                if not wait_until(done.done, 10.0, 0.01):
                    raise SystemExit(f"{name}'s ~/reset did not answer")
            time.sleep(0.5)
            sent_before = rec.count("cloud_filter", "targets")
            took_before = rec.count("human_grasp_detector", "clouds")
            t0 = time.time_ns()
            player = procs.start(
                f"bag_player {k}",
                cell.camera.command(player_command(args.bag, 1.0, lossless=False, restamp=True)),
                quiet=not args.verbose,
            )
            while player.poll() is None:
                if not ends:
                    ends = endpoints(node, CAMERA_TOPIC, here)
                time.sleep(0.02)
            played = time.time_ns()
            # the pass's decision, then no more outputs for QUIET s (a later replan is part of it)
            wait_until(lambda t0=t0: rec.since(f"{NAMESPACE}/joint_trajectory", t0), DECIDE, 0.05)
            wait_until(lambda t0=t0: time.time_ns() - rec.last_output(t0) > QUIET * 1e9, DECIDE, 0.05)
            targets = rec.since(TARGET, t0)
            stamps = [m[0] for m in targets]
            first, last = (min(stamps), max(stamps)) if stamps else (t0, played)
            passes.append(
                {
                    "t0": t0,
                    "sent_targets": rec.count("cloud_filter", "targets") - sent_before,
                    "detector_took": rec.count("human_grasp_detector", "clouds") - took_before,
                    "stream": (first, last),
                    "wire": wire.rate(first, last) if wire else None,
                }
            )
        time.sleep(0.5)
        udp = {k: v - udp_before[k] for k, v in udp_counters().items()}
        return {
            "rec": rec,
            "udp": udp,
            "passes": passes,
            "idle": idle,
            "ends": ends,
            "probe_file": probe_file,
            "target_ends": endpoints(node, TARGET, here),
            "load": load,
        }
    finally:
        if wire:
            wire.stop()
        procs.stop()
        executor.shutdown()
        spinner.join(timeout=5)
        node.destroy_node()
        rclpy.try_shutdown()


def report(args: argparse.Namespace, out: dict) -> None:
    rec, passes = out["rec"], out["passes"]
    probe = (
        {int(k): v for k, v in json.loads(out["probe_file"].read_text()).items()}
        if out["probe_file"].is_file()
        else {}
    )
    out["probe_file"].unlink(missing_ok=True)
    frames = sum(t.count for t in BagReader(args.bag).info.topics if t.name == CAMERA_TOPIC)
    where = "one host (shared memory)" if args.one_host else "two hosts (UDP over a veth pair)"
    print(
        f"{args.bag.name}: {frames} VGA frames at 30 Hz, live QoS, fresh stamps, {len(passes)} passes, "
        f"{where}; load average before {out['load']:.2f} (other work on the machine skews every figure)"
    )
    t0 = passes[0]["t0"]
    sent = {
        TARGET: sum(p["sent_targets"] for p in passes),
        PLANE: sum(p["sent_targets"] for p in passes),
        CAMERA_TOPIC: frames * len(passes),
        "/diagnostics": None,
    }
    qos = {
        TARGET: "best effort, keep last 2",
        PLANE: "reliable, transient local, 1",
        "/diagnostics": "reliable, volatile, 10",
        CAMERA_TOPIC: "best effort, keep last 2",
    }
    print(
        f"{'topic (camera -> planner)':28s} {'QoS':30s} {'sent':>5s} {'recv':>5s} {'lost':>5s} "
        f"{'bytes':>8s} {'latency p50 p99 [ms]':>21s} {'after camera host':>18s}"
    )
    for topic in (TARGET, PLANE, "/diagnostics", *([CAMERA_TOPIC] if args.raw else [])):
        got = rec.since(topic, t0)
        latency = [(r - s) / 1e6 for s, r, _ in got]
        size = int(np.median([b for *_, b in got])) if got else 0
        wire = [(r - probe[s]) / 1e6 for s, r, _ in got if topic == TARGET and s in probe]
        n = sent[topic]
        lost = "-" if n is None else f"{n - len(got)}"
        print(
            f"{topic:28s} {qos[topic]:30s} {'-' if n is None else n:>5} {len(got):5d} {lost:>5s} {size:8d} "
            f"{percentiles(latency):>21s} {percentiles(wire) if wire else '':>18s}"
        )
    took = sum(p["detector_took"] for p in passes)
    print(
        f"targets human_grasp_detector processed: {took} of {sent[TARGET]} (its own queue of 2 drops the "
        f"rest while it is busy); cloud_filter made {sent[TARGET]} of {frames * len(passes)} frames"
    )
    if rec.filter_ms:
        print(f"cloud_filter's callback: median {np.median(rec.filter_ms):.1f} ms (in the latency above)")
    if not args.one_host:
        rates = np.array([p["wire"] for p in passes])
        copies = sum(e["host"] == "planner" and e["kind"] == "subscription" for e in out["target_ends"])
        print(
            f"veth while streaming: camera -> planner {np.median(rates[:, 0]) / 1e6:.2f} MB/s, planner -> "
            f"camera {np.median(rates[:, 1]) / 1e3:.0f} kB/s (median of passes; {copies} planner-host "
            f"subscriptions of target_cloud, each sent its own copy); idle (discovery alone): "
            f"{out['idle'][0] / 1e3:.1f} and {out['idle'][1] / 1e3:.1f} kB/s"
        )
        udp = out["udp"]
        print(
            f"UDP on the planner host: {udp['InDatagrams']} datagrams received, {udp['RcvbufErrors']} "
            f"dropped for a full socket receive buffer (a process that was not scheduled in time)"
        )
        planner = [e for e in out["ends"] if e["host"] == "planner"]
        print(
            f"{CAMERA_TOPIC} endpoints on the planner host: "
            + (", ".join(f"{e['node']} {e['kind']}" for e in planner) or "none")
        )
    decision = {"selected_grasp": [], "joint_trajectory": []}
    for k, p in enumerate(passes):
        end = passes[k + 1]["t0"] if k + 1 < len(passes) else time.time_ns()
        grasps = [m for m in rec.since(f"{NAMESPACE}/human_grasp", p["t0"]) if m[1] < end]
        if not grasps:
            continue
        grasped = grasps[0][0]  # the stamp of the frame that completed the human grasp
        for topic in decision:
            outs = [m for m in rec.since(f"{NAMESPACE}/{topic}", p["t0"]) if m[1] < end]
            if outs:
                decision[topic].append((outs[0][1] - grasped) / 1e6)
    line = "; ".join(
        f"{t} median {np.median(v):.0f} ms, max {max(v):.0f} ({len(v)} of {len(passes)} passes)"
        if v
        else f"{t} never"
        for t, v in decision.items()
    )
    print(f"human grasp's frame -> {line}")
    target = rec.since(TARGET, t0)
    lat = [(r - s) / 1e6 for s, r, _ in target]
    lost = sent[TARGET] - len(target)
    print(
        f"summary: {where}: target_cloud {lost} of {sent[TARGET]} lost, "
        f"p50 {np.percentile(lat, 50):.1f} ms, p99 {np.percentile(lat, 99):.1f} ms"
        + (
            f", veth {np.median(np.array([p['wire'] for p in passes])[:, 0]) / 1e6:.2f} MB/s"
            if not args.one_host
            else ""
        )
        + (
            f", decision (joint_trajectory) {np.median(decision['joint_trajectory']):.0f} ms"
            if decision["joint_trajectory"]
            else ""
        )
    )


def interrupt(signum, frame) -> None:
    """SIGTERM as Ctrl-C: leave through the ``with``, which deletes the cell."""
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag", type=Path, default=ROOT / "bags" / "box")
    parser.add_argument("--passes", type=int, default=5)
    parser.add_argument(
        "--raw", action="store_true", help="also subscribe the raw camera cloud from the planner host"
    )
    parser.add_argument("--one-host", action="store_true", help="everything on this host, for comparison")
    parser.add_argument("--verbose", action="store_true", help="show the nodes' logs")
    parser.add_argument("--inside", type=int, help=argparse.SUPPRESS)  # the cell's slot, on its planner host
    parser.add_argument("--probe", type=Path, help=argparse.SUPPRESS)  # the camera host's listener
    args = parser.parse_args(argv)
    args.bag = args.bag.resolve()
    if args.probe is not None:
        return probe(args.probe)
    if args.one_host:
        os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config" / "fastdds_shm.xml"))
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        same = SimpleNamespace(command=lambda cmd: cmd)
        report(args, measure(args, SimpleNamespace(camera=same, planner=same)))
        return 0
    if args.inside is not None:
        report(args, measure(args, Cell.attach(args.inside)))
        return 0
    reason = unavailable()
    if reason:
        raise SystemExit(f"cannot build the two-host cell: {reason}")
    signal.signal(signal.SIGTERM, interrupt)
    with Cell() as cell:
        inside = [sys.executable, __file__, "--inside", str(cell.slot), *argv]
        return subprocess.call(cell.planner.command(inside))


if __name__ == "__main__":
    sys.exit(main())
