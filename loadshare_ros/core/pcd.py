"""PCD v0.7 reader (Point Cloud Library format): ascii, binary and binary_compressed.

A PCD file is a text header (FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS, DATA)
followed by the points:

- ``ascii``: one point per line, values separated by white space;
- ``binary``: the points packed row by row, little-endian, no padding;
- ``binary_compressed``: two little-endian uint32 (compressed size, uncompressed size) then LZF
  data which decompresses to the points stored field by field (column-major: all x, then all y...).

Padding fields named ``_`` are skipped. Organized clouds keep their (height, width) shape.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from loadshare_ros.core.errors import LoadshareError

_TYPES = {
    ("F", 4): "<f4",
    ("F", 8): "<f8",
    ("U", 1): "u1",
    ("U", 2): "<u2",
    ("U", 4): "<u4",
    ("U", 8): "<u8",
    ("I", 1): "i1",
    ("I", 2): "<i2",
    ("I", 4): "<i4",
    ("I", 8): "<i8",
}
_REQUIRED = ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "DATA")


class PcdError(LoadshareError):
    """A PCD file this reader cannot decode.

    Attributes:
        path: the file (or ``"<bytes>"``).
        reason: what is wrong with it.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


@dataclasses.dataclass(frozen=True)
class PcdCloud:
    """The content of a PCD file.

    Attributes:
        data: (height, width) structured array with one named field per PCD field (a field with
            COUNT > 1 is a sub-array of that length), native byte order; NaN where no depth.
        viewpoint: (tx, ty, tz, qw, qx, qy, qz) acquisition viewpoint of the header.
        encoding: ``ascii``, ``binary`` or ``binary_compressed``.
    """

    data: np.ndarray
    viewpoint: tuple[float, ...]
    encoding: str

    @property
    def height(self) -> int:
        return self.data.shape[0]

    @property
    def width(self) -> int:
        return self.data.shape[1]

    @property
    def fields(self) -> tuple[str, ...]:
        return self.data.dtype.names or ()

    def xyz(self, finite: bool = True) -> np.ndarray:
        """(N, 3) float32 coordinates [m], row-major over the image; only finite points if ``finite``."""
        flat = self.data.reshape(-1)
        pts = np.empty((len(flat), 3), dtype=np.float32)
        for i, name in enumerate("xyz"):
            pts[:, i] = flat[name]
        if finite:
            pts = pts[np.isfinite(pts).all(axis=1)]
        return pts


def read_pcd(path: str | Path) -> PcdCloud:
    """Read a PCD v0.7 (or 0.6/0.5 without VIEWPOINT) file.

    Raises:
        PcdError: unknown encoding or type, inconsistent header, truncated or corrupt data.
    """
    return parse_pcd(Path(path).read_bytes(), str(path))


def parse_pcd(raw: bytes, name: str = "<bytes>") -> PcdCloud:
    """Decode the bytes of a PCD file (see ``read_pcd``)."""
    header, body = _split_header(raw, name)
    names, formats, counts, encoding, height, width, viewpoint = _parse_header(header, name)
    n = height * width
    keep = [i for i, f in enumerate(names) if f != "_"]
    out_dtype = np.dtype(
        [
            (names[i], formats[i].lstrip("<"), (counts[i],))
            if counts[i] > 1
            else (names[i], formats[i].lstrip("<"))
            for i in keep
        ]
    )
    out = np.empty(n, dtype=out_dtype)
    if encoding == "ascii":
        _decode_ascii(body, names, formats, counts, keep, n, out, name)
    elif encoding == "binary":
        packed = np.dtype([(f"f{i}", formats[i], (counts[i],)) for i in range(len(names))])
        if len(body) < n * packed.itemsize:
            raise PcdError(
                name, f"binary data holds {len(body)} bytes, {n} points need {n * packed.itemsize}"
            )
        rows = np.frombuffer(body, dtype=packed, count=n)
        for i in keep:
            out[names[i]] = rows[f"f{i}"].reshape(out[names[i]].shape)
    else:
        columns = _decompress_body(body, n, formats, counts, name)
        start = 0
        for i in range(len(names)):
            size = np.dtype(formats[i]).itemsize * counts[i] * n
            if i in keep:
                col = np.frombuffer(columns, dtype=formats[i], count=n * counts[i], offset=start)
                out[names[i]] = col.reshape(out[names[i]].shape)
            start += size
    return PcdCloud(out.reshape(height, width), viewpoint, encoding)


def _split_header(raw: bytes, name: str) -> tuple[list[str], bytes]:
    lines = []
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise PcdError(name, "no DATA line: not a PCD file or truncated header")
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if line and not line.startswith("#"):
            lines.append(line)
            if line.split()[0].upper() == "DATA":
                return lines, raw[pos:]


