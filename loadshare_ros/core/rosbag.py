"""rosbag2 recordings without ROS: write and read bags with ``rosbags`` (version 9 metadata, mcap
or sqlite3), the recorded offered QoS, RIHS01 type hashes, and a tolerant reader that plays what
is readable of a damaged mcap file.

Messages stay CDR-serialized bytes end to end (as ``ros2 bag`` stores them), so a player can hand
them to a publisher without decoding. ``cloud_message`` builds the CDR bytes of a PointCloud2.

Mcap chunks hold several frames and are zstd-compressed with a window longer than one VGA cloud,
so the parts of consecutive frames that repeat (a static scene) cost almost nothing.
"""

from __future__ import annotations

import dataclasses
import functools
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from loadshare_ros.core.errors import LoadshareError
from loadshare_ros.core.params import check_ranges, param
from loadshare_ros.core.pointcloud import CloudBuffer

CLOUD_TOPIC = "/camera/depth/points"
CLOUD_FRAME = "camera_depth_optical_frame"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
CHUNK_BYTES = 48 << 20  # [bytes] uncompressed mcap chunk: about 10 VGA clouds
ZSTD_LEVEL = 9
ZSTD_WINDOW_LOG = 23  # 8 MiB > one 4.9 MB VGA cloud: a chunk's frames are matched against each other
MCAP_MAGIC = b"\x89MCAP0\r\n"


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


@dataclasses.dataclass(frozen=True)
class QosSpec:
    """An offered QoS profile as rosbag2 records it (the fields a player needs).

    Attributes:
        reliability: ``reliable`` or ``best_effort``.
        durability: ``volatile`` or ``transient_local``.
        history: ``keep_last`` or ``keep_all``.
        depth: history depth.
    """

    reliability: str = "best_effort"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 5


# What a depth driver offers (rclcpp::SensorDataQoS): best effort, volatile, keep last 5.
SENSOR_DATA_QOS = QosSpec()


@dataclasses.dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag.

    Attributes:
        name, msgtype: topic name and ROS 2 type (``pkg/msg/Name``).
        count: number of messages.
        qos: the offered QoS profiles recorded for it (may be empty).
        type_hash: RIHS01 type description hash ('' if the bag has none).
    """

    name: str
    msgtype: str
    count: int
    qos: tuple[QosSpec, ...]
    type_hash: str


@dataclasses.dataclass(frozen=True)
class BagInfo:
    """What ``ros2 bag info`` shows: storage, version, counts, topics, time span [ns]."""

    path: str
    storage: str
    version: int
    compression: str
    message_count: int
    start_ns: int
    duration_ns: int
    topics: tuple[TopicInfo, ...]
    custom_data: dict

    def topic(self, name: str) -> TopicInfo:
        return next(t for t in self.topics if t.name == name)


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
        header=hdr(stamp=time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
                   frame_id=frame_id),
        height=cloud.height, width=cloud.width,
        fields=[pf(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in cloud.fields],
        is_bigendian=cloud.is_bigendian, point_step=cloud.point_step, row_step=cloud.row_step,
        data=np.frombuffer(cloud.data, dtype=np.uint8), is_dense=cloud.is_dense)
    return bytes(ts.serialize_cdr(msg, POINTCLOUD2))


def decode(data: bytes, msgtype: str):
    """Deserialize CDR bytes with the Jazzy type store (a ``rosbags`` message object)."""
    return typestore().deserialize_cdr(data, msgtype)


def _rosbags_qos(spec: QosSpec):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    infinite = QosTime(9223372036, 854775807)  # what Jazzy records for an unset duration
    return Qos(QosHistory[spec.history.upper()], spec.depth, QosReliability[spec.reliability.upper()],
               QosDurability[spec.durability.upper()], infinite, infinite, QosLiveliness.AUTOMATIC,
               infinite, False)


def _qos_spec(qos) -> QosSpec:
    return QosSpec(qos.reliability.name.lower(), qos.durability.name.lower(), qos.history.name.lower(),
                   int(qos.depth))


def _mcap_writer_class():
    from backports import zstd
    from backports.zstd import CompressionParameter
    from rosbags.rosbag2.enums import CompressionMode
    from rosbags.rosbag2.storage_mcap import McapWriter

    # The checksum lets a reader tell a corrupt chunk (rosbags writes no chunk CRC).
    options = {CompressionParameter.compression_level: ZSTD_LEVEL,
               CompressionParameter.window_log: ZSTD_WINDOW_LOG, CompressionParameter.checksum_flag: 1}

    class ChunkedMcapWriter(McapWriter):
        """rosbags' mcap writer with CHUNK_BYTES chunks (not 1 MiB) and a long zstd window."""

        def __init__(self, path: Path, compression: CompressionMode) -> None:
            super().__init__(path, compression)
            self._closing = False
            if compression == CompressionMode.STORAGE:
                self.compressor = functools.partial(zstd.compress, options=options)

        def close_chunk(self) -> None:  # the parent calls it past 1 MiB
            if self._closing or self.chunk.bio.tell() >= CHUNK_BYTES:
                super().close_chunk()

        def write(self, connection, timestamp: int, data: bytes | memoryview) -> None:
            super().write(connection, timestamp, data)
            if self.chunk.bio.tell() >= CHUNK_BYTES:
                super().close_chunk()

        def close(self, version: int, metadata: str) -> None:
            self._closing = True
            super().close(version, metadata)

    return ChunkedMcapWriter


