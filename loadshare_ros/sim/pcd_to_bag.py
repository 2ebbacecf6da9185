"""``pcd_to_bag``: convert PCD files (one cloud each) into a rosbag2, losslessly.

    pcd_to_bag bags/real_pcl test/data/real/*.pcd

Every PCD field is kept with its type and order (x y z, rgb/rgba, label...), organized clouds keep
their (height, width), NaN stays NaN. PCD files carry no frame id nor intrinsics: the clouds are
stamped in ``--frame-id`` at ``--rate``, and the pinhole intrinsics that the organized points
satisfy (u = fx x / z + cx, v = fy y / z + cy, fitted by least squares) are published as a
sensor_msgs/CameraInfo beside each cloud and written, with each file's VIEWPOINT, into the bag's
custom_data.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from loadshare_ros.core.bag_writer import BagWriter, stamps_ns
from loadshare_ros.core.pcd import PcdCloud, PcdError, read_pcd
from loadshare_ros.core.pointcloud import DATATYPES, CloudBuffer, Field
from loadshare_ros.core.rosbag import (
    CLOUD_FRAME,
    CLOUD_TOPIC,
    POINTCLOUD2,
    BagError,
    cloud_message,
    typestore,
)
from loadshare_ros.sim.sequence import RATE_HZ, START_NS

CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
_DATATYPE_OF = {np.dtype(code).str.lstrip("<|>"): k for k, code in DATATYPES.items()}


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics fitted to an organized cloud [px], and the fit's RMS residual [px]."""

    fx: float
    fy: float
    cx: float
    cy: float
    rms: float
    points: int


def structured_buffer(data: np.ndarray, is_dense: bool | None = None) -> CloudBuffer:
    """A PointCloud2 layout for a (height, width) structured array, every field kept.

    Raises:
        ValueError: a field type PointField cannot express.
    """
    data = np.ascontiguousarray(data)
    if data.dtype.byteorder == ">" or any(data.dtype.fields[n][0].byteorder == ">" for n in data.dtype.names):
        data = data.astype(data.dtype.newbyteorder("<"))
    fields = []
    for name in data.dtype.names:
        ftype, offset = data.dtype.fields[name][:2]
        base, shape = ftype.subdtype if ftype.subdtype else (ftype, ())
        code = base.str.lstrip("<|>")
        if code not in _DATATYPE_OF:
            raise ValueError(f"field {name!r} of type {base} has no PointField datatype")
        fields.append(Field(name, offset, _DATATYPE_OF[code], int(np.prod(shape))))
    height, width = data.shape if data.ndim == 2 else (1, data.size)
    if is_dense is None:
        is_dense = bool(np.isfinite(np.stack([data[n] for n in "xyz"], -1)).all())
    step = data.dtype.itemsize
    return CloudBuffer(tuple(fields), step, step * width, height, width, data.tobytes(), is_dense=is_dense)


def fit_intrinsics(cloud: PcdCloud) -> Intrinsics:
    """Least-squares pinhole intrinsics of an organized cloud (u = fx x/z + cx, v = fy y/z + cy).

    Raises:
        ValueError: fewer than 100 finite points, or an unorganized cloud.
    """
    if cloud.height < 2:
        raise ValueError("an unorganized cloud has no intrinsics")
    x, y, z = (cloud.data[n].astype(np.float64) for n in "xyz")
    v, u = np.indices(z.shape)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z) & (z > 0)
    if ok.sum() < 100:
        raise ValueError(f"only {ok.sum()} finite points: cannot fit intrinsics")
    resid = []
    params = []
    for ratio, pixel in ((x[ok] / z[ok], u[ok]), (y[ok] / z[ok], v[ok])):
        a = np.column_stack([ratio, np.ones_like(ratio)])
        sol, *_ = np.linalg.lstsq(a, pixel, rcond=None)
        params.append(sol)
        resid.append(a @ sol - pixel)
    rms = float(np.sqrt(np.mean(np.concatenate(resid) ** 2)))
    return Intrinsics(params[0][0], params[1][0], params[0][1], params[1][1], rms, int(ok.sum()))


