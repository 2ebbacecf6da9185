"""Soak: the whole graph at 30 Hz for 30 minutes, the human grasping and releasing every 20 s.

A population scene (per-frame noise) is recorded once: frames of the object alone and frames
with the hand on it. They stream into the five node processes as a live driver sends them (best
effort, stamped when published). Every lift starts with ``~/reset`` of the detector and the
planners, then half a lift of the object alone (cycled frames: the detector latches it), then
half a lift held (the hand's frames). Per window of the run: frames sent and dropped (no
target_cloud came back), cloud -> target_cloud latency p50 and p99, lifts decided (a
selected_grasp arrived while the object was held) of lifts started, each node's RSS and the
part of it that is shared memory (medians of the window's samples, one every 10 s, after a burst
that fills the bounded buffers: ``fill_buffers``), each process's CPU per frame, the share of the
machine's CPU the hypervisor stole (steal time), and the UDP datagrams sent per frame (a few
while the clouds go over shared memory). Targets: every lift decided, each node's own memory
(RSS less shared memory: ``own_growth``) within 5% of the first window's afterwards, no frame
dropped (bench_graph.py: 0 of 3,000, counted after the same warm-up). Last line: the growth of
own memory and of RSS, and the drop rate.

    python bench/bench_soak.py [--minutes 30] [--window 5] [--lift 20] [--seed 515]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rclpy  # noqa: E402
from bench_graph import (  # noqa: E402 (sets DDS env)
    ROOT,
    cpu_seconds,
    rss_kb,
    steal_seconds,
    wait_idle,
    wait_until,
    warm_up,
)
from bench_two_hosts import udp_counters  # noqa: E402
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from loadshare_ros.core.rosbag import BagReader, restamped  # noqa: E402
from loadshare_ros.graph import cell_params, node_command  # noqa: E402
from loadshare_ros.node_table import CAMERA_TOPIC, NAMESPACE, NODES  # noqa: E402
from loadshare_ros.nodes.common import LATCHED_QOS, SENSOR_QOS  # noqa: E402
from loadshare_ros.nodes.conversions import cdr_stamp_ns  # noqa: E402
from loadshare_ros.processes import Processes  # noqa: E402
from loadshare_ros.sim.make_scene_bag import record_random_scene  # noqa: E402

RATE = 30.0  # [Hz]
BURST = 90  # frames back to back before the first window (fill_buffers)
RESET = ("human_grasp_detector", "ega_preplanner", "qp_postplanner", "arm_executor")
# a lift's outputs in the graph's order: the first one missing names where an undecided lift stopped
STAGES = {
    "object_cog": PointStamped,
    "human_grasp": PointStamped,
    "grasp_candidates": PoseArray,
    "ranked_grasps": PoseArray,
    "selected_grasp": PoseStamped,
}


def scene_frames(seed: int, folder: Path) -> tuple[Path, list[bytes], list[bytes]]:
    """A population scene's recording: (bag, serialized frames of the object alone, with the hand)."""
    bag, truth = record_random_scene(seed, folder, alone=30, hold=30)
    frames = [data for _, _, data in BagReader(bag).messages([CAMERA_TOPIC])]
    return bag, frames[: truth["frames"]["alone"][1]], frames[truth["frames"]["touch"] :]


def stamped_now(data: bytes) -> tuple[bytes, int]:
    """A serialized message stamped with the wall clock, as a live driver stamps it."""
    now = time.time_ns()
    return restamped(data, now), now


