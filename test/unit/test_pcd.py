"""PCD reader: hand-built files in all three encodings, hand-built LZF streams, the real clouds."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REAL_DATA

from loadshare_ros.core.pcd import PcdError, lzf_decompress, parse_pcd, read_pcd


def _header(fields, sizes, types, counts, width, height, data, viewpoint="0 0 0 1 0 0 0"):
    return (
        f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {' '.join(fields)}\n"
        f"SIZE {' '.join(map(str, sizes))}\nTYPE {' '.join(types)}\n"
        f"COUNT {' '.join(map(str, counts))}\nWIDTH {width}\nHEIGHT {height}\n"
        f"VIEWPOINT {viewpoint}\nPOINTS {width * height}\nDATA {data}\n"
    ).encode()


def _literal_lzf(raw: bytes) -> bytes:
    """A valid LZF stream made of literal runs only (at most 32 bytes each)."""
    out = bytearray()
    for i in range(0, len(raw), 32):
        chunk = raw[i : i + 32]
        out += bytes([len(chunk) - 1]) + chunk
    return bytes(out)


# 2 x 3 organized cloud: x y z float32, a padding field, label uint16, normal float64 x 3.
RNG = np.random.default_rng(7)
XYZ = RNG.normal(size=(6, 3)).astype(np.float32)
XYZ[4] = np.nan
LABEL = np.array([0, 1, 65535, 20, 30, 7], dtype=np.uint16)
NORMAL = RNG.normal(size=(6, 3))
FIELDS = ["x", "y", "z", "_", "label", "normal"]
SIZES, TYPES, COUNTS = [4, 4, 4, 1, 2, 8], ["F", "F", "F", "U", "U", "F"], [1, 1, 1, 2, 1, 3]


def _rows() -> np.ndarray:
    dt = np.dtype(
        [
            ("x", "<f4"),
            ("y", "<f4"),
            ("z", "<f4"),
            ("_", "u1", (2,)),
            ("label", "<u2"),
            ("normal", "<f8", (3,)),
        ]
    )
    rows = np.zeros(6, dtype=dt)
    rows["x"], rows["y"], rows["z"] = XYZ.T
    rows["_"] = 0xAB
    rows["label"], rows["normal"] = LABEL, NORMAL
    return rows


def _check(cloud) -> None:
    assert cloud.data.shape == (2, 3) and (cloud.height, cloud.width) == (2, 3)
    assert cloud.fields == ("x", "y", "z", "label", "normal")
    np.testing.assert_array_equal(cloud.xyz(finite=False), XYZ)
    np.testing.assert_array_equal(cloud.xyz(), XYZ[np.isfinite(XYZ).all(axis=1)])
    np.testing.assert_array_equal(cloud.data["label"].ravel(), LABEL)
    assert cloud.data["label"].dtype == np.uint16
    assert cloud.data["normal"].shape == (2, 3, 3)
    np.testing.assert_array_equal(cloud.data["normal"].reshape(6, 3), NORMAL)


def test_binary():
    raw = _header(FIELDS, SIZES, TYPES, COUNTS, 3, 2, "binary") + _rows().tobytes()
    cloud = parse_pcd(raw)
    _check(cloud)
    assert cloud.encoding == "binary" and cloud.viewpoint == (0, 0, 0, 1, 0, 0, 0)


def test_binary_compressed_is_column_major():
    rows = _rows()
    columns = b"".join(np.ascontiguousarray(rows[name]).tobytes() for name in rows.dtype.names)
    body = _literal_lzf(columns)
    raw = (
        _header(FIELDS, SIZES, TYPES, COUNTS, 3, 2, "binary_compressed", "1 2 3 0 1 0 0")
        + np.array([len(body), len(columns)], dtype="<u4").tobytes()
        + body
    )
    cloud = parse_pcd(raw)
    _check(cloud)
    assert cloud.viewpoint == (1, 2, 3, 0, 1, 0, 0)


def test_ascii():
    lines = []
    for p, lab, nrm in zip(XYZ, LABEL, NORMAL):
        xyz = " ".join("nan" if not np.isfinite(v) else repr(float(v)) for v in p)
        lines.append(f"{xyz} 171 171 {lab} {' '.join(repr(float(v)) for v in nrm)}")
    raw = _header(FIELDS, SIZES, TYPES, COUNTS, 3, 2, "ascii") + "\n".join(lines).encode() + b"\n"
    _check(parse_pcd(raw))


def test_lzf_back_references():
    # "abc" literal; back 3, length 2+2=4 (overlapping: "abca"); back 1, extended length 7+3+2=12.
    stream = bytes([2]) + b"abc" + bytes([(2 << 5) | 0, 2]) + bytes([(7 << 5) | 0, 3, 0])
    assert lzf_decompress(stream, 19) == b"abc" + b"abca" + b"a" * 12
    # a far reference (offset high bits in the control byte): 300 bytes back, length 3
    lit = bytes(range(256)) + bytes(range(44))
    stream = _literal_lzf(lit) + bytes([(1 << 5) | (299 >> 8), 299 & 0xFF])
    assert lzf_decompress(stream, 303) == lit + lit[:3]


@pytest.mark.parametrize(
    "stream, size, match",
    [
        (bytes([(1 << 5), 5]), 3, "before the start"),
        (bytes([5]) + b"ab", 6, "past the end"),
        (bytes([0]) + b"a" + bytes([(1 << 5)]), 4, "truncated"),
        (bytes([1]) + b"ab", 3, "expected 3"),
    ],
)
def test_lzf_corrupt(stream, size, match):
    with pytest.raises(ValueError, match=match):
        lzf_decompress(stream, size)


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda h, b: (h.replace(b"DATA binary", b"DATA packed"), b), "unsupported DATA"),
        (lambda h, b: (h.replace(b"TYPE F", b"TYPE Q"), b), "unsupported TYPE"),
        (lambda h, b: (h.replace(b"POINTS 6", b"POINTS 7"), b), "POINTS 7"),
        (lambda h, b: (h.replace(b"COUNT 1 1 1 2 1 3", b"COUNT 1 1"), b), "lengths differ"),
        (lambda h, b: (h.replace(b"WIDTH 3\n", b""), b), "lacks WIDTH"),
        (lambda h, b: (h, b[:-1]), "binary data holds"),
        (lambda h, b: (h.split(b"DATA")[0], b""), "no DATA line"),
    ],
)
def test_malformed_files_raise_pcd_error(edit, match):
    header, body = edit(_header(FIELDS, SIZES, TYPES, COUNTS, 3, 2, "binary"), _rows().tobytes())
    with pytest.raises(PcdError, match=match) as info:
        parse_pcd(header + body, "scene.pcd")
    assert info.value.path == "scene.pcd"


def test_compressed_size_mismatch():
    body = _literal_lzf(b"\0" * 10)
    raw = (
        _header(["x"], [4], ["F"], [1], 3, 1, "binary_compressed")
        + np.array([len(body), 10], dtype="<u4").tobytes()
        + body
    )
    with pytest.raises(PcdError, match="uncompressed size 10 != 12"):
        parse_pcd(raw)


# finite point counts and labels from test/data/real/README.md
REAL = {
    "table_scene_mug_stereo_textured.pcd": 209280,
    "milk_cartoon_all_small_clorox.pcd": 241407,
    "frame_20121214T142256.332395.pcd": 271328,
    "office1.pcd": 254456,
    "mosd_test5.pcd": 196454,
    "mosd_test35.pcd": 173116,
}


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_clouds(name):
    cloud = read_pcd(REAL_DATA / name)
    assert cloud.encoding == "binary_compressed" and cloud.data.shape == (480, 640)
    xyz = cloud.xyz()
    assert len(xyz) == REAL[name]
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    assert np.all(hi - lo > 0.3) and np.all(hi - lo < 6) and 0.4 < lo[2] < hi[2] < 5.5
    if name.startswith("mosd"):
        labels, counts = np.unique(cloud.data["label"], return_counts=True)
        expected = (
            {0: 110746, 1: 176078, 20: 14083, 30: 5877, 31: 416}
            if name == "mosd_test5.pcd"
            else {0: 134084, 1: 146951, 20: 10683, 30: 6547, 40: 5021, 50: 2621, 51: 1293}
        )
        assert dict(zip(labels.tolist(), counts.tolist())) == expected
        # label 0 marks exactly the pixels without depth
        assert np.array_equal(cloud.data["label"] == 0, ~np.isfinite(cloud.data["z"]))


def test_real_cloud_matches_open3d():
    o3d = pytest.importorskip("open3d")
    path = REAL_DATA / "milk_cartoon_all_small_clorox.pcd"
    ref = np.asarray(
        o3d.io.read_point_cloud(str(path), remove_nan_points=False, remove_infinite_points=False).points
    )
    ours = read_pcd(path).xyz(finite=False)
    np.testing.assert_array_equal(np.isfinite(ours), np.isfinite(ref))
    np.testing.assert_array_equal(ours[np.isfinite(ours)], ref[np.isfinite(ref)].astype(np.float32))