def _parse_header(lines: list[str], name: str):
    entries = {}
    for line in lines:
        key, *values = line.split()
        entries[key.upper()] = values
    missing = [k for k in _REQUIRED if k not in entries]
    if missing:
        raise PcdError(name, f"header lacks {', '.join(missing)}")
    names = entries["FIELDS"]
    sizes, types = entries["SIZE"], entries["TYPE"]
    counts = entries.get("COUNT", ["1"] * len(names))
    if not (len(names) == len(sizes) == len(types) == len(counts)):
        raise PcdError(
            name,
            f"FIELDS/SIZE/TYPE/COUNT lengths differ: {len(names)}, {len(sizes)}, {len(types)}, {len(counts)}",
        )
    try:
        sizes_i = [int(s) for s in sizes]
        counts_i = [int(c) for c in counts]
        width, height = int(entries["WIDTH"][0]), int(entries["HEIGHT"][0])
        viewpoint = tuple(float(v) for v in entries.get("VIEWPOINT", [0, 0, 0, 1, 0, 0, 0]))
    except (ValueError, IndexError) as exc:
        raise PcdError(name, f"malformed header number: {exc}") from None
    formats = []
    for field, t, s in zip(names, types, sizes_i):
        fmt = _TYPES.get((t.upper(), s))
        if fmt is None:
            raise PcdError(name, f"field {field!r}: unsupported TYPE {t} with SIZE {s}")
        formats.append(fmt)
    if width < 0 or height < 0 or any(c < 1 for c in counts_i) or len(viewpoint) != 7:
        raise PcdError(name, f"invalid WIDTH {width}, HEIGHT {height}, COUNT {counts_i} or VIEWPOINT")
    if "POINTS" in entries and int(entries["POINTS"][0]) != width * height:
        raise PcdError(name, f"POINTS {entries['POINTS'][0]} != WIDTH x HEIGHT = {width * height}")
    encoding = entries["DATA"][0].lower() if entries["DATA"] else ""
    if encoding not in ("ascii", "binary", "binary_compressed"):
        raise PcdError(name, f"unsupported DATA encoding {encoding!r}")
    return names, formats, counts_i, encoding, height, width, viewpoint


def _decode_ascii(body: bytes, names, formats, counts, keep, n, out, name) -> None:
    # float64 parses every PCD value exactly, integers up to 2^53 included.
    try:
        values = np.array(body.split(), dtype=np.float64)
    except ValueError as exc:
        raise PcdError(name, f"ascii data: {exc}") from None
    per_point = sum(counts)
    if values.size < n * per_point:
        raise PcdError(name, f"ascii data holds {values.size} values, {n} points need {n * per_point}")
    table = values[: n * per_point].reshape(n, per_point)
    starts = np.cumsum([0] + list(counts))
    for i in keep:
        col = table[:, starts[i] : starts[i + 1]]
        out[names[i]] = (col if counts[i] > 1 else col[:, 0]).astype(formats[i])


def _decompress_body(body: bytes, n: int, formats, counts, name: str) -> bytes:
    if len(body) < 8:
        raise PcdError(name, "binary_compressed data shorter than its 8-byte size header")
    compressed, size = (int(v) for v in np.frombuffer(body, dtype="<u4", count=2))
    expected = n * sum(np.dtype(f).itemsize * c for f, c in zip(formats, counts))
    if size != expected:
        raise PcdError(name, f"uncompressed size {size} != {expected} bytes of {n} points")
    if len(body) < 8 + compressed:
        raise PcdError(name, f"compressed data truncated: {len(body) - 8} of {compressed} bytes")
    try:
        data = lzf_decompress(body[8 : 8 + compressed], size)
    except ValueError as exc:
        raise PcdError(name, f"corrupt LZF data: {exc}") from None
    return data


def lzf_decompress(data: bytes, size: int) -> bytes:
    """Decompress LZF (liblzf, as written by PCL) to exactly ``size`` bytes.

    The stream is a sequence of tokens: a control byte c < 32 announces c + 1 literal bytes;
    otherwise (c >> 5) + 2 bytes (7 + next byte + 2 if c >> 5 == 7) are copied from
    ((c & 31) << 8 | next byte) + 1 bytes back in the output, possibly overlapping itself.
    Each token is a slice copy, so the loop runs once per token (~100k for a VGA cloud),
    not once per byte.

    Raises:
        ValueError: a back reference before the start, a truncated token, or the wrong size.
    """
    out = bytearray()
    ip, end = 0, len(data)
    try:
        while ip < end:
            ctrl = data[ip]
            ip += 1
            if ctrl < 32:
                ip_next = ip + ctrl + 1
                if ip_next > end:
                    raise ValueError(f"literal run past the end of the data at byte {ip - 1}")
                out += data[ip:ip_next]
                ip = ip_next
                continue
            length = ctrl >> 5
            if length == 7:
                length += data[ip]
                ip += 1
            length += 2
            back = ((ctrl & 0x1F) << 8) + data[ip] + 1
            ip += 1
            start = len(out) - back
            if start < 0:
                raise ValueError(f"back reference {back} bytes before the start at byte {ip}")
            if length <= back:
                out += out[start : start + length]
            else:  # the copy overlaps its own output: the last `back` bytes repeat
                out += (out[start:] * (length // back + 1))[:length]
    except IndexError:
        raise ValueError("token truncated at the end of the data") from None
    if len(out) != size:
        raise ValueError(f"decompressed {len(out)} bytes, expected {size}")
    return bytes(out)