class Streamer:
    """The graph's processes and a driver-like node: publishes, resets, records what comes back."""

    def __init__(self, bag: Path) -> None:
        self.procs = Processes()
        params = [ROOT / "config" / "loadshare.yaml", *cell_params(bag)]
        for entry in NODES:
            self.procs.start(entry.executable, node_command(entry, params, []))
        self.node = rclpy.create_node("bench_soak")
        self.pub = self.node.create_publisher(PointCloud2, CAMERA_TOPIC, SENSOR_QOS)
        self.received: dict[int, float] = {}  # target_cloud stamp -> receipt [perf_counter]
        # receipts [perf_counter] of each stage's output, in the graph's order
        self.outputs: dict[str, list[float]] = {t: [] for t in STAGES}
        qos = QoSProfile(depth=64, reliability=SENSOR_QOS.reliability, durability=SENSOR_QOS.durability)
        self.targets = self.node.create_subscription(
            PointCloud2,
            f"{NAMESPACE}/target_cloud",
            lambda data: self.received.setdefault(cdr_stamp_ns(data), time.perf_counter()),
            qos,
            raw=True,
        )
        for topic, msg_type in STAGES.items():
            self.node.create_subscription(
                msg_type,
                f"{NAMESPACE}/{topic}",
                lambda _, t=topic: self.outputs[t].append(time.perf_counter()),
                LATCHED_QOS,
            )
        self.resets = {n: self.node.create_client(Trigger, f"{NAMESPACE}/{n}/reset") for n in RESET}
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.spinner = threading.Thread(target=self.executor.spin, daemon=True)
        self.spinner.start()

    def wait_ready(self) -> None:
        names = {n.executable for n in NODES}

        def matched() -> bool:
            up = {name for name, ns in self.node.get_node_names_and_namespaces() if ns == NAMESPACE}
            return (
                self.pub.get_subscription_count() > 0
                and self.targets.get_publisher_count() > 0
                and names <= up
                and all(c.service_is_ready() for c in self.resets.values())
            )

        if not wait_until(matched, 60, 0.1):
            raise SystemExit(f"the graph did not come up: {self.procs.exited()}")
        wait_idle(self.procs, timeout=60)

    def reset(self) -> None:
        calls = [c.call_async(Trigger.Request()) for c in self.resets.values()]
        if not wait_until(lambda: all(f.done() for f in calls), 10.0, 0.01):
            raise SystemExit("a node's ~/reset did not answer")

    def memory_mb(self) -> tuple[dict[str, float], dict[str, float]]:
        """Each node's RSS and the part of it that is shared memory [MB]."""
        try:
            return (
                {n: psutil.Process(p.pid).memory_info().rss / 2**20 for n, p in self.procs.procs},
                {n: rss_kb(p.pid, "RssShmem") / 1024 for n, p in self.procs.procs},
            )
        except psutil.NoSuchProcess:
            raise SystemExit(f"a node died: {self.procs.exited()}") from None

    def close(self) -> None:
        self.executor.shutdown()
        self.spinner.join(timeout=5)
        self.node.destroy_node()
        self.procs.stop()


def soak(minutes: float, window: float, lift: float, seed: int) -> list[dict]:
    """Stream lifts for ``minutes``; one dict of figures per window of ``window`` minutes. The
    connection is warmed up first as bench_graph warms it up (those frames are not counted; the
    first window's ``warmup`` says how many it took)."""
    with tempfile.TemporaryDirectory(prefix="bench_soak_") as tmp:
        bag, alone, held = scene_frames(seed, Path(tmp))
        stream = Streamer(bag)
        try:
            stream.wait_ready()
            warm = warm_up(stream.pub, lambda i: stamped_now(alone[i % len(alone)])[0], stream.received)
            fill_buffers(stream, alone)
            windows = _stream_lifts(stream, alone, held, minutes, window, lift)
            windows[0]["warmup"] = warm
            return windows
        finally:
            stream.close()


def fill_buffers(stream: Streamer, frames: list[bytes], count: int = BURST) -> None:
    """Publish ``count`` frames back to back, then wait for the graph to settle: the bounded
    buffers that a backlog fills (the shared-memory segments' sample buffers, the middleware's
    pools behind a subscription's queue) reach their size before the first window, as a live
    camera's graph meets its first backlog within seconds. Without it, a backlog mid-run (two
    busy loops beside the graph) raised cloud_filter's RSS by 38 MB for good (twice), 28 MB of it
    shared memory; after it, backlogs of 64 and 116 dropped frames added nothing. The frames
    are not counted."""
    for i in range(count):
        stream.pub.publish(stamped_now(frames[i % len(frames)])[0])
    time.sleep(1.0)
    wait_idle(stream.procs, timeout=30)


