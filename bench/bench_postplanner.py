"""Benchmark of the post-planner's ranking: the batched closed form against one OSQP solve per
candidate and pose (the generic QP the paper used), both through ``loadshare.rank``.

Checks first that both give the same ranking and costs, then times each on one core.
Target (issue 2): 10,000 candidates x 100 task poses in under 5 ms, >= 500x the per-candidate OSQP.

    python bench/bench_postplanner.py [--candidates 10000] [--poses 100] [--repeats 30]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core, as the target says

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from loadshare_ros.core.agents import Agent, lift_wrench  # noqa: E402
from loadshare_ros.core.loadshare import rank  # noqa: E402


def scene(n_candidates: int, n_poses: int, seed: int = 0):
    """A human grasp, candidates on a 0.8 x 0.6 x 0.3 m object, and a lift-and-carry task:
    the weight plus random accelerations and torques at every pose (a full-rank task)."""
    rng = np.random.default_rng(seed)
    human = np.array([0.4, 0.05, 0.1])
    cands = rng.uniform([-0.4, -0.3, -0.15], [0.4, 0.3, 0.15], (n_candidates, 3))
    poses = lift_wrench(2.0) + rng.normal(scale=[1.0, 1.0, 2.0, 0.2, 0.2, 0.2], size=(n_poses, 6))
    return human, cands, poses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=10_000)
    parser.add_argument("--poses", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument(
        "--osqp-candidates",
        type=int,
        default=20,
        help="candidates timed with the per-candidate OSQP baseline",
    )
    args = parser.parse_args()
    human, cands, poses = scene(args.candidates, args.poses)
    agents = ([Agent(1.0, 5.0)], Agent(1.0, 5.0))

    # 1. Check: both solvers agree on the subset the baseline is timed on.
    sub = cands[: args.osqp_candidates]
    start = time.perf_counter()
    generic = rank(human, sub, poses, *agents, solver="osqp")
    osqp_s = time.perf_counter() - start
    closed = rank(human, sub, poses, *agents)
    worst = float(np.max(np.abs(closed.costs - generic.costs) / generic.costs))
    if worst > 1e-8 or not np.array_equal(closed.order, generic.order):
        sys.exit(f"FAILED: closed form and OSQP disagree (worst relative cost difference {worst:.2e})")
    print(
        f"check: closed form == OSQP on {len(sub)} candidates x {len(poses)} poses "
        f"(worst relative cost difference {worst:.1e})"
    )

    # 2. Time the shipped ranking on the whole set, medians over repeats.
    times = []
    for _ in range(args.repeats + 3):
        start = time.perf_counter()
        rank(human, cands, poses, *agents)
        times.append(time.perf_counter() - start)
    times = np.array(times[3:])  # warm-up excluded
    median, p95 = np.median(times), np.percentile(times, 95)
    closed_rate = len(cands) / median
    osqp_rate = len(sub) / osqp_s
    print(
        f"closed form: {len(cands)} candidates x {len(poses)} poses ranked in {median * 1e3:.2f} ms "
        f"median, {p95 * 1e3:.2f} ms p95 ({closed_rate:,.0f} candidates/s; target < 5 ms)"
    )
    print(
        f"per-candidate OSQP: {len(sub)} candidates x {len(poses)} poses in {osqp_s:.2f} s "
        f"({osqp_rate:,.1f} candidates/s)"
    )
    print(f"ratio closed form / OSQP: {closed_rate / osqp_rate:,.0f}x candidates per second (target >= 500x)")


if __name__ == "__main__":
    main()
