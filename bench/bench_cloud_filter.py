"""Benchmark of the cloud_filter chain (core.target.extract_target) against Open3D.

The baseline is the same chain written with Open3D's standard calls: crop, voxel_down_sample,
segment_plane, remove_statistical_outlier, cluster_dbscan (min_points 1: Euclidean clustering)
with the same parameters, from the same (H, W, 3) array. Both run on one core (the process is
pinned to one CPU, OMP_NUM_THREADS=1, before the imports). First the largest clusters are
compared (bounding box centre within 1 cm, point count within 10%; ours without the two steps
the textbook chain lacks: cluster.depth_step, .beneath, .join_distance), then every frame is timed
with the shipped parameters, ours and the baseline interleaved so that both see the same load.

Frames: the VGA clouds of test/data/real/ (crop z <= 2 m: these PCL scenes have walls and
shelves at 2-2.6 m, which the baseline's unconstrained plane would take as the support) and the
first frames of every simulated bag in bags/ (those with a ground-truth file; default
parameters).

    python bench/bench_cloud_filter.py [--repeats 15] [--bag-frames 5]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# one core for both chains (Open3D starts threads of its own even with OMP_NUM_THREADS=1)
os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from loadshare_ros.core.params import from_params  # noqa: E402
from loadshare_ros.core.pcd import read_pcd  # noqa: E402
from loadshare_ros.core.pointcloud import Field, cloud_view, xyz_view  # noqa: E402
from loadshare_ros.core.target import CloudFilterConfig, TargetError, extract_target  # noqa: E402

REAL = ROOT / "test" / "data" / "real"
BAGS = ROOT / "bags"


def open3d_chain(xyz: np.ndarray, config: CloudFilterConfig) -> np.ndarray:
    """The chain with Open3D's standard calls; returns the largest cluster (M, 3) [m]."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz.reshape(-1, 3).astype(np.float64)))
    pcd = pcd.remove_non_finite_points()
    box = o3d.geometry.AxisAlignedBoundingBox(
        np.array(config.crop_min, float), np.array(config.crop_max, float)
    )
    pcd = pcd.crop(box).voxel_down_sample(config.voxel_size)
    (a, b, c, d), inliers = pcd.segment_plane(config.plane_distance, 3, config.plane_iterations)
    if d < 0:  # orient towards the camera, as ours, to keep what is above the support
        a, b, c, d = -a, -b, -c, -d
    height = np.asarray(pcd.points) @ np.array([a, b, c]) + d
    pcd = pcd.select_by_index(np.flatnonzero(height >= config.plane_distance))
    pcd, _ = pcd.remove_statistical_outlier(config.outlier_neighbors, config.outlier_std_ratio)
    labels = np.asarray(pcd.cluster_dbscan(config.cluster_tolerance, 1))
    if labels.max(initial=-1) < 0:
        return np.zeros((0, 3))
    sizes = np.bincount(labels[labels >= 0])
    if sizes.max() < config.cluster_min_points:
        return np.zeros((0, 3))
    return np.asarray(pcd.points)[labels == np.argmax(sizes)]


def frames(bag_frames: int) -> list[tuple[str, np.ndarray, CloudFilterConfig]]:
    default = CloudFilterConfig()
    near = dataclasses.replace(default, crop_max=(*default.crop_max[:2], 2.0))
    out = [
        (p.name, read_pcd(p).xyz(finite=False).reshape(480, 640, 3), near)
        for p in sorted(REAL.glob("*.pcd"))
        if p.name != "office1.pcd"
    ]
    if BAGS.is_dir():
        from loadshare_ros.core.rosbag import CLOUD_TOPIC, POINTCLOUD2, BagError, BagReader, decode

        # the simulated bags (with ground truth); the real frames are read from the PCD files
        for bag in sorted(
            p
            for p in BAGS.iterdir()
            if (p / "metadata.yaml").is_file() and (BAGS / f"{p.name}.ground_truth.json").is_file()
        ):
            try:
                reader = BagReader(bag)
                for i, (_, _, data) in enumerate(reader.messages([CLOUD_TOPIC])):
                    if i >= bag_frames:
                        break
                    m = decode(data, POINTCLOUD2)
                    fields = [Field(f.name, f.offset, f.datatype, f.count) for f in m.fields]
                    view = cloud_view(
                        fields, m.point_step, m.row_step, m.height, m.width, m.is_bigendian, m.data
                    )
                    out.append((f"{bag.name}#{i}", np.array(xyz_view(view)), default))
            except BagError as exc:
                print(f"skipping {bag.name}: {exc}")
    return out


# the cell (config/*.params.yaml) each real cloud is also run with
CELLS = {
    "office1": "office1.params.yaml",
    "mosd_test5": "small_objects.params.yaml",
    "mosd_test35": "small_objects.params.yaml",
}