def camera_info_message(k: Intrinsics, height: int, width: int, stamp_ns: int, frame_id: str) -> bytes:
    """CDR bytes of a sensor_msgs/msg/CameraInfo with the intrinsics and no distortion."""
    ts = typestore()
    t = ts.types
    header = t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
        ),
        frame_id=frame_id,
    )
    kmat = np.array([k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1], dtype=np.float64)
    pmat = np.array([k.fx, 0, k.cx, 0, 0, k.fy, k.cy, 0, 0, 0, 1, 0], dtype=np.float64)
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    msg = t[CAMERA_INFO](
        header=header,
        height=height,
        width=width,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=kmat,
        r=np.eye(3).ravel(),
        p=pmat,
        binning_x=0,
        binning_y=0,
        roi=roi,
    )
    return bytes(ts.serialize_cdr(msg, CAMERA_INFO))


def convert(
    output: Path,
    pcds: list[Path],
    frame_id: str = CLOUD_FRAME,
    rate_hz: float = RATE_HZ,
    storage: str = "mcap",
    compress: bool = True,
) -> list[dict]:
    """Write ``pcds`` in order as a bag at ``output``; returns one summary dict per file.

    Raises:
        PcdError: a file cannot be decoded. BagError: ``output`` exists.
    """
    clouds = [read_pcd(p) for p in pcds]  # all decoded before the bag is created
    stamps = stamps_ns(len(clouds), rate_hz, START_NS)
    info_topic = CLOUD_TOPIC.rsplit("/", 1)[0] + "/camera_info"
    summary = []
    with BagWriter(output, storage, compress) as bag:
        bag.add_topic(CLOUD_TOPIC, POINTCLOUD2)
        bag.add_topic(info_topic, CAMERA_INFO)
        for path, cloud, stamp in zip(pcds, clouds, stamps):
            stamp = int(stamp)
            bag.write(CLOUD_TOPIC, stamp, cloud_message(structured_buffer(cloud.data), stamp, frame_id))
            item = {
                "file": path.name,
                "stamp_ns": stamp,
                "fields": list(cloud.fields),
                "height": cloud.height,
                "width": cloud.width,
                "viewpoint": list(cloud.viewpoint),
            }
            if cloud.height > 1:
                k = fit_intrinsics(cloud)
                info = camera_info_message(k, cloud.height, cloud.width, stamp, frame_id)
                bag.write(info_topic, stamp, info)
                item["intrinsics"] = {
                    f: round(v, 4) if isinstance(v, float) else v for f, v in dataclasses.asdict(k).items()
                }
            summary.append(item)
        bag.set_custom_data("loadshare_ros.pcd_sources", json.dumps(summary))
    return summary


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="pcd_to_bag",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("output", type=Path, help="bag directory to create (must not exist)")
    p.add_argument("pcd", type=Path, nargs="+", help="PCD files, played in this order")
    p.add_argument("--frame-id", default=CLOUD_FRAME, help="header.frame_id of the clouds")
    p.add_argument("--rate", type=float, default=RATE_HZ, help="message rate of the stamps [Hz]")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="rosbag2 storage")
    p.add_argument("--no-compress", action="store_true", help="write without zstd compression")
    args = p.parse_args(argv)
    try:
        if args.rate <= 0:
            raise ValueError(f"--rate must be > 0, got {args.rate}")
        summary = convert(args.output, args.pcd, args.frame_id, args.rate, args.storage, not args.no_compress)
    except (PcdError, BagError, ValueError, OSError) as exc:
        print(f"pcd_to_bag: error: {exc}", file=sys.stderr)
        return 2
    for item in summary:
        k = item.get("intrinsics", {})
        print(
            f"{item['file']}: {item['height']}x{item['width']} fields {' '.join(item['fields'])}; "
            f"fx {k.get('fx')} fy {k.get('fy')} cx {k.get('cx')} cy {k.get('cy')} (rms {k.get('rms')} px)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
