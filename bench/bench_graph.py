"""Latency of the whole graph: a VGA recording published at 30 Hz into the five nodes, each in
its own process over Fast DDS shared memory.

After every node has started and the connection is warmed up (until ``WARMUP`` frames in a
row came back as targets), per frame: the time from a cloud's publication to the
``target_cloud`` cloud_filter made of it (matched by header stamp), p50 and p95, and the frames
that produced none (dropped). Then the time
from the first frame in which the hand is on the object (ground truth) to ``ranked_grasps`` and
to ``joint_trajectory``. Targets (issue 7): cloud_filter keeps up with 30 Hz without dropping;
ranking and trajectory within 300 ms of the grasp being stable.

    python bench/bench_graph.py [--bag bags/table_pose1] [--repeat 3] [--nodes cloud_filter ...]
                                [--queue 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from collections.abc import Callable, Container
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config" / "fastdds_shm.xml"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", "61")

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from loadshare_ros.core.rosbag import BagReader, restamped  # noqa: E402
from loadshare_ros.graph import cell_params, node_command  # noqa: E402
from loadshare_ros.node_table import CAMERA_TOPIC, NAMESPACE, NODES  # noqa: E402
from loadshare_ros.nodes.common import LATCHED_QOS, SENSOR_QOS  # noqa: E402
from loadshare_ros.nodes.conversions import cdr_stamp_ns  # noqa: E402
from loadshare_ros.processes import Processes  # noqa: E402

WARMUP = 5  # warm-up frames in a row whose targets must come back before the measured ones
WARMUP_MAX = 90  # [frames] at most (3 s)


def cpu_seconds(procs: Processes) -> dict[str, float]:
    """CPU time (user + system) each node process has used so far [s].

    Raises:
        SystemExit: a node has died (its exit code and the end of its log).
    """
    try:
        return {name: sum(psutil.Process(proc.pid).cpu_times()[:2]) for name, proc in procs.procs}
    except psutil.NoSuchProcess:
        raise SystemExit(f"a node died: {procs.exited()}") from None


def rss_kb(pid: int, field: str = "VmRSS") -> int:
    """A memory figure of /proc/<pid>/status [kB]: VmRSS, or its parts RssAnon (the process's own
    memory), RssFile (mapped files: libraries) and RssShmem (shared memory: Fast DDS's segments,
    its peers' included, resident once read)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def steal_seconds() -> float:
    """CPU time the hypervisor gave other guests while this (virtual) machine wanted it, summed
    over its cores [s] (/proc/stat; 0 where there is none)."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def wait_until(predicate, timeout: float, step: float) -> bool:
    """Poll ``predicate`` every ``step`` seconds until it is true or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= deadline:
            return False
        time.sleep(step)
    return True


def wait_idle(procs: Processes, timeout: float, window: float = 0.5, busy: float = 0.05) -> float:
    """Wait until the node processes have finished starting (their CPU use over ``window`` below
    ``busy`` of one core: the arm executor loads the robot and its IK table for seconds); the
    seconds waited. The benchmark measures the graph running, not starting."""
    start = time.monotonic()
    while time.monotonic() < start + timeout:
        before = sum(cpu_seconds(procs).values())
        time.sleep(window)
        if sum(cpu_seconds(procs).values()) - before < busy * window:
            break
    return time.monotonic() - start


def warm_up(pub, frame: Callable[[int], bytes], received: Container[int]) -> int:
    """Warm the camera -> target_cloud connection up; returns the frames it took.

    The first frames of a new connection can be lost, to an idle listener as well, and the first
    publication of a target can take 300 ms, while the transport sets up: a live camera has
    streamed long before. ``frame(i)`` (i = 0, 1, ...) is published at 30 Hz until ``WARMUP``
    frames in a row came back as targets (their stamps in ``received``), at most ``WARMUP_MAX``.
    """
    warm: list[int] = []
    for i in range(WARMUP_MAX):
        data = frame(i)
        warm.append(cdr_stamp_ns(data))
        pub.publish(data)
        time.sleep(1.0 / 30.0)
        # the newest frame's target is still on its way
        if len(warm) > WARMUP and all(s in received for s in warm[-WARMUP - 1 : -1]):
            break
    wait_until(lambda: warm[-1] in received, 2.0, 0.01)  # the last one's target, then its diagnostic
    return len(warm)


def run_once(
    bag: Path,
    frames: list[bytes],
    touch: int,
    rate: float,
    nodes: tuple = NODES,
    queue: int = SENSOR_QOS.depth,
) -> dict:
    procs = Processes()
    params = [ROOT / "config" / "loadshare.yaml", *cell_params(bag)]
    for entry in nodes:
        # ROS 2's QoS override parameter, as a user would set it
        override = ["-p", f"qos_overrides.{CAMERA_TOPIC}.subscription.depth:={queue}"]
        procs.start(
            entry.executable,
            node_command(entry, params, override if entry.executable == "cloud_filter" else []),
        )
    node = rclpy.create_node("bench_graph")
    pub = node.create_publisher(PointCloud2, CAMERA_TOPIC, SENSOR_QOS)
    received: dict[int, float] = {}
    outputs: dict[str, float] = {}
    # raw: only the stamp is read, this process should cost what a camera driver would; a queue
    # of a run's frames: a target this process is slow to take is not counted as dropped
    targets = node.create_subscription(
        PointCloud2,
        "/loadshare/target_cloud",
        lambda data: received.setdefault(cdr_stamp_ns(data), time.perf_counter()),
        QoSProfile(depth=64, reliability=SENSOR_QOS.reliability, durability=SENSOR_QOS.durability),
        raw=True,
    )
    filter_counts: dict[str, int] = {}  # cloud_filter's own counters (/diagnostics)
    filter_ms: list[tuple[float, float]] = []  # its callback per target: (whole, publishing) [ms]

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith("/cloud_filter"):
                values = {kv.key: kv.value for kv in status.values}
                filter_counts.update({k: int(v) for k, v in values.items() if k.startswith("count.")})
                if "ms.publish" in values:
                    ms = [float(values[k]) for k in ("ms.convert", "ms.total", "ms.publish")]
                    filter_ms.append((sum(ms), ms[2]))

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 100)
    for topic, msg_type in (("ranked_grasps", PoseArray), ("joint_trajectory", JointTrajectory)):
        node.create_subscription(
            msg_type,
            f"/loadshare/{topic}",
            lambda m, t=topic: outputs.setdefault(t, time.perf_counter()),
            LATCHED_QOS,
        )
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        wanted = {n.executable for n in nodes}

        # matched both ways (a frame whose target finds no subscriber here is no drop)
        def matched() -> bool:
            names = {name for name, ns in node.get_node_names_and_namespaces() if ns == NAMESPACE}
            return pub.get_subscription_count() > 0 and targets.get_publisher_count() > 0 and wanted <= names

        wait_until(matched, 60, 0.1)
        reset = node.create_client(Trigger, f"{NAMESPACE}/human_grasp_detector/reset")
        if "human_grasp_detector" in wanted:
            reset.wait_for_service(timeout_sec=30)
        wait_idle(procs, timeout=60)  # every node up, matched and done starting
        # the first frame, stamped before the bag's (the object alone)
        first = cdr_stamp_ns(frames[0])
        warm = warm_up(
            pub, lambda i: restamped(frames[0], first - round((WARMUP_MAX - i) / 30.0 * 1e9)), received
        )
        if "human_grasp_detector" in wanted:
            # a long warm-up would latch the object on copies of one frame: forget it, so that every
            # run latches it on the bag's own frames
            done = reset.call_async(Trigger.Request())
            if not (wait_until(done.done, 10.0, 0.01) and done.result().success):
                raise RuntimeError("human_grasp_detector's ~/reset did not answer")
        time.sleep(0.3)
        # counted from here: the warm-up frames lost while the connection set up are no drop
        clouds_before = filter_counts.get("count.clouds", 0)
        del filter_ms[:]
        sent: dict[int, float] = {}
        late_ms = []  # how late each frame left here: a stalled publisher sends a burst
        cpu_before, steal_before = cpu_seconds(procs), steal_seconds()
        own_before = sum(psutil.Process().cpu_times()[:2])
        period = 1.0 / (30.0 * rate)
        start = time.perf_counter()
        for i, data in enumerate(frames):
            # one sleep to 1 ms before the frame is due, then short ones (each wakeup costs CPU)
            time.sleep(max(0.0, start + i * period - time.perf_counter() - 0.001))
            while time.perf_counter() < start + i * period:
                time.sleep(0.0002)
            sent[cdr_stamp_ns(data)] = time.perf_counter()
            late_ms.append(1e3 * (sent[cdr_stamp_ns(data)] - start - i * period))
            pub.publish(data)  # the recorded bytes, as bag_player sends them
        steal = steal_seconds() - steal_before
        touch_time = sent[cdr_stamp_ns(frames[touch])]
        # what each node used while the frames came (the planners: what the grasp's planning cost)
        cpu_after = cpu_seconds(procs)
        cpu_ms = {name: 1e3 * (cpu_after[name] - cpu_before[name]) / len(frames) for name in cpu_before}
        # this process too: it stands in for the camera driver, and shares the cores with the graph
        cpu_ms["(this publisher)"] = 1e3 * (sum(psutil.Process().cpu_times()[:2]) - own_before) / len(frames)
        wait_until(lambda: len(outputs) >= 2, 30 if "arm_executor" in wanted else 0, 0.05)
        time.sleep(0.5)
        latency = np.array([received[s] - t for s, t in sent.items() if s in received])
        missed = [i for i, s in enumerate(sent) if s not in received]
        return {
            "latency_ms": latency * 1e3,
            "dropped": len(missed),
            "missed": missed,
            "sent": len(sent),
            "cpu_ms": cpu_ms,
            "warmup": warm,
            "filter_clouds": filter_counts.get("count.clouds", 0) - clouds_before,
            "filter_ms": filter_ms,
            "late_ms": late_ms,
            "steal_s": steal,
            **{f"{k}_ms": (v - touch_time) * 1e3 for k, v in outputs.items()},
        }
    finally:
        executor.shutdown()
        spinner.join(timeout=5)
        node.destroy_node()
        procs.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag", type=Path, default=ROOT / "bags" / "table_pose1")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--rate", type=float, default=1.0)
    parser.add_argument(
        "--queue",
        type=int,
        default=SENSOR_QOS.depth,
        help="cloud_filter's camera queue (its QoS override parameter)",
    )
    parser.add_argument(
        "--nodes",
        nargs="+",
        choices=[n.executable for n in NODES],
        default=[n.executable for n in NODES],
        help="start only these nodes",
    )
    args = parser.parse_args()
    nodes = tuple(n for n in NODES if n.executable in args.nodes)
    truth = json.loads(args.bag.with_name(args.bag.name + ".ground_truth.json").read_text())
    frames = [data for _, _, data in BagReader(args.bag).messages([CAMERA_TOPIC])]
    touch = int(truth["frames"]["touch"])
    rclpy.init()
    runs = []
    try:
        for _ in range(args.repeat):
            runs.append(run_once(args.bag, frames, touch, args.rate, nodes=nodes, queue=args.queue))
    finally:
        rclpy.try_shutdown()
    latency = np.concatenate([r["latency_ms"] for r in runs])
    dropped = sum(r["dropped"] for r in runs)
    sent = sum(r["sent"] for r in runs)
    print(f"{args.bag.name}: {len(frames)} VGA frames at {30 * args.rate:.0f} Hz, {args.repeat} runs")
    print(
        f"cloud -> target_cloud: p50 {np.median(latency):.1f} ms, p95 {np.percentile(latency, 95):.1f} ms, "
        f"dropped {dropped} of {sent}"
    )
    print("frames dropped per run (index in the bag): " + "; ".join(str(r["missed"]) for r in runs))
    print(
        "warm-up frames per run: "
        + ", ".join(str(r["warmup"]) for r in runs)
        + (
            f" (at most {WARMUP_MAX}: a run that reached it never had {WARMUP} in a row back)"
            if any(r["warmup"] == WARMUP_MAX for r in runs)
            else ""
        )
    )
    late = [[i for i, ms in enumerate(r["late_ms"]) if ms > 1000.0 / (30 * args.rate)] for r in runs]
    print(
        "frames this publisher sent more than a period late (a burst) per run: "
        + "; ".join(map(str, late))
        + f"; latest {max(max(r['late_ms']) for r in runs):.0f} ms"
    )
    print(
        "CPU stolen by the hypervisor while streaming per run [ms]: "
        + ", ".join(f"{1e3 * r['steal_s']:.0f}" for r in runs)
    )
    print(
        f"clouds cloud_filter received: {sum(r['filter_clouds'] for r in runs)} of {sent} (the rest "
        f"replaced in its queue of {args.queue} while it was busy, or lost in transport)"
    )
    callbacks = np.array([ms for r in runs for ms in r["filter_ms"]]).reshape(-1, 2)
    if len(callbacks):
        print(
            f"cloud_filter's callback: median {np.median(callbacks[:, 0]):.1f} ms (publishing in "
            f"it {np.median(callbacks[:, 1]):.1f} ms)"
        )
    print(
        "cloud_filter's slowest callback per run (publishing in it) [ms]: "
        + "; ".join(
            "{:.0f} ({:.0f}) at target {}".format(
                *max(r["filter_ms"]), r["filter_ms"].index(max(r["filter_ms"]))
            )
            for r in runs
            if r["filter_ms"]
        )
    )
    for key in ("ranked_grasps_ms", "joint_trajectory_ms"):
        values = [r[key] for r in runs if key in r]
        label = key[:-3]
        print(
            f"hand on the object (frame {touch}) -> {label}: "
            + (f"median {np.median(values):.0f} ms over {len(values)} runs" if values else "never")
        )
    cpu = {name: np.median([r["cpu_ms"][name] for r in runs]) for name in runs[0]["cpu_ms"]}
    print(
        "CPU per frame while streaming (median of runs): "
        + ", ".join(f"{name} {ms:.1f} ms" for name, ms in cpu.items())
    )
    period = 1000.0 / (30 * args.rate)
    # keeping up is throughput: a frame's latency may pass a period (transport, a frame waiting in
    # the queue) as long as cloud_filter's work per frame fits in one
    if "cloud_filter" in cpu:
        print(
            f"ratio cloud_filter's CPU per frame / frame period: {cpu['cloud_filter'] / period:.2f} (>= 1 "
            f"cannot keep up with {30 * args.rate:.0f} Hz; below, the other processes' share of the "
            f"cores decides); p95 latency / frame period: {np.percentile(latency, 95) / period:.2f}"
        )


if __name__ == "__main__":
    main()
