"""Benchmark of the human grasp detector on the simulated bags, through the whole perception chain.

Each cloud of every bag in ``bags/`` that has ground truth beside it (``<bag>.ground_truth.json``,
from loadshare_ros.sim: Kinect noise, shadows, a hand that approaches and closes on an edge) goes
through cloud_filter's chain (core.target.extract_target), then through the detector's step. Per
bag it prints the CoG error of the three estimators side by side (in the support plane and
vertical, against the true CoG of the parts' volumes and densities, with ms per estimate), the
largest human grasp error, the frame the grasp was first reported at against the touch frame,
and the detector's ms per frame (median / p95 over the frames of ``--repeats`` replays). It first
checks the acceptance figures (exit 1 if one fails); the last line is the paper's in-plane CoG
error (camera-axis AABB) over the shipped estimator's.

    python bench/bench_human_grasp.py [--bags DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from loadshare_ros.core.cog import COG_METHODS, estimate_cog  # noqa: E402
from loadshare_ros.core.human_grasp import DetectorState, HumanGraspConfig, step  # noqa: E402
from loadshare_ros.core.pointcloud import Field, cloud_view, xyz_view  # noqa: E402
from loadshare_ros.core.rosbag import POINTCLOUD2, decode, read_all  # noqa: E402
from loadshare_ros.core.target import CloudFilterConfig, extract_target  # noqa: E402

TOLERANCE = {"box": 0.02}  # in-plane CoG [m]; 0.04 for the table and chair scenes
GRASP_TOLERANCE = 0.03  # [m]
MAX_DELAY = 4  # frames after the touch (reported within 5 frames)


def clouds(bag: Path):
    """(H, W, 3) float32 coordinates of every PointCloud2 in the bag, in order."""
    _, messages = read_all(bag)
    for _, _, raw in messages:
        msg = decode(raw, POINTCLOUD2)
        fields = [Field(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
        yield xyz_view(
            cloud_view(
                fields,
                msg.point_step,
                msg.row_step,
                msg.height,
                msg.width,
                msg.is_bigendian,
                msg.data.tobytes(),
            )
        )


def run_bag(
    bag: Path, truth: dict, config: HumanGraspConfig, filter_config: CloudFilterConfig, repeats: int
) -> dict:
    cog, normal = np.array(truth["object"]["cog"]), np.array(truth["support_plane"]["normal"])
    grasp_truth = np.array(truth["human_grasp"]["point"])
    targets = [extract_target(xyz, filter_config, seed=k) for k, xyz in enumerate(clouds(bag))]
    result, step_ms = {"reported": None, "grasp_errors": []}, []
    for repeat in range(repeats):  # the same sequence again: medians over repeats
        state = DetectorState()
        for k, target in enumerate(targets):
            plane = (target.foot, target.plane[:3])
            start = time.perf_counter()
            state, update = step(state, target.points, plane, config)
            step_ms.append((time.perf_counter() - start) * 1e3)
            if repeat:
                continue
            if update.latched:
                for method in COG_METHODS:
                    start = time.perf_counter()
                    estimate = estimate_cog(state.reference.cloud, method, *plane)
                    ms = (time.perf_counter() - start) * 1e3
                    d = estimate - cog
                    vertical = float(np.dot(d, normal))
                    result[method] = (float(np.linalg.norm(d - vertical * normal)), abs(vertical), ms)
            if update.grasp is not None:
                if result["reported"] is None:
                    result["reported"] = k
                result["grasp_errors"].append(float(np.linalg.norm(update.grasp - grasp_truth)))
    result["touch"] = truth["frames"]["touch"]
    result["step_ms"] = np.array(step_ms)
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bags", type=Path, default=ROOT / "bags")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    config, filter_config = HumanGraspConfig(), CloudFilterConfig()
    print(
        f"{'bag':12s} "
        + " ".join(f"{m + ' plane/vert [cm]':>26s}" for m in COG_METHODS)
        + f" {'grasp [cm]':>11s} {'touch->rep':>10s} {'step ms med/p95':>16s}"
    )
    failures, ratios = [], []
    scenes = sorted(p.name.removesuffix(".ground_truth.json") for p in args.bags.glob("*.ground_truth.json"))
    if not scenes:
        print(f"FAIL no bag with ground truth in {args.bags}")
        return 1
    for name in scenes:
        truth = json.loads((args.bags / f"{name}.ground_truth.json").read_text())
        r = run_bag(args.bags / name, truth, config, filter_config, args.repeats)
        if config.cog_method not in r:
            failures.append(f"{name}: never latched")
            continue
        cogs = " ".join(
            f"{100 * r[m][0]:12.1f} /{100 * r[m][1]:5.1f} ({r[m][2]:4.1f} ms)" for m in COG_METHODS
        )
        grasp = max(r["grasp_errors"]) if r["grasp_errors"] else float("nan")
        delay = f"{r['touch']}->{r['reported']}"
        ms = r["step_ms"]
        print(
            f"{name:12s} {cogs} {100 * grasp:11.1f} {delay:>10s} "
            f"{np.median(ms):7.2f}/{np.percentile(ms, 95):6.2f}"
        )
        if r[config.cog_method][0] > TOLERANCE.get(name, 0.04):
            failures.append(f"{name}: in-plane CoG error {r[config.cog_method][0]:.3f} m")
        if r["reported"] is None or not r["touch"] <= r["reported"] <= r["touch"] + MAX_DELAY:
            failures.append(f"{name}: grasp reported at frame {r['reported']}, touch at {r['touch']}")
        if not grasp <= GRASP_TOLERANCE:
            failures.append(f"{name}: grasp error {grasp:.3f} m")
        ratios.append(r["aabb"][0] / max(r[config.cog_method][0], 1e-4))
    for failure in failures:
        print("FAIL", failure)
    print(
        f"in-plane CoG error, paper's camera-axis AABB / {config.cog_method}: "
        f"{np.median(ratios):.1f}x (median over scenes)"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
