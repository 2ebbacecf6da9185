"""Fault benchmark: the whole graph decides through faults injected mid-lift.

Population scenes (boxes, stools, benches with per-frame noise; 2.7 s of the object alone, then
``--hold`` frames held, 5 s by default) stream into ``loadshare_graph --respawn`` at 30 Hz with
the live QoS and fresh stamps. Each fault of ``sim.faults.FAULTS`` runs once per scene: kill -9 of
each node in turn (respawned; the detector resumes from its state file), a camera that stalls for
3 s, a planner that stalls for 3 s. A run passes when the decision is within the bounds of the
population benchmark (CoG, human grasp, the selected grasp's true cost within 10% of the best), no
output carries a stamp its inputs did not, and no process outlives the graph. Baseline: the same
scenes without a fault. Printed: one row per fault (passed, time until the faulty part's next
output, its median and worst), the failures and the ratio of faulty runs decided within the bounds
to the baseline's.

The scenes are test_live_population.py's: ones the live graph decides without a fault every time
(a scene whose decision spreads without a fault would count the fault for its own spread).

    python bench/bench_faults.py [--seeds 519 508 515] [--faults kill:arm_executor ...]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from loadshare_ros.sim import faults  # noqa: E402
from loadshare_ros.sim.make_scene_bag import record_random_scene  # noqa: E402
from loadshare_ros.sim.offline import judge_snapshot  # noqa: E402

HOLD = 150  # [frames] held by default; a respawned node needs seconds to take a cloud again


def scene_bag(seed: int, folder: Path, hold: int = HOLD) -> tuple[Path, dict]:
    out = folder / str(seed)
    out.mkdir()
    return record_random_scene(seed, out, alone=80, hold=hold)


def verdict(run: faults.FaultRun, truth: dict) -> list[str]:
    """Why a run failed (empty: it passed)."""
    if run.returncode != 0:  # the graph's last line says why; faults' own listener, what came
        why = next((line for line in reversed(run.output.splitlines()) if line.strip()), "")
        return [f"loadshare_graph exit code {run.returncode} ({why}); outputs after the fault {run.after}"]
    _, failures = judge_snapshot(run.decision, truth)
    failures += run.stale + [f"orphan pid {p}" for p in run.orphans]
    if run.fault is not None and run.back_s is None:
        failures.append("the faulty part never published again")
    return failures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=[519, 508, 515],
        help="population scenes (bench_population.py seeds)",
    )
    parser.add_argument("--faults", nargs="+", default=list(faults.FAULTS), help="faults to inject")
    parser.add_argument("--hold", type=int, default=HOLD, help="frames held after the touch")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault(
        "FASTRTPS_DEFAULT_PROFILES_FILE",
        str(Path(__file__).resolve().parents[1] / "config" / "fastdds_shm.xml"),
    )
    start = time.monotonic()
    rows: dict[str | None, list[tuple[int, list[str], float | None]]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_faults_") as tmp:
        for seed in args.seeds:
            bag, truth = scene_bag(seed, Path(tmp), args.hold)
            for fault in [None, *args.faults]:
                run = faults.run(bag, fault, bag.parent)
                failures = verdict(run, truth)
                rows.setdefault(fault, []).append((seed, failures, run.back_s))
                print(
                    f"  seed {seed} {fault or 'no fault'}: {'passed' if not failures else failures}"
                    + (f", back after {run.back_s:.1f} s" if run.back_s is not None else ""),
                    flush=True,
                )
    print(f"\n{len(args.seeds)} scenes x {len(args.faults)} faults, {time.monotonic() - start:.0f} s")
    print(f"{'fault':26s} {'passed':>7s} {'back median':>12s} {'back worst':>11s}")
    for fault, results in rows.items():
        passed = sum(not f for _, f, _ in results)
        backs = [b for _, _, b in results if b is not None]
        median = f"{np.median(backs):.1f} s" if backs else "-"
        worst = f"{max(backs):.1f} s" if backs else "-"
        label = fault or "no fault (baseline)"
        print(f"{label:26s} {passed:>3d}/{len(results):<3d} {median:>12s} {worst:>11s}")
    for fault, results in rows.items():
        for seed, failures, _ in results:
            if failures:
                print(f"failed: {fault or 'no fault'} on seed {seed}: {'; '.join(failures)}")
    base = sum(not f for _, f, _ in rows[None])
    faulty = [not f for fault, results in rows.items() if fault is not None for _, f, _ in results]
    rate = float(np.mean(faulty)) if faulty else float("nan")
    print(
        f"ratio vs baseline: decided within the bounds {rate:.0%} of faulty runs, "
        f"{base / len(rows[None]):.0%} of runs without a fault"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
