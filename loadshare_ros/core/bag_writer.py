"""Writing rosbag2 recordings (version 9 metadata, mcap or sqlite3) with ``rosbags``: the
recorded offered QoS and the RIHS01 type hashes of the Jazzy type store (``core.rosbag``).

Mcap chunks hold several frames and are zstd-compressed with a window longer than one VGA cloud,
so the parts of consecutive frames that repeat (a static scene) cost almost nothing.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from loadshare_ros.core.bag_info import SENSOR_DATA_QOS, QosSpec
from loadshare_ros.core.rosbag import BagError, typestore

if TYPE_CHECKING:
    from rosbags.interfaces import Connection

CHUNK_BYTES = 48 << 20  # [bytes] uncompressed mcap chunk: about 10 VGA clouds
ZSTD_LEVEL = 9
ZSTD_WINDOW_LOG = 23  # 8 MiB > one 4.9 MB VGA cloud: a chunk's frames are matched against each other


def _rosbags_qos(spec: QosSpec):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    infinite = QosTime(9223372036, 854775807)  # what Jazzy records for an unset duration
    return Qos(
        QosHistory[spec.history.upper()],
        spec.depth,
        QosReliability[spec.reliability.upper()],
        QosDurability[spec.durability.upper()],
        infinite,
        infinite,
        QosLiveliness.AUTOMATIC,
        infinite,
        False,
    )


def _mcap_writer_class():
    from backports import zstd
    from backports.zstd import CompressionParameter
    from rosbags.rosbag2.enums import CompressionMode
    from rosbags.rosbag2.storage_mcap import McapWriter

    # The checksum lets a reader tell a corrupt chunk (rosbags writes no chunk CRC).
    options = {
        CompressionParameter.compression_level: ZSTD_LEVEL,
        CompressionParameter.window_log: ZSTD_WINDOW_LOG,
        CompressionParameter.checksum_flag: 1,
    }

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
        self._topics: dict[str, Connection] = {}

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
        self._topics[topic] = self._writer.add_connection(
            topic, msgtype, typestore=typestore(), offered_qos_profiles=[_rosbags_qos(qos)]
        )

    def write(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """Append CDR bytes received at ``stamp_ns`` [ns]."""
        self._writer.write(self._topics[topic], stamp_ns, data)

    def set_custom_data(self, key: str, value: str) -> None:
        """A key/value of metadata.yaml's custom_data."""
        self._writer.set_custom_data(key, value)


def stamps_ns(count: int, rate_hz: float, start_ns: int) -> np.ndarray:
    """(count,) int64 stamps [ns] at ``rate_hz`` from ``start_ns`` (rounded, no drift)."""
    return start_ns + np.round(np.arange(count) * 1e9 / rate_hz).astype(np.int64)
