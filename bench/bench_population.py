"""Population benchmark: the graph's decision on hundreds of random plausible scenes.

Each scene of ``loadshare_ros.sim.population`` (kind, size, yaw, camera view, human grasp, hand
approach, the per-scene cell) is simulated with each noise model ("static": a per-pixel field
fixed for the sequence plus flicker; "independent": new noise every frame) and run through the
core chain offline (``sim.offline``: cloud_filter's chain, the detector, the pre-planner, the
post-planner, the executor; no DDS), with one parameter file for every scene plus the scene's
cell file (the arm's base and the camera's mounting, as a calibration sets them). The decision
is judged against the ground truth with the bounds of ``sim.offline``.

Prints, per noise model, each target's success rate, the failure taxonomy (the first failing
stage and reason of each scene, and every failed check), and the seeds of the failed scenes
with the command that reproduces one. The last line: the share of graspable scenes decided, and
its ratio to the target (97%).

Run: python bench/bench_population.py [--scenes 200] [--seed 0] [--noise static independent]
     python bench/bench_population.py --scenes 1 --seed 17 --noise static -v   # one scene
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from collections import Counter
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per worker

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from loadshare_ros.sim import population  # noqa: E402
from loadshare_ros.sim.cell import cell_params  # noqa: E402
from loadshare_ros.sim.offline import load_configs, run_scene  # noqa: E402
from loadshare_ros.sim.sequence import KINECT  # noqa: E402

DECISION_TARGET = 0.97


def evaluate(task: tuple[int, str, str]) -> dict:
    """One scene: its draw, figures, failures and timings (a worker's job)."""
    seed, noise, params = task
    import dataclasses

    draw = population.draw(seed, population.NOISE_MODELS[noise])
    scene = population.build(draw)
    model = dataclasses.replace(KINECT, noise_persistence=draw.noise_persistence)
    configs = load_configs(params, cell_params(scene))
    start = time.perf_counter()
    decision, verdict, _ = run_scene(scene, configs, model, seed)
    return {
        "seed": seed,
        "noise": noise,
        "kind": draw.kind,
        "name": scene.name,
        "figures": verdict.figures,
        "failures": [list(f) for f in verdict.failures],
        "graspable": verdict.graspable,
        "decided": decision.selected is not None,
        "seconds": time.perf_counter() - start,
        "ms": decision.ms,
    }


def rate(rows: list[dict], ok) -> str:
    n = len(rows)
    k = sum(1 for r in rows if ok(r))
    return f"{k}/{n} ({100 * k / n:.1f}%)" if n else "-"


def fig(r: dict, name: str) -> float:
    value = r["figures"].get(name)
    return float("nan") if value is None else float(value)


def has(r: dict, *reasons: str) -> bool:
    return any(reason in reasons for _, reason in r["failures"])


def report(rows: list[dict], noise: str, params: str) -> float:
    """Print one noise model's table; returns the decided share of the graspable scenes."""
    graspable = [r for r in rows if r["graspable"]]
    latched = [r for r in graspable if "latch_frame" in r["figures"]]
    touched = [r for r in latched if "cog_error" in r["figures"]]
    ranked = [r for r in graspable if "top_cost_ratio" in r["figures"]]
    with_candidates = [r for r in graspable if fig(r, "candidates") > 0]
    ratios = np.array([fig(r, "top_cost_ratio") for r in ranked])
    print(
        f"\n## noise model '{noise}': {len(rows)} scenes, {len(graspable)} where a face fits the hand "
        f"({len(rows) - len(graspable)} impossible, counted apart)"
    )
    print("| target | measured | bound |\n|---|---|---|")
    print(f"| a decision (trajectory) | {rate(graspable, lambda r: r['decided'])} | >= 97% |")
    in_time = rate(graspable, lambda r: fig(r, "latch_frame") < 20 and not has(r, "latched_with_hand"))
    print(f"| latched within 20 frames of the first frame alone | {in_time} | all |")
    print(
        f"| CoG in the support plane (2 cm boxes, 4 cm others) | "
        f"{rate(graspable, lambda r: 'cog_error' in r['figures'] and not has(r, 'cog_off'))} | >= 95% |"
    )
    print(f"| human grasp <= 3 cm | {rate(graspable, lambda r: fig(r, 'grasp_error') <= 0.03)} | >= 95% |")
    print(
        f"| human grasp reported within 5 frames of the touch | "
        f"{rate(graspable, lambda r: fig(r, 'grasp_latency') <= 5)} | >= 95% |"
    )
    alone = sum(int(fig(r, "grasp_reports_alone") or 0) for r in touched)
    print(
        f"| human grasps reported on object-alone frames | {alone} frames in "
        f"{sum(1 for r in touched if fig(r, 'grasp_reports_alone') > 0)} scenes | 0 |"
    )
    print(
        f"| top-ranked true cost within 10% of the best candidate's | "
        f"{rate(ranked, lambda r: fig(r, 'top_cost_ratio') <= 1.1)} of the ranked | >= 95% |"
    )
    median = f"{100 * (np.median(ratios) - 1):.2f}%" if len(ratios) else "-"
    print(f"| top-ranked true cost over the best, median | +{median} | <= 2% |")
    off = sum(int(fig(r, "candidates_off_surface")) for r in with_candidates)
    print(
        f"| candidates more than 1 cm off the true surface | {off} in "
        f"{sum(1 for r in with_candidates if fig(r, 'candidates_off_surface') > 0)} of "
        f"{len(with_candidates)} scenes | 0 |"
    )
    print(
        f"| selected grasp within 10% of the best, per-scene cell | "
        f"{rate(graspable, lambda r: fig(r, 'selected_cost_ratio') <= 1.1)} | >= 90% |"
    )
    first = Counter(tuple(r["failures"][0]) for r in graspable if r["failures"])
    every = Counter(tuple(f) for r in graspable for f in r["failures"])
    print(
        f"\nfailure taxonomy ({noise}): stage / reason: scenes where it is the first failure, "
        f"scenes where it fails at all; the failed scenes' seeds"
    )
    for key, n in sorted(every.items(), key=lambda kv: (-first.get(kv[0], 0), -kv[1])):
        seeds = [r["seed"] for r in graspable if list(key) in r["failures"]]
        print(
            f"  {key[0]:12s} {key[1]:32s} {first.get(key, 0):4d} {n:4d}   seeds {seeds[:12]}"
            f"{' ...' if len(seeds) > 12 else ''}"
        )
    impossible = [r for r in rows if not r["graspable"]]
    if impossible:
        print(
            f"  impossible (no face fits the hand): seeds {[r['seed'] for r in impossible][:12]}, "
            f"decided on {sum(r['decided'] for r in impossible)}"
        )
    kinds = Counter(r["kind"] for r in graspable)
    decided = Counter(r["kind"] for r in graspable if r["decided"])
    print("  decided by kind: " + ", ".join(f"{k} {decided[k]}/{n}" for k, n in sorted(kinds.items())))
    failed = [r for r in graspable if r["failures"]]
    if failed:
        r = failed[0]
        print(
            f"  reproduce one: python bench/bench_population.py --scenes 1 --seed {r['seed']} "
            f"--noise {noise} -v"
        )
    return sum(r["decided"] for r in graspable) / max(len(graspable), 1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenes", type=int, default=200, help="scenes per noise model (seeds seed..seed+N-1)")
    p.add_argument("--seed", type=int, default=0, help="first scene seed")
    p.add_argument(
        "--noise", nargs="+", choices=sorted(population.NOISE_MODELS), default=["static", "independent"]
    )
    p.add_argument(
        "--params",
        default=str(ROOT / "config" / "loadshare.yaml"),
        help="the one parameter file of every scene (the cell's file is added)",
    )
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    p.add_argument("--json", type=Path, help="write every scene's figures here")
    p.add_argument("-v", "--verbose", action="store_true", help="print every scene's figures")
    args = p.parse_args(argv)

    tasks = [
        (seed, noise, args.params)
        for noise in args.noise
        for seed in range(args.seed, args.seed + args.scenes)
    ]
    start = time.perf_counter()
    rows: list[dict] = []
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        for r in pool.imap_unordered(evaluate, tasks):
            rows.append(r)
            if args.verbose:
                figures = {k: round(v, 4) if isinstance(v, float) else v for k, v in r["figures"].items()}
                print(f"{r['noise']} seed {r['seed']} {r['name']}: {figures} failures {r['failures']}")
    rows.sort(key=lambda r: (r["noise"], r["seed"]))
    seconds = time.perf_counter() - start
    print(
        f"# population benchmark: {args.scenes} scenes x {len(args.noise)} noise models, seeds "
        f"{args.seed}..{args.seed + args.scenes - 1}, params {Path(args.params).name} + each cell; "
        f"{seconds:.0f} s on {args.jobs} workers"
    )
    shares = {
        noise: report([r for r in rows if r["noise"] == noise], noise, args.params) for noise in args.noise
    }
    stage_ms = {
        k: np.median([r["ms"].get(k, 0.0) for r in rows])
        for k in ("cloud_filter", "detector", "preplanner", "executor")
    }
    print("\nmedian ms per scene: " + ", ".join(f"{k} {v:.0f}" for k, v in stage_ms.items()))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float) + "\n")
    worst = min(shares.values())
    print(
        "decided "
        + ", ".join(f"{n} {100 * s:.1f}%" for n, s in shares.items())
        + f" of the graspable scenes; worst / target {worst / DECISION_TARGET:.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
