"""bag_player: replays a rosbag2 recording (mcap or sqlite3) onto live topics.

    ros2 run loadshare_ros bag_player --ros-args -p bag:=bags/box -p rate:=0.5 -p loop:=true \\
        -r /camera/depth/points:=/kinect/depth/points

Each topic is published with the offered QoS it was recorded with, with the recorded relative
timing scaled by ``rate``; messages go out as the recorded CDR bytes (no decode, no copy into a
Python message). Topics are renamed with ROS remapping. Optional /clock carries the recording's
time. Unlike the other nodes it ends: exit 0 when the recording is played, or one code per
problem (``EXIT_CODES``); a damaged mcap file is played as far as it is readable, then the
player lists what it skipped and exits with ``EXIT_CODES[BagDamagedError]``.
"""

from __future__ import annotations

import dataclasses
import importlib
import queue
import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from loadshare_ros.core.bag_info import QosSpec
from loadshare_ros.core.rosbag import (
    POINTCLOUD2,
    BagDamagedError,
    BagMetadataError,
    BagNotFoundError,
    BagPlayerConfig,
    BagReader,
    NoCloudTopicError,
    UnknownMessageTypeError,
    restamped,
)
from loadshare_ros.nodes.common import LoadshareNode
from loadshare_ros.processes import die_with_parent

EXIT_PARAMS = 1
EXIT_CODES = {
    BagNotFoundError: 2,
    BagMetadataError: 3,
    BagDamagedError: 4,
    UnknownMessageTypeError: 5,
    NoCloudTopicError: 6,
}
DEFAULT_QOS = QosSpec("reliable", "volatile", "keep_last", 10)  # ros2 bag play's default
CLOUD_QOS = QosSpec()  # a cloud recorded without QoS: sensor data
PREFETCH = 16  # messages read ahead (VGA: 80 MB), more than one 48 MiB mcap chunk


def message_class(msgtype: str):
    """The rclpy message class of ``pkg/msg/Name``, or None if it is not installed."""
    parts = msgtype.split("/")
    if len(parts) != 3 or not all(parts):
        return None
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError):
        return None


def qos_profile(spec: QosSpec) -> QoSProfile:
    return QoSProfile(
        depth=max(spec.depth, 1),
        history=HistoryPolicy.KEEP_ALL if spec.history == "keep_all" else HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.BEST_EFFORT
        if spec.reliability == "best_effort"
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if spec.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
    )


