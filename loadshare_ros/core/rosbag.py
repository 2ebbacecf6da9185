"""rosbag2 recordings without ROS, read with ``rosbags``: a bag directory or a bare .mcap or .db3
file, by a tolerant reader that plays what is readable of a damaged mcap file (``core.mcap_scan``);
the Jazzy type store, the errors of recordings and the ``bag_player`` node's parameters. Bags are
written by ``core.bag_writer``; what a bag holds about itself is ``core.bag_info``.

Messages stay CDR-serialized bytes end to end (as ``ros2 bag`` stores them), so a player can hand
them to a publisher without decoding. ``cloud_message`` builds the CDR bytes of a PointCloud2.
"""

from __future__ import annotations

import dataclasses
import functools
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from loadshare_ros.core.bag_info import BagInfo, QosSpec, TopicInfo
from loadshare_ros.core.errors import LoadshareError
from loadshare_ros.core.mcap_scan import scan_mcap
from loadshare_ros.core.params import check_ranges, param
from loadshare_ros.core.pointcloud import CloudBuffer

CLOUD_TOPIC = "/camera/depth/points"
CLOUD_FRAME = "camera_depth_optical_frame"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"


class BagError(LoadshareError):
    """A recording that cannot be read as asked.

    Attributes:
        path: the bag (directory or file).
        reason: what is wrong with it.
    """

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class BagNotFoundError(BagError):
    """The path does not exist, or a directory holds no bag."""


class BagMetadataError(BagError):
    """metadata.yaml is unreadable, not rosbag2 metadata, or names files that are not there."""


class BagDamagedError(BagError):
    """The storage file is truncated or corrupt (see ``BagReader.skipped`` for what was lost)."""


class UnknownMessageTypeError(BagError):
    """A topic's message type is not one this player can publish.

    Attributes:
        topic, msgtype: the offending topic and its type.
    """

    def __init__(self, path: str | Path, topic: str, msgtype: str) -> None:
        self.topic, self.msgtype = topic, msgtype
        super().__init__(path, f"topic {topic} has unknown message type {msgtype!r}")


class NoCloudTopicError(BagError):
    """The bag has no sensor_msgs/msg/PointCloud2 topic."""