def real_table() -> None:
    """What the chain finds on each real cloud (docs/benchmarks.md's table), with the default parameters
    and, where ``CELLS`` gives the cloud's cell, with those: the support
    plane, the share of the cropped points on it, the target; with mOSD's labels (1-9 table, 20
    and up objects) the share of table points among the plane's inliers and of the most common
    object among the target's points."""
    import yaml
    from scipy.spatial import cKDTree

    for path in sorted(REAL.glob("*.pcd")):
        cloud = read_pcd(path)
        xyz = cloud.xyz(finite=False)
        configs = {"": CloudFilterConfig()}
        if path.stem in CELLS:
            cell = ROOT / "config" / CELLS[path.stem]
            values = yaml.safe_load(cell.read_text())["/**/cloud_filter"]["ros__parameters"]
            configs[f" ({cell.name})"] = from_params(CloudFilterConfig, values)
        for label, config in configs.items():
            name = f"{path.stem}{label}"
            try:
                target = extract_target(xyz.reshape(cloud.height, cloud.width, 3), config)
            except TargetError as exc:
                print(f"{name:34s} no target: {exc}")
                continue
            cpu_ms = []  # a cell's cost per frame (the defaults' is timed on every frame below)
            for _ in range(15 if label else 0):
                start = time.process_time()
                extract_target(xyz.reshape(cloud.height, cloud.width, 3), config)
                cpu_ms.append(1000 * (time.process_time() - start))
            inside = np.all((xyz >= config.crop_min) & (xyz < config.crop_max), axis=1)
            on_plane = inside & (np.abs(xyz @ target.plane[:3] + target.plane[3]) < config.plane_distance)
            extent = 100 * (target.points.max(axis=0) - target.points.min(axis=0))
            line = (
                f"{name:34s} plane ({', '.join(f'{v:.2f}' for v in target.plane[:3])}), "
                f"{target.plane[3]:.2f} m; {100 * on_plane.sum() / inside.sum():.0f}% on it; target "
                f"{len(target.points)} voxels, {' x '.join(f'{v:.0f}' for v in extent)} cm"
            )
            if "label" in (cloud.data.dtype.names or ()):
                label_field = cloud.data.reshape(-1)["label"]
                finite = np.isfinite(xyz).all(axis=1)
                objects = label_field[finite][cKDTree(xyz[finite]).query(target.points)[1]] // 10
                table, counts = (label_field >= 1) & (label_field <= 9), np.bincount(objects)
                line += (
                    f"; inliers {100 * table[on_plane].mean():.1f}% table; target "
                    f"{100 * counts.max() / len(objects):.0f}% label {10 * counts.argmax()}"
                )
            print(line + (f"; {np.median(cpu_ms):.1f} ms CPU median" if cpu_ms else ""))


def compare(name: str, xyz: np.ndarray, config: CloudFilterConfig) -> bool:
    # the textbook chain has neither the depth-compressed clustering nor the parts beneath
    textbook = dataclasses.replace(
        config, cluster_depth_step=0.0, cluster_beneath=False, cluster_join_distance=0.0
    )
    try:
        ours = extract_target(xyz, textbook).points
    except TargetError as exc:
        print(f"{name:42s} ours: no target ({exc})")
        return False
    ref = open3d_chain(xyz, config)
    if not len(ref):
        print(f"{name:42s} Open3D: no target")
        return False
    dc = np.linalg.norm((ours.min(0) + ours.max(0)) / 2 - (ref.min(0) + ref.max(0)) / 2)
    dn = abs(len(ours) - len(ref)) / len(ref)
    ok = dc <= 0.01 and dn <= 0.10
    print(
        f"{name:42s} target {len(ours):5d} pts vs Open3D {len(ref):5d} ({100 * dn:4.1f}%), bbox "
        f"centres {100 * dc:4.2f} cm apart {'OK' if ok else 'MISMATCH'}"
    )
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--bag-frames", type=int, default=5)
    args = parser.parse_args()
    import open3d as o3d

    o3d.utility.random.seed(0)  # a reproducible baseline (its RANSAC draws change its clusters)
    real_table()
    data = frames(args.bag_frames)
    agree = [compare(*f) for f in data]
    # CPU time of this (single-threaded) process: the cost on one core, whatever the other
    # processes of a shared machine do; wall-clock time is printed too
    cpu = {"ours": [], "open3d": []}
    wall = {"ours": [], "open3d": []}
    for name, xyz, config in data:
        per_frame = {"ours": [], "open3d": []}
        for _ in range(args.repeats):
            for chain, run in (("ours", extract_target), ("open3d", open3d_chain)):
                t, c = time.perf_counter(), time.process_time()
                try:
                    run(xyz, config)
                except TargetError:
                    pass
                cpu[chain].append(1000 * (time.process_time() - c))
                wall[chain].append(1000 * (time.perf_counter() - t))
                per_frame[chain].append(cpu[chain][-1])
        print(
            f"{name:42s} ours median {np.median(per_frame['ours']):6.2f} ms   Open3D median "
            f"{np.median(per_frame['open3d']):6.2f} ms (CPU)"
        )
    print(
        f"largest clusters agree (point count within 10%, bounding-box centre within 1 cm) on "
        f"{sum(agree)}/{len(agree)} frames"
    )
    for chain, label in (("ours", "ours:  "), ("open3d", "Open3D:")):
        print(
            f"{label} median {np.median(cpu[chain]):6.2f} ms, p95 {np.percentile(cpu[chain], 95):6.2f} ms "
            f"CPU per VGA frame; wall median {np.median(wall[chain]):6.2f} ms, p95 "
            f"{np.percentile(wall[chain], 95):6.2f} ms ({len(cpu[chain])} runs)"
        )
    print("target: median <= 15 ms per VGA frame, >= 3x faster than Open3D")
    print(
        f"speed-up over the Open3D chain (median CPU ms): "
        f"{np.median(cpu['open3d']) / np.median(cpu['ours']):.2f}x"
    )
    return 0 if all(agree) else 1


if __name__ == "__main__":
    sys.exit(main())