class BagPlayer(LoadshareNode):
    def __init__(self) -> None:
        super().__init__("bag_player", BagPlayerConfig)
        if not self.config.bag:
            raise BagNotFoundError("", "parameter 'bag' is empty: pass -p bag:=<path>")
        self.reader = BagReader(self.config.bag)
        info = self.reader.info
        if not any(t.msgtype == POINTCLOUD2 for t in info.topics):
            types = ", ".join(f"{t.name} ({t.msgtype})" for t in info.topics) or "none"
            raise NoCloudTopicError(info.path, f"no {POINTCLOUD2} topic (topics: {types})")
        self.publishers_ = {}
        self._stamped: set[str] = set()  # the topics to restamp: messages that start with a header
        for topic in info.topics:
            cls = message_class(topic.msgtype)
            if cls is None:
                raise UnknownMessageTypeError(info.path, topic.name, topic.msgtype)
            fields = cls.get_fields_and_field_types()
            if (
                self.config.restamp
                and next(iter(fields), None) == "header"
                and fields["header"] == "std_msgs/Header"
            ):
                self._stamped.add(topic.name)
            spec = topic.qos[0] if topic.qos else (CLOUD_QOS if topic.msgtype == POINTCLOUD2 else DEFAULT_QOS)
            if self.config.reliable:  # a reliable writer also serves best-effort readers
                spec = dataclasses.replace(spec, reliability="reliable", history="keep_all")
            self.publishers_[topic.name] = self.create_publisher(cls, topic.name, qos_profile(spec))
            self.get_logger().info(f"{topic.name} [{topic.msgtype}] {topic.count} msgs, QoS {spec}")
        if self.config.start_offset * 1e9 > info.duration_ns:
            raise ValueError(
                f"start_offset {self.config.start_offset} s is beyond the recording "
                f"({info.duration_ns / 1e9:.3f} s)"
            )
        self.clock_pub = None
        if self.config.clock:
            from rosgraph_msgs.msg import Clock

            # rclpy's and rclcpp's time sources subscribe best effort, depth 1
            self.clock_pub = self.create_publisher(
                Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
            )
            self._clock_msg = Clock()
        self.clouds = [t.name for t in info.topics if t.msgtype == POINTCLOUD2]
        self.published = 0

    def wait_for_subscribers(self) -> None:
        need, deadline = self.config.wait_subscribers, time.monotonic() + self.config.wait_timeout
        while need and time.monotonic() < deadline:
            if all(self.publishers_[t].get_subscription_count() >= need for t in self.clouds):
                return
            time.sleep(0.02)
        if need:
            self.get_logger().warning(
                f"playing although fewer than {need} subscribers after {self.config.wait_timeout} s"
            )

    def play(self) -> int:
        """Play the recording (and again while ``loop``); returns the exit code."""
        info = self.reader.info
        self.wait_for_subscribers()
        tty = self.config.progress and sys.stdout.isatty()
        start = time.monotonic()
        while True:
            self._play_once(info, tty)
            if not self.config.loop or not rclpy.ok() or self.reader.damaged:
                break
        elapsed = time.monotonic() - start
        if self.config.reliable:  # what is still unacknowledged would die with the process
            for pub in self.publishers_.values():
                pub.wait_for_all_acked(Duration(seconds=self.config.wait_timeout))
        if tty:
            print(f"\r[bag_player] played {self.published} msgs in {elapsed:.2f} s", flush=True)
        if self.reader.damaged:
            for line in self.reader.skipped:
                print(f"[bag_player] skipped: {line}", file=sys.stderr)
            print(
                f"[bag_player] damaged bag {info.path}: published {self.published} readable messages",
                file=sys.stderr,
            )
            return EXIT_CODES[BagDamagedError]
        self.get_logger().info(
            f"done: published {self.published} messages in {elapsed:.2f} s "
            f"({self.published / max(elapsed, 1e-9):.1f} msgs/s)"
        )
        return 0

    def _play_once(self, info, tty: bool) -> None:
        start = info.start_ns + int(self.config.start_offset * 1e9)
        rate = self.config.rate
        anchor_wall, anchor_bag = None, start
        last_print = 0.0
        for topic, stamp, data in self._prefetched(start):
            if not rclpy.ok():
                return
            if anchor_wall is None:  # paced from the first message read, not from before the
                anchor_wall = time.monotonic()  # reader's first chunk: no burst at each pass
            if self.config.rate != rate:  # changed at run time: keep the position, change the pace
                anchor_wall, anchor_bag = time.monotonic(), max(anchor_bag, stamp)
                rate = self.config.rate
            self._wait_until(stamp, anchor_wall, anchor_bag, rate)
            self._publish_clock(stamp)
            if topic in self._stamped:
                data = restamped(data, self.get_clock().now().nanoseconds)
            self.publishers_[topic].publish(data)
            self.published += 1
            now = time.monotonic()
            if tty and now - last_print > 0.1:
                last_print = now
                done = (stamp - info.start_ns) / 1e9
                print(
                    f"\r[bag_player] {done:7.2f} / {info.duration_ns / 1e9:.2f} s  {self.published} msgs  "
                    f"rate {rate:g}x ",
                    end="",
                    flush=True,
                )

    def _prefetched(self, start_ns: int):
        """The reader's messages, read (and decompressed) PREFETCH ahead in a thread, so that a
        chunk's decompression does not stall the timing of the messages around it."""
        items: queue.Queue = queue.Queue(maxsize=PREFETCH)
        stop = threading.Event()

        def produce() -> None:
            try:
                for item in self.reader.messages(start_ns=start_ns):
                    items.put(item)
                    if stop.is_set():
                        return
            except Exception as exc:  # handed over to the playing thread, which raises it
                items.put(exc)
            finally:
                items.put(None)

        threading.Thread(target=produce, daemon=True).start()
        item = ()
        try:
            while (item := items.get()) is not None:
                if isinstance(item, Exception):
                    raise item
                yield item
        finally:
            stop.set()
            while item is not None:  # left early: unblock the producer so that it ends
                item = items.get()

    def _wait_until(self, stamp: int, anchor_wall: float, anchor_bag: int, rate: float) -> None:
        """Sleep until the bag time ``stamp`` [ns] is due, ticking /clock meanwhile if asked."""
        target = anchor_wall + (stamp - anchor_bag) / 1e9 / rate
        while True:
            now = time.monotonic()
            if now >= target:
                return
            if self.clock_pub is None:
                time.sleep(target - now)
                return
            time.sleep(min(target - now, 1.0 / self.config.clock_rate))
            tick = anchor_bag + int((time.monotonic() - anchor_wall) * rate * 1e9)
            self._publish_clock(min(tick, stamp))

    def _publish_clock(self, stamp_ns: int) -> None:
        if self.clock_pub is not None:
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(stamp_ns, 1_000_000_000)
            self.clock_pub.publish(self._clock_msg)

    def destroy_node(self) -> None:
        if hasattr(self, "reader"):
            self.reader.close()
        super().destroy_node()


def main(args=None) -> int:
    """Own main instead of ``common.run``: the player ends by itself and its exit code tells why.

    A background executor serves parameter services (``rate`` can change during playback).
    """
    die_with_parent()
    rclpy.init(args=args)
    node = executor = thread = None
    try:
        node = BagPlayer()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        thread = threading.Thread(target=executor.spin, daemon=True)
        thread.start()
        return node.play()
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except tuple(EXIT_CODES) as exc:
        print(f"[bag_player] error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_CODES[type(exc)]
    except (ValueError, ParameterException) as exc:  # config dataclass, declared ranges, start_offset
        print(f"[FATAL] invalid parameters: {exc}", file=sys.stderr)
        return EXIT_PARAMS
    finally:
        if executor is not None:
            executor.shutdown()
            thread.join(timeout=5.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