class BagWriter:
    """Writes a rosbag2 (version 9) with ``rosbags``; use as a context manager.

    Args:
        path: the bag directory to create (must not exist).
        storage: ``mcap`` (default; zstd chunk compression when ``compress``) or ``sqlite3``
            (zstd per message when ``compress``).
        compress: compress with zstd.

    Raises:
        BagError: the path exists already or the storage is unknown.
    """

    def __init__(self, path: str | Path, storage: str = "mcap", compress: bool = True) -> None:
        from rosbags.rosbag2 import Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

        if storage not in ("mcap", "sqlite3"):
            raise BagError(path, f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
        if Path(path).exists():
            raise BagError(path, "exists already, not overwriting")

        class ChunkedWriter(Writer):
            STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _mcap_writer_class()}

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = ChunkedWriter(path, version=9, storage_plugin=plugin)
        if compress:
            mode = CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE
            self._writer.set_compression(mode, CompressionFormat.ZSTD)
        self._topics: dict[str, object] = {}

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self._writer.close()
        else:
            self._writer.abort()

    def add_topic(self, topic: str, msgtype: str, qos: QosSpec = SENSOR_DATA_QOS) -> None:
        """Register a topic with its type (definition and hash from the Jazzy store) and QoS."""
        self._topics[topic] = self._writer.add_connection(topic, msgtype, typestore=typestore(),
                                                          offered_qos_profiles=[_rosbags_qos(qos)])

    def write(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """Append CDR bytes received at ``stamp_ns`` [ns]."""
        self._writer.write(self._topics[topic], stamp_ns, data)

    def set_custom_data(self, key: str, value: str) -> None:
        """A key/value of metadata.yaml's custom_data."""
        self._writer.set_custom_data(key, value)


def stamps_ns(count: int, rate_hz: float, start_ns: int) -> np.ndarray:
    """(count,) int64 stamps [ns] at ``rate_hz`` from ``start_ns`` (rounded, no drift)."""
    return start_ns + np.round(np.arange(count) * 1e9 / rate_hz).astype(np.int64)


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
        storage = self._meta.get("storage_identifier") or bare
        version = int(self._meta.get("version", 9))
        return BagInfo(str(self.path), storage, version, reader.compression_format or "",
                       reader.message_count, reader.start_time, reader.duration, tuple(topics),
                       dict(reader.storage.metadata.custom or {}))

    def _storage_file(self) -> Path | None:
        if self.path.is_file():
            return self.path
        files = self._meta.get("relative_file_paths") or []
        return self.path / files[0] if files else None

    def _scan_info(self, storage: Path) -> BagInfo:
        channels, counts, first, last = {}, {}, None, None
        for kind, value in scan_mcap(storage, []):  # the losses are reported when played
            if kind == "channel":
                channels[value[0]] = value[1:]
            elif kind == "message":
                cid, stamp, _ = value
                counts[cid] = counts.get(cid, 0) + 1
                first = stamp if first is None else min(first, stamp)
                last = stamp if last is None else max(last, stamp)
        expected = {t["topic_metadata"]["name"]: t["message_count"]
                    for t in self._meta.get("topics_with_message_count", [])}
        topics = tuple(TopicInfo(topic, msgtype, counts.get(cid, 0), qos, "")
                       for cid, (topic, msgtype, qos) in channels.items())
        self._expected = expected
        n = sum(counts.values())
        return BagInfo(str(self.path), "mcap", 9, "", n, first or 0, (last - first) if n else 0, topics, {})

    def messages(self, topics: Sequence[str] | None = None, start_ns: int | None = None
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
                self.skipped.append(f"read error after {sum(done.values())} messages ({exc}); "
                                    "scanned the file record by record")
                self._scan = storage
        yield from self._scan_messages(wanted, start_ns, done)

    def _scan_messages(self, wanted: set[str] | None, start_ns: int | None, done: dict[str, int]
                       ) -> Iterator[tuple[str, int, bytes]]:
        channels: dict[int, str] = {}
        counts: dict[str, int] = {}
        for kind, value in scan_mcap(self._scan, self.skipped):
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


def scan_mcap(path: Path, skipped: list[str]) -> Iterator[tuple[str, tuple]]:
    """Walk an mcap file record by record without its summary (for truncated or corrupt files).

    Yields ``("channel", (id, topic, msgtype, qos))`` and ``("message", (channel id, log time
    [ns], bytes))``; appends to ``skipped`` a line for each corrupt chunk and for a truncated end.
    """
    raw = path.read_bytes()
    if raw[:8] != MCAP_MAGIC:
        skipped.append(f"{path.name}: not an mcap file (bad magic)")
        return
    schemas: dict[int, str] = {}
    yield from _scan_records(memoryview(raw), 8, schemas, skipped, path.name, top=True)


def _scan_records(buf: memoryview, pos: int, schemas: dict, skipped: list[str], name: str,
                  top: bool) -> Iterator[tuple[str, tuple]]:
    end = len(buf)
    while pos < end:
        if pos + 9 > end:
            skipped.append(f"{name}: truncated at byte {pos} (record header cut)")
            return
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        body_at, pos = pos + 9, pos + 9 + length
        if pos > end:
            what = "chunk" if op == 0x06 else f"record 0x{op:02x}"
            skipped.append(f"{name}: truncated at byte {end}: last {what} cut ({end - body_at} of "
                           f"{length} bytes)")
            return
        body = buf[body_at:pos]
        if op == 0x03:
            sid, = struct.unpack_from("<H", body)
            schemas[sid], _ = _string(body, 2)
        elif op == 0x04:
            cid, sid = struct.unpack_from("<HH", body)
            topic, at = _string(body, 4)
            _, at = _string(body, at)
            yield "channel", (cid, topic, schemas.get(sid, ""), _channel_qos(body, at))
        elif op == 0x05:
            cid, = struct.unpack_from("<H", body)
            stamp, = struct.unpack_from("<Q", body, 6)
            yield "message", (cid, stamp, bytes(body[22:]))
        elif op == 0x06 and top:
            inner = _decompress_chunk(body, name, skipped)
            if inner is not None:
                yield from _scan_records(memoryview(inner), 0, schemas, skipped, name, top=False)
        elif op in (0x02, 0x0F) and top:  # footer / data end: the data section is over
            return


def _string(buf, at: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, at)
    return bytes(buf[at + 4:at + 4 + n]).decode(), at + 4 + n


def _channel_qos(body, at: int) -> tuple[QosSpec, ...]:
    import yaml

    (size,) = struct.unpack_from("<I", body, at)
    at, stop = at + 4, at + 4 + size
    while at < stop:
        key, at = _string(body, at)
        value, at = _string(body, at)
        if key == "offered_qos_profiles":
            try:
                profiles = yaml.safe_load(value) or []
                return tuple(QosSpec(p["reliability"], p["durability"], p["history"], int(p["depth"]))
                             for p in profiles)
            except (yaml.YAMLError, KeyError, TypeError, ValueError):
                return ()
    return ()


def _decompress_chunk(body, name: str, skipped: list[str]) -> bytes | None:
    import zlib

    start, _, size, crc = struct.unpack_from("<QQQI", body)
    compression, at = _string(body, 28)
    (n,) = struct.unpack_from("<Q", body, at)
    data = bytes(body[at + 8:at + 8 + n])
    try:
        if compression == "zstd":
            from backports import zstd

            data = zstd.decompress(data)
        elif compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(data)
        elif compression:
            raise ValueError(f"unknown chunk compression {compression!r}")
    except Exception as exc:  # any decoder failure means the chunk is lost, not the bag
        skipped.append(f"{name}: corrupt chunk at t={start} ns skipped ({exc})")
        return None
    if len(data) != size or (crc and zlib.crc32(data) != crc):
        skipped.append(f"{name}: corrupt chunk at t={start} ns skipped (size or CRC mismatch)")
        return None
    return data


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
    clock_rate: float = param(100.0, "clock_rate", "/clock messages per second of playback [Hz]",
                              1.0, 10000.0)
    wait_subscribers: int = param(0, "wait_subscribers", "before playing, wait until every cloud "
                                  "topic has this many subscribers", 0, 1000)
    wait_timeout: float = param(10.0, "wait_timeout", "longest wait for subscribers [s]", 0.0, 3600.0)
    progress: bool = param(True, "progress", "print a progress line when stdout is a terminal")
    reliable: bool = param(False, "reliable", "publish reliable, keep all, whatever was recorded: no "
                           "message lost to a slow reliable subscriber (playback may then lag)")
    restamp: bool = param(False, "restamp", "stamp each message's header with the time it is "
                          "published, as a live driver does (the recorded stamps otherwise)")

    def __post_init__(self) -> None:
        check_ranges(self)