def _stream_lifts(
    stream: Streamer, alone: list[bytes], held: list[bytes], minutes: float, window: float, lift: float
) -> list[dict]:
    per_lift, period = round(lift * RATE), 1.0 / RATE
    sent: list[tuple[int, float, int]] = []  # (stamp, sent at, window)
    lifts: list[tuple[int, float, float, float]] = []  # (window, reset, held from, ended) [perf_counter]
    usage: dict[int, list[Usage]] = {}  # window -> its samples
    start = time.perf_counter()

    last = max(0, int(np.ceil(minutes / window)) - 1)

    def window_of(t: float) -> int:  # the frames sent after the run's end count in its last window
        return min(last, int((t - start) // (60.0 * window)))

    k, sample_at = 0, start
    while time.perf_counter() - start < 60.0 * minutes:
        stream.reset()
        hand_at = reset_at = time.perf_counter()
        for i in range(per_lift):
            frames = alone if i < per_lift // 2 else held
            data, stamp = stamped_now(frames[i % len(frames)])
            time.sleep(max(0.0, start + k * period - time.perf_counter()))
            now = time.perf_counter()
            hand_at = now if i == per_lift // 2 else hand_at
            stream.pub.publish(data)
            sent.append((stamp, now, window_of(now)))
            k += 1
            if now >= sample_at:  # every 10 s
                usage.setdefault(window_of(now), []).append(Usage.sample(now, k, stream))
                sample_at = now + 10.0
        lifts.append((window_of(hand_at), reset_at, hand_at, time.perf_counter()))
    time.sleep(1.0)  # the last targets and decision on their way
    return _windows(sent, lifts, usage, stream)


def _windows(sent, lifts, usage, stream: Streamer) -> list[dict]:
    out = []
    for w in range(max(s[2] for s in sent) + 1):
        mine = [(stamp, t) for stamp, t, win in sent if win == w]
        latency = np.array([stream.received[s] - t for s, t in mine if s in stream.received]) * 1e3
        started = [(r, a, b) for win, r, a, b in lifts if win == w]
        # from the hand's first frame to the lift's decision (None: none before the next lift)
        delays = [
            next((d - a for d in stream.outputs["selected_grasp"] if a <= d <= b + 0.5), None)
            for _, a, b in started
        ]
        missing = [
            f"lift {lifts.index((w, r, a, b)) + 1}: {_first_missing(stream.outputs, r, b + 0.5)}"
            for (r, a, b), d in zip(started, delays)
            if d is None
        ]
        out.append(
            {
                "window": w,
                "sent": len(mine),
                "dropped": len(mine) - len(latency),
                "p50_ms": float(np.median(latency)) if len(latency) else float("nan"),
                "p99_ms": float(np.percentile(latency, 99)) if len(latency) else float("nan"),
                "lifts": len(started),
                "decided": sum(d is not None for d in delays),
                "decision_s": [d for d in delays if d is not None],
                "missing": missing,
                **Usage.between(usage.get(w, [])),
            }
        )
    return out


@dataclasses.dataclass(frozen=True)
class Usage:
    """Sampled while streaming: each node's RSS and its shared memory [MB]; CPU used so far per
    node process and this one [s], the hypervisor's steal time [s], and this network namespace's
    UDP datagrams sent and receive buffer overflows (a VGA cloud over UDP is some 75 datagrams:
    a run whose clouds left shared memory shows), at a time [perf_counter] and a count of frames
    sent."""

    time: float
    frames: int
    rss_mb: dict[str, float]
    shm_mb: dict[str, float]
    cpu: dict[str, float]
    steal: float
    udp: tuple[int, int]

    @classmethod
    def sample(cls, now: float, frames: int, stream: Streamer) -> Usage:
        cpu = {**cpu_seconds(stream.procs), "(this)": sum(psutil.Process().cpu_times()[:2])}
        udp = udp_counters()
        rss, shm = stream.memory_mb()
        return cls(now, frames, rss, shm, cpu, steal_seconds(), (udp["OutDatagrams"], udp["RcvbufErrors"]))

    @staticmethod
    def between(samples: list[Usage]) -> dict:
        """A window's RSS per node, the median of its samples (``rss_mb``: one sample can land
        while a cloud is in flight, its 4.9 MB message and its points in cloud_filter, and a
        leak moves the median too), the same of its shared memory (``shm_mb``) and of the rest
        (``own_mb``), and between its first and last
        samples: CPU per frame sent [ms] per process (``cpu_ms``), the share of the machine's
        CPU (all its cores) stolen (``stolen``), UDP datagrams sent and receive buffer
        overflows per frame (``udp``)."""
        names = samples[-1].rss_mb if samples else {}

        def median(mb) -> dict[str, float]:
            return {n: float(np.median([mb(s, n) for s in samples])) for n in names}

        rss = {
            "rss_mb": median(lambda s, n: s.rss_mb[n]),
            "shm_mb": median(lambda s, n: s.shm_mb[n]),
            "own_mb": median(lambda s, n: s.rss_mb[n] - s.shm_mb[n]),
        }
        if len(samples) < 2 or samples[-1].frames == samples[0].frames:
            return {**rss, "cpu_ms": {}, "stolen": float("nan"), "udp": (float("nan"), float("nan"))}
        a, b = samples[0], samples[-1]
        frames = b.frames - a.frames
        return {
            **rss,
            "cpu_ms": {n: 1e3 * (b.cpu[n] - a.cpu[n]) / frames for n in a.cpu},
            "stolen": (b.steal - a.steal) / (b.time - a.time) / (os.cpu_count() or 1),
            "udp": tuple((y - x) / frames for x, y in zip(a.udp, b.udp)),
        }


def _first_missing(outputs: dict[str, list[float]], since: float, until: float) -> str:
    """The first of a lift's outputs that did not come between ``since`` and ``until``."""
    for topic, times in outputs.items():
        if not any(since <= t <= until for t in times):
            return topic
    return "selected_grasp (only before the hand)"


def growth(windows: list[dict], key: str) -> float:
    """The largest growth of a node's memory ``key`` after the first window, relative to it."""
    first = windows[0][key]
    later = [w[key] for w in windows[1:] if w[key]]
    return max((r[n] / first[n] - 1.0 for r in later for n in first if n in r), default=0.0)


def own_growth(windows: list[dict]) -> float:
    """The growth that tells a leak: of RSS less shared memory. A node's RSS also holds the
    pages it has read of each publisher's segment (64 MB each, config/fastdds_shm.xml). A
    backlog makes the publisher hand out buffers at new places in its segment, so the reader's
    RSS steps up by up to the segment's size, although the memory is the publisher's, bounded
    and shared."""
    return growth(windows, "own_mb")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--window", type=float, default=5.0, help="window of the figures [min]")
    parser.add_argument("--lift", type=float, default=20.0, help="a lift's period [s]: alone, then held")
    parser.add_argument("--seed", type=int, default=515, help="the population scene (a box)")
    args = parser.parse_args(argv)
    rclpy.init()
    try:
        windows = soak(args.minutes, args.window, args.lift, args.seed)
    finally:
        rclpy.try_shutdown()
    names = list(windows[0]["rss_mb"])
    print(
        f"{args.minutes:g} min at {RATE:.0f} Hz, a lift every {args.lift:g} s, seed {args.seed}; "
        f"connection warmed up in {windows[0]['warmup']} frames (not counted, as in bench_graph)"
    )
    print(
        f"{'window':>6s} {'sent':>6s} {'dropped':>7s} {'p50 ms':>7s} {'p99 ms':>7s} {'decided':>8s} "
        f"{'stolen':>6s}  " + " ".join(f"{n[:12]:>12s}" for n in names) + "  (RSS / own MB)"
    )
    for w in windows:
        print(
            f"{w['window']:>6d} {w['sent']:>6d} {w['dropped']:>7d} {w['p50_ms']:>7.1f} {w['p99_ms']:>7.1f} "
            f"{w['decided']:>3d}/{w['lifts']:<4d} {w['stolen']:>6.1%}  "
            + " ".join(
                f"{w['rss_mb'].get(n, float('nan')):>6.0f} / {w['own_mb'].get(n, float('nan')):<3.0f}"
                for n in names
            )
        )
    cpu_names = list(windows[0]["cpu_ms"])
    print(
        f"{'window':>6s}  "
        + " ".join(f"{n[:12]:>12s}" for n in cpu_names)
        + "  (CPU ms per frame)  UDP datagrams sent, receive overflows per frame"
    )
    for w in windows:
        print(
            f"{w['window']:>6d}  "
            + " ".join(f"{w['cpu_ms'].get(n, float('nan')):>12.1f}" for n in cpu_names)
            + f"  {w['udp'][0]:>8.1f} {w['udp'][1]:>8.2f}"
        )
    delays = [d for w in windows for d in w["decision_s"]]
    if delays:
        print(
            f"hand on the object -> selected_grasp: median {np.median(delays):.2f} s, "
            f"worst {max(delays):.2f} s"
        )
    missing = [m for w in windows for m in w["missing"]]
    if missing:
        print("undecided lifts, the first output missing: " + "; ".join(missing))
    lifts, decided = sum(w["lifts"] for w in windows), sum(w["decided"] for w in windows)
    sent, dropped = sum(w["sent"] for w in windows), sum(w["dropped"] for w in windows)
    print(
        f"lifts decided {decided} of {lifts}; after the first window own memory grew "
        f"{own_growth(windows):+.1%} (target <= 5%), RSS {growth(windows, 'rss_mb'):+.1%}; frames dropped "
        f"{dropped} of {sent} ({dropped / max(sent, 1):.2%}, target 0)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