@functools.cache
def typestore():
    """The Jazzy type store of ``rosbags`` (serialization and type hashes)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def cloud_message(cloud: CloudBuffer, stamp_ns: int, frame_id: str = CLOUD_FRAME) -> bytes:
    """CDR bytes of a sensor_msgs/msg/PointCloud2.

    Args:
        cloud: layout and little-endian data (``loadshare_ros.core.pointcloud``).
        stamp_ns: header stamp [ns since the epoch].
        frame_id: header frame.
    """
    ts = typestore()
    pf, hdr = ts.types["sensor_msgs/msg/PointField"], ts.types["std_msgs/msg/Header"]
    time = ts.types["builtin_interfaces/msg/Time"]
    msg = ts.types[POINTCLOUD2](
        header=hdr(
            stamp=time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000), frame_id=frame_id
        ),
        height=cloud.height,
        width=cloud.width,
        fields=[pf(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in cloud.fields],
        is_bigendian=cloud.is_bigendian,
        point_step=cloud.point_step,
        row_step=cloud.row_step,
        data=np.frombuffer(cloud.data, dtype=np.uint8),
        is_dense=cloud.is_dense,
    )
    return bytes(ts.serialize_cdr(msg, POINTCLOUD2))


def decode(data: bytes, msgtype: str):
    """Deserialize CDR bytes with the Jazzy type store (a ``rosbags`` message object)."""
    return typestore().deserialize_cdr(data, msgtype)


def _qos_spec(qos) -> QosSpec:
    return QosSpec(
        qos.reliability.name.lower(), qos.durability.name.lower(), qos.history.name.lower(), int(qos.depth)
    )


class BagReader:
    """Reads a rosbag2 directory, or a bare .mcap / .db3 file.

    Opening checks the path and metadata; ``messages`` yields what is readable. A truncated or
    corrupt mcap file is scanned record by record: every intact message is yielded, and what was
    lost is listed in ``skipped`` (then ``damaged`` is True).

    Raises:
        BagNotFoundError, BagMetadataError, BagDamagedError: see the classes.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.skipped: list[str] = []
        self._meta: dict = {}
        if not self.path.exists():
            raise BagNotFoundError(path, "no such file or directory")
        if self.path.is_dir():
            meta = self.path / "metadata.yaml"
            if not meta.is_file():
                raise BagNotFoundError(path, "directory without metadata.yaml: not a rosbag2")
            self._check_metadata(meta)
        elif self.path.suffix not in (".mcap", ".db3"):
            raise BagNotFoundError(path, f"not a bag: expected a directory, .mcap or .db3: {self.path.name}")
        self.info = self._open()

    @property
    def damaged(self) -> bool:
        return bool(self.skipped)

    def _check_metadata(self, meta: Path) -> None:
        import yaml

        try:
            doc = yaml.safe_load(meta.read_text())
            info = doc["rosbag2_bagfile_information"]
            version = int(info["version"])
            files = info.get("relative_file_paths") or [f["path"] for f in info["files"]]
        except (yaml.YAMLError, UnicodeDecodeError, TypeError, KeyError, ValueError) as exc:
            raise BagMetadataError(meta, f"corrupt rosbag2 metadata ({type(exc).__name__}: {exc})") from exc
        if not 1 <= version <= 9:
            raise BagMetadataError(meta, f"unsupported rosbag2 version {version}")
        missing = [f for f in files if not (self.path / f).exists()]
        if missing:
            raise BagMetadataError(meta, f"names storage files that do not exist: {missing}")
        self._meta = info

    def _open(self) -> BagInfo:
        from rosbags.rosbag2 import Reader
        from rosbags.rosbag2.errors import ReaderError

        self._scan: Path | None = None
        try:
            reader = Reader(self.path)
            reader.open()
        except ReaderError as exc:
            storage = self._storage_file()
            if storage is None or storage.suffix != ".mcap":
                raise BagDamagedError(self.path, f"unreadable storage: {exc}") from exc
            self.skipped.append(f"index unreadable ({exc}); scanned the file record by record")
            self._scan = storage
            return self._scan_info(storage)
        except Exception as exc:  # sqlite3 and yaml errors of a damaged bag surface here
            raise BagDamagedError(self.path, f"unreadable storage: {type(exc).__name__}: {exc}") from exc
        self._reader = reader
        self._expected = {name: t.msgcount for name, t in reader.topics.items()}
        topics = []
        for name, t in reader.topics.items():
            conns = t.connections
            qos = tuple(_qos_spec(q) for c in conns for q in getattr(c.ext, "offered_qos_profiles", []))
            topics.append(TopicInfo(name, t.msgtype or "", t.msgcount, qos, conns[0].digest if conns else ""))
        bare = "sqlite3" if self.path.suffix == ".db3" else "mcap"
        storage_id = self._meta.get("storage_identifier") or bare
        version = int(self._meta.get("version", 9))
        return BagInfo(
            str(self.path),
            storage_id,
            version,
            reader.compression_format or "",
            reader.message_count,
            reader.start_time,
            reader.duration,
            tuple(topics),
            dict(reader.storage.metadata.custom or {}),
        )

    def _storage_file(self) -> Path | None:
        if self.path.is_file():
            return self.path
        files = self._meta.get("relative_file_paths") or []
        return self.path / files[0] if files else None

    def _scan_info(self, storage: Path) -> BagInfo:
        channels: dict[int, tuple[str, str, tuple[QosSpec, ...]]] = {}
        counts: dict[int, int] = {}
        first: int | None = None
        last: int | None = None
        for kind, value in scan_mcap(storage, []):  # the losses are reported when played
            if kind == "channel":
                channels[value[0]] = value[1:]
            elif kind == "message":
                cid, stamp, _ = value
                counts[cid] = counts.get(cid, 0) + 1
                first = stamp if first is None else min(first, stamp)
                last = stamp if last is None else max(last, stamp)
        expected = {
            t["topic_metadata"]["name"]: t["message_count"]
            for t in self._meta.get("topics_with_message_count", [])
        }
        topics = tuple(
            TopicInfo(topic, msgtype, counts.get(cid, 0), qos, "")
            for cid, (topic, msgtype, qos) in channels.items()
        )
        self._expected = expected
        n = sum(counts.values())
        span = 0 if first is None or last is None else last - first  # None: no message
        return BagInfo(str(self.path), "mcap", 9, "", n, first or 0, span, topics, {})

    def messages(
        self, topics: Sequence[str] | None = None, start_ns: int | None = None
    ) -> Iterator[tuple[str, int, bytes]]:
        """(topic, receive stamp [ns], CDR bytes) in time order from ``start_ns`` on.

        A read error in the middle of an indexed mcap file switches to scanning the file from
        the start, skipping the messages already yielded; what is lost lands in ``skipped``.
        """
        from backports.zstd import ZstdError
        from rosbags.rosbag2.errors import ReaderError

        wanted = None if topics is None else set(topics)
        done: dict[str, int] = {}
        if self._scan is None:
            conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
            try:
                for conn, stamp, data in self._reader.messages(connections=conns, start=start_ns):
                    done[conn.topic] = done.get(conn.topic, 0) + 1
                    yield conn.topic, stamp, data
                return
            except (ReaderError, ZstdError, RuntimeError, ValueError, OSError) as exc:  # lz4: RuntimeError
                storage = self._storage_file()
                if storage is None or storage.suffix != ".mcap":
                    raise BagDamagedError(self.path, f"read error: {exc}") from exc
                self.skipped.append(
                    f"read error after {sum(done.values())} messages ({exc}); "
                    "scanned the file record by record"
                )
                self._scan = storage
        yield from self._scan_messages(self._scan, wanted, start_ns, done)

    def _scan_messages(
        self, storage: Path, wanted: set[str] | None, start_ns: int | None, done: dict[str, int]
    ) -> Iterator[tuple[str, int, bytes]]:
        channels: dict[int, str] = {}
        counts: dict[str, int] = {}
        for kind, value in scan_mcap(storage, self.skipped):
            if kind == "channel":
                channels[value[0]] = value[1]
                continue
            cid, stamp, data = value
            topic = channels.get(cid)
            if topic is None or (wanted is not None and topic not in wanted):
                continue
            if start_ns is not None and stamp < start_ns:
                continue
            counts[topic] = counts.get(topic, 0) + 1
            if counts[topic] > done.get(topic, 0):
                yield topic, stamp, data
        for topic, n in self._expected.items():
            got = max(counts.get(topic, 0), done.get(topic, 0))
            whole = start_ns is None or start_ns <= self.info.start_ns
            if (wanted is None or topic in wanted) and whole and got < n:
                self.skipped.append(f"{topic}: {n - got} of {n} messages lost")

    def close(self) -> None:
        if self._scan is None:
            self._reader.close()


