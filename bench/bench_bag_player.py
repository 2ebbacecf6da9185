"""Benchmark of bag_player: VGA clouds per second delivered through rclpy to a subscriber in another
process, against the 30 Hz of a live Kinect; and frames per second of the Kinect simulator.

    python bench/bench_bag_player.py [--repeats 3] [--messages 90]

First checks that what arrives is the recording (same bytes, same order), then times. The player
runs as shipped (``python -m loadshare_ros.nodes.bag_player``) at rate 100 (far faster than it
can go, so it publishes as fast as it can), on
- an uncompressed mcap bag (the publishing path alone),
- the shipped zstd bag (decompression included),
with ``reliable`` (no loss: the subscriber's pace limits it) and with the recorded best-effort QoS
(what a sensor-data subscriber sees; frames it cannot take in time are dropped and counted).
Last line: the ratio of the uncompressed, reliable figure to 30 Hz.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config" / "fastdds_shm.xml"))
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))

import numpy as np  # noqa: E402

from loadshare_ros.core.bag_writer import BagWriter, stamps_ns  # noqa: E402
from loadshare_ros.core.rosbag import CLOUD_TOPIC, POINTCLOUD2, read_all  # noqa: E402
from loadshare_ros.graph import player_command  # noqa: E402
from loadshare_ros.processes import child_env  # noqa: E402

KINECT_HZ = 30.0
SHIPPED = ROOT / "bags" / "box"


def make_bench_bag(path: Path, messages: int) -> list[bytes]:
    """An uncompressed mcap bag of ``messages`` VGA clouds at 30 Hz (the shipped box frames, cycled)."""
    _, recorded = read_all(SHIPPED)
    frames = [recorded[i % len(recorded)][2] for i in range(messages)]
    with BagWriter(path, compress=False) as bag:
        bag.add_topic(CLOUD_TOPIC, POINTCLOUD2)
        for stamp, data in zip(stamps_ns(messages, KINECT_HZ, 1_000_000_000), frames):
            bag.write(CLOUD_TOPIC, int(stamp), data)
    return frames


def run_once(node, bag: Path, expected: list[bytes], reliable: bool) -> tuple[float, int, bool]:
    """(delivered clouds/s, clouds lost, order and bytes right) of one playback."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2

    arrivals: list[tuple[float, bytes]] = []
    policy = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
    sub = node.create_subscription(
        PointCloud2,
        CLOUD_TOPIC,
        lambda m: arrivals.append((time.perf_counter(), m)),
        QoSProfile(depth=200, reliability=policy),
        raw=True,
    )
    proc = subprocess.Popen(
        player_command(bag, 100.0, reliable, restamp=False),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
        env=child_env(),
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(arrivals) < len(expected) and proc.poll() is None:
        rclpy.spin_once(node, timeout_sec=0.05)
    quiet = time.monotonic() + 1.0
    while time.monotonic() < quiet and len(arrivals) < len(expected):
        rclpy.spin_once(node, timeout_sec=0.05)
    out = proc.communicate(timeout=30)[0]
    node.destroy_subscription(sub)
    if proc.returncode != 0 or len(arrivals) < 2:
        raise RuntimeError(f"player exited {proc.returncode} after {len(arrivals)} clouds:\n{out}")
    index = {data: i for i, data in enumerate(expected[: len(set(expected))])}
    seen = [index.get(data, -1) for _, data in arrivals]
    ok = -1 not in seen and (not reliable or [data for _, data in arrivals] == expected)
    span = arrivals[-1][0] - arrivals[0][0]
    return (len(arrivals) - 1) / span, len(expected) - len(arrivals), ok


def bench_simulator(repeats: int) -> float:
    """Median frames/s of the simulator (ray casting, shadows, noise) on the box scene, hand present."""
    from loadshare_ros.sim import KinectModel, make_scene
    from loadshare_ros.sim.sequence import simulate

    scene = make_scene("box")
    model = KinectModel()
    list(simulate(scene, model, 0, frames=range(scene.layout.touch, scene.layout.touch + 1)))  # warm up
    times = []
    for k in range(repeats):
        start = time.perf_counter()
        list(simulate(scene, model, k, frames=range(scene.layout.touch, scene.layout.touch + 1)))
        times.append(time.perf_counter() - start)
    return 1.0 / statistics.median(times)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--messages", type=int, default=90)
    args = p.parse_args()

    import rclpy

    rclpy.init()
    node = rclpy.create_node("bench_bag_player")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench"
        frames = make_bench_bag(bag, args.messages)
        shipped = [data for _, _, data in read_all(SHIPPED)[1]]
        cases = {
            "uncompressed, reliable": (bag, frames, True),
            "uncompressed, best effort": (bag, frames, False),
            "shipped zstd, reliable": (SHIPPED, shipped, True),
        }
        for name, (path, expected, reliable) in cases.items():
            runs = [run_once(node, path, expected, reliable) for _ in range(args.repeats)]
            if not all(ok for _, _, ok in runs):
                print(
                    f"FAILED check: {name}: clouds out of order or not the recording's bytes "
                    f"(lost {[n for _, n, _ in runs]})"
                )
                return 1
            rates = [r for r, _, _ in runs]
            results[name] = rates
            lost = [n for _, n, _ in runs]
            print(
                f"{name:28s} median {statistics.median(rates):6.1f} clouds/s  p95-low "
                f"{np.percentile(rates, 5):6.1f}  lost {lost} of {len(expected)}  (order and bytes OK)"
            )
    node.destroy_node()
    rclpy.try_shutdown()
    fps = bench_simulator(max(args.repeats, 5))
    print(
        f"simulator (box scene, VGA, shadows + noise): {fps:.1f} frames/s ({fps / KINECT_HZ:.2f}x of 30 Hz)"
    )
    best = statistics.median(results["uncompressed, reliable"])
    print(f"bag_player VGA clouds/s vs live Kinect 30 Hz: ratio {best / KINECT_HZ:.2f}x (target >= 2x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
