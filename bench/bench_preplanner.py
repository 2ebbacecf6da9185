"""Pre-planner benchmark: milliseconds per object cloud on the simulated objects, one core.

The clouds are the first frame of each ``loadshare_ros.sim`` scene after the cloud_filter chain
(``core.target.extract_target``), plus the chair's cloud cut to 5,000 points (the issue's target:
<= 20 ms). Times are CPU milliseconds of one thread (see ``timed``). First the results are
checked (the box's faces against the true sides, the plan's candidates against the faces),
then ``plan_grasps`` (faces + grasps + collision checks) and ``fit_faces`` alone are timed,
median and p95 over repeats.

Baseline: the usual Open3D recipe for the same faces, repeated ``segment_plane`` (RANSAC with
the same distance and number of hypotheses, the inliers removed each round, up to the same
number of planes). It gives planes only (no connected patches, rectangles or grasps), so the
ratio on the last line compares plane extraction: fit_faces time / Open3D time.

Run: python bench/bench_preplanner.py [repeats]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, for Open3D as for numpy

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from loadshare_ros.core.faces import fit_faces  # noqa: E402
from loadshare_ros.core.grasps import PrePlannerConfig, plan_grasps  # noqa: E402
from loadshare_ros.core.target import CloudFilterConfig, extract_target  # noqa: E402
from loadshare_ros.sim.scenes import make_scene  # noqa: E402
from loadshare_ros.sim.sequence import KINECT, simulate  # noqa: E402

CONFIG = PrePlannerConfig()


def clouds() -> dict[str, tuple[np.ndarray, tuple[np.ndarray, np.ndarray], object]]:
    out = {}
    for name in ("box", "table_pose1", "table_pose2", "chair"):
        scene = make_scene(name)
        target = extract_target(next(simulate(scene, KINECT, 0, range(1))).xyz, CloudFilterConfig())
        out[name] = (target.points, (target.foot, target.plane[:3]), scene)
    pts, sup, scene = out["chair"]
    keep = np.random.default_rng(0).choice(len(pts), 5000, replace=False)
    out["chair_5000"] = (pts[np.sort(keep)], sup, scene)
    return out


def check(data) -> None:
    """The box's three visible faces have the true sides (1.5 cm); every candidate is on a face."""
    pts, sup, scene = data["box"]
    fit = fit_faces(pts, CONFIG.face_plane_distance, CONFIG.face_min_points, support=sup)
    size = np.sort(scene.parts[0].size)[::-1]
    truth = [np.array(s) for s in ((size[0], size[1]), (size[0], size[2]), (size[1], size[2]))]
    assert len(fit.faces) == 3, fit
    for face in fit.faces:
        assert min(np.abs(face.lengths - t).max() for t in truth) <= 0.015, face.lengths
    for name, (pts, sup, _) in data.items():
        plan = plan_grasps(pts, sup, CONFIG)
        assert len(plan) > 0, name
        for k in range(len(plan)):
            loc = plan.faces[plan.face[k]].local(plan.positions[k][None])[0]
            assert abs(loc[2]) < 1e-9 and np.all(np.abs(loc[:2]) <= plan.faces[plan.face[k]].lengths / 2)


def open3d_planes(pts: np.ndarray, o3d) -> int:
    """Repeated Open3D segment_plane with the pre-planner's face parameters; the number of planes."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
    planes = 0
    while planes < CONFIG.face_max_planes and len(cloud.points) >= CONFIG.face_min_points:
        _, inliers = cloud.segment_plane(CONFIG.face_plane_distance, 3, CONFIG.face_iterations)
        if len(inliers) < CONFIG.face_min_points:
            break
        cloud = cloud.select_by_index(inliers, invert=True)
        planes += 1
    return planes


def timed(fn, repeats: int) -> np.ndarray:
    """CPU milliseconds of each call: on a machine shared with other jobs, wall time measures
    the neighbours; with one thread, process time is the call's own cost."""
    fn()  # warm-up
    out = np.empty(repeats)
    for i in range(repeats):
        start = time.process_time()
        fn()
        out[i] = 1000.0 * (time.process_time() - start)
    return out


def main(repeats: int = 30) -> None:
    import open3d as o3d

    o3d.utility.random.seed(0)
    data = clouds()
    check(data)
    print("results checked: box faces within 1.5 cm of the true sides, candidates on their faces")
    print(
        f"{'cloud':12s} {'points':>6s} {'cands':>5s} {'plan ms (med/p95)':>18s} "
        f"{'faces ms':>9s} {'open3d ms':>9s}"
    )
    ratios = []
    for name, (pts, sup, _) in data.items():
        n = len(plan_grasps(pts, sup, CONFIG))
        plan_ms = timed(lambda p=pts, s=sup: plan_grasps(p, s, CONFIG), repeats)
        faces_ms = timed(
            lambda p=pts, s=sup: fit_faces(
                p,
                CONFIG.face_plane_distance,
                CONFIG.face_min_points,
                CONFIG.face_min_fill,
                CONFIG.face_max_planes,
                CONFIG.face_iterations,
                s,
            ),
            repeats,
        )
        o3d_ms = timed(lambda p=pts: open3d_planes(p, o3d), repeats)
        ratios.append(np.median(faces_ms) / np.median(o3d_ms))
        print(
            f"{name:12s} {len(pts):6d} {n:5d} {np.median(plan_ms):8.1f} / {np.percentile(plan_ms, 95):6.1f}"
            f"   {np.median(faces_ms):9.1f} {np.median(o3d_ms):9.1f}"
        )
    print(f"ratio fit_faces / Open3D repeated segment_plane (median over clouds): {np.median(ratios):.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 30)