def restamped(data: bytes, stamp_ns: int) -> bytes:
    """Serialized CDR of a message whose first field is a std_msgs/Header, with its stamp set to
    ``stamp_ns``: the stamp is the first 8 bytes after the 4-byte encapsulation header.

    Raises:
        BagError: too short to hold a stamp, or an unknown encapsulation.
    """
    if len(data) < 12 or data[1] not in (0, 1):
        raise BagError("", f"cannot restamp a {len(data)}-byte message with encapsulation {data[:2]!r}")
    buf = bytearray(data)
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    struct.pack_into("<iI" if data[1] == 1 else ">iI", buf, 4, sec, nanosec)
    return bytes(buf)


def read_all(path: str | Path) -> tuple[BagInfo, list[tuple[str, int, bytes]]]:
    """Every readable message of a bag (for tests and tools; a VGA cloud is 4.9 MB)."""
    reader = BagReader(path)
    try:
        return reader.info, list(reader.messages())
    finally:
        reader.close()


@dataclasses.dataclass(frozen=True)
class BagPlayerConfig:
    """Parameters of the ``bag_player`` node (``config/loadshare.yaml``). Topics are renamed with
    ROS remapping (``-r /camera/depth/points:=/kinect/depth/points``), as with ``ros2 bag play``."""

    bag: str = param("", "bag", "rosbag2 directory, or .mcap / .db3 file, to play")
    rate: float = param(1.0, "rate", "playback speed relative to the recording", 0.01, 1000.0)
    loop: bool = param(False, "loop", "play again from the start when the end is reached")
    start_offset: float = param(0.0, "start_offset", "skip this much of the recording [s]", 0.0, 1e6)
    clock: bool = param(False, "clock", "publish the recording's time on /clock (rosgraph_msgs/Clock)")
    clock_rate: float = param(
        100.0, "clock_rate", "/clock messages per second of playback [Hz]", 1.0, 10000.0
    )
    wait_subscribers: int = param(
        0,
        "wait_subscribers",
        "before playing, wait until every cloud topic has this many subscribers",
        0,
        1000,
    )
    wait_timeout: float = param(10.0, "wait_timeout", "longest wait for subscribers [s]", 0.0, 3600.0)
    progress: bool = param(True, "progress", "print a progress line when stdout is a terminal")
    reliable: bool = param(
        False,
        "reliable",
        "publish reliable, keep all, whatever was recorded: no "
        "message lost to a slow reliable subscriber (playback may then lag)",
    )
    restamp: bool = param(
        False,
        "restamp",
        "stamp each message's header with the time it is "
        "published, as a live driver does (the recorded stamps otherwise)",
    )

    def __post_init__(self) -> None:
        check_ranges(self)
