"""A record-by-record walk through an mcap file without its summary: how ``core.rosbag``'s reader
plays what is readable of a truncated or corrupt recording (each lost chunk and a cut end are
reported)."""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

from loadshare_ros.core.bag_info import QosSpec

MCAP_MAGIC = b"\x89MCAP0\r\n"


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


def _scan_records(
    buf: memoryview, pos: int, schemas: dict, skipped: list[str], name: str, top: bool
) -> Iterator[tuple[str, tuple]]:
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
            skipped.append(
                f"{name}: truncated at byte {end}: last {what} cut ({end - body_at} of {length} bytes)"
            )
            return
        body = buf[body_at:pos]
        if op == 0x03:
            (sid,) = struct.unpack_from("<H", body)
            schemas[sid], _ = _string(body, 2)
        elif op == 0x04:
            cid, sid = struct.unpack_from("<HH", body)
            topic, at = _string(body, 4)
            _, at = _string(body, at)
            yield "channel", (cid, topic, schemas.get(sid, ""), _channel_qos(body, at))
        elif op == 0x05:
            (cid,) = struct.unpack_from("<H", body)
            (stamp,) = struct.unpack_from("<Q", body, 6)
            yield "message", (cid, stamp, bytes(body[22:]))
        elif op == 0x06 and top:
            inner = _decompress_chunk(body, name, skipped)
            if inner is not None:
                yield from _scan_records(memoryview(inner), 0, schemas, skipped, name, top=False)
        elif op in (0x02, 0x0F) and top:  # footer / data end: the data section is over
            return


def _string(buf, at: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, at)
    return bytes(buf[at + 4 : at + 4 + n]).decode(), at + 4 + n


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
                return tuple(
                    QosSpec(p["reliability"], p["durability"], p["history"], int(p["depth"]))
                    for p in profiles
                )
            except (yaml.YAMLError, KeyError, TypeError, ValueError):
                return ()
    return ()


def _decompress_chunk(body, name: str, skipped: list[str]) -> bytes | None:
    import zlib

    start, _, size, crc = struct.unpack_from("<QQQI", body)
    compression, at = _string(body, 28)
    (n,) = struct.unpack_from("<Q", body, at)
    data = bytes(body[at + 8 : at + 8 + n])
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
