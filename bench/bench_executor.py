"""Executor benchmark: CPU milliseconds to walk a ranking and plan its first feasible grasp.

Each scene (the four recordings' scenes with their cell files, then population scenes with
static noise and their own cells) runs the core chain offline (``sim.offline``) up to the
ranking; then ``ArmModel.select`` is timed on that ranking, one thread, median over repeats.

Shipped: the planner as the executor runs it. Baseline: the same planner with
``core.arm.planner.WALK_BRANCHES = 0``, walking the lines from the grasp's first collision-free
IK branch only, as the executor did before it walked the others. Per scene it prints both times
and the selected grasp's true cost over the best ranked candidate's; then the scenes within 10%
of the best and the ratio of the summed times, shipped / baseline.

Run: python bench/bench_executor.py [--scenes 20] [--seed 0] [--repeats 3]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from loadshare_ros.core.arm import ArmModel  # noqa: E402
from loadshare_ros.core.arm import planner as planner_module  # noqa: E402
from loadshare_ros.sim import population  # noqa: E402
from loadshare_ros.sim.cell import cell_params  # noqa: E402
from loadshare_ros.sim.offline import executor_inputs, load_configs, run_scene, true_costs  # noqa: E402
from loadshare_ros.sim.scenes import make_scene  # noqa: E402
from loadshare_ros.sim.sequence import KINECT  # noqa: E402

PARAMS = ROOT / "config" / "loadshare.yaml"
RECORDINGS = ("box", "table_pose1", "table_pose2", "chair")
COST_BOUND = 1.1


@dataclasses.dataclass
class Case:
    name: str
    arm: ArmModel
    grasps: np.ndarray  # (N, 4, 4) ranked poses, cloud frame
    scene: object
    costs: np.ndarray  # (N,) true costs in ranking order


def cases(n_scenes: int, seed: int) -> list[Case]:
    """The rankings to select from: the recordings' scenes, then ``n_scenes`` population ones."""
    todo = [(name, make_scene(name), None, ROOT / "bags" / f"{name}.params.yaml", 0) for name in RECORDINGS]
    for s in range(seed, seed + n_scenes):
        draw = population.draw(s, population.NOISE_MODELS["static"])
        scene = population.build(draw)
        model = dataclasses.replace(KINECT, noise_persistence=draw.noise_persistence)
        todo.append((f"{draw.kind} {s}", scene, model, cell_params(scene), s))
    out = []
    for name, scene, model, cell, s in todo:
        configs = load_configs(PARAMS, cell)
        decision, _, truth = run_scene(scene, configs, model, s, executor=False)
        if decision.ranking is None or not len(decision.ranking.order):
            print(f"{name}: nothing ranked, left out")
            continue
        grasps, arm_scene = executor_inputs(decision)
        costs = true_costs(truth, decision.plan.positions[decision.ranking.order])
        out.append(Case(name, ArmModel(configs.arm), grasps, arm_scene, costs))
    return out


def timed_select(case: Case, repeats: int) -> tuple[float, float]:
    """(median CPU ms of a selection, the selected grasp's true cost over the best; inf: none)."""
    ms = []
    for _ in range(repeats):
        case.arm.planner.forget()  # each repeat plans every grasp
        start = time.process_time()
        plan, _ = case.arm.select(case.grasps, case.scene)
        ms.append(1e3 * (time.process_time() - start))
    ratio = case.costs[plan.index] / case.costs.min() if plan is not None else float("inf")
    return float(np.median(ms)), float(ratio)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenes", type=int, default=20, help="population scenes (static noise)")
    p.add_argument("--seed", type=int, default=0, help="first population seed")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    shipped_branches = planner_module.WALK_BRANCHES
    rows = []
    print(
        f"{'scene':18s} {'grasps':>6s} {'shipped ms':>10s} {'cost/best':>9s} "
        f"{'baseline ms':>11s} {'cost/best':>9s}"
    )
    for case in cases(args.scenes, args.seed):
        planner_module.WALK_BRANCHES = shipped_branches
        shipped = timed_select(case, args.repeats)
        planner_module.WALK_BRANCHES = 0
        baseline = timed_select(case, args.repeats)
        planner_module.WALK_BRANCHES = shipped_branches
        rows.append((shipped, baseline))
        print(
            f"{case.name:18s} {len(case.grasps):6d} {shipped[0]:10.0f} {shipped[1]:9.3f} "
            f"{baseline[0]:9.0f} {baseline[1]:9.3f}"
        )
    shipped_ms = np.array([r[0][0] for r in rows])
    baseline_ms = np.array([r[1][0] for r in rows])
    within = [sum(r[k][1] <= COST_BOUND for r in rows) for k in (0, 1)]
    print(
        f"within 10% of the best: shipped {within[0]}/{len(rows)}, baseline {within[1]}/{len(rows)}; "
        f"selection ms median {np.median(shipped_ms):.0f} / {np.median(baseline_ms):.0f}, "
        f"worst {shipped_ms.max():.0f} / {baseline_ms.max():.0f}"
    )
    print(f"ratio shipped / baseline, summed CPU time: {shipped_ms.sum() / baseline_ms.sum():.2f}")


if __name__ == "__main__":
    main()
