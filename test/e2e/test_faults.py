"""Faults mid-lift over DDS (issue: reliability you can show): kill -9 of each node in turn while
the graph streams at 30 Hz, a camera that stalls, a planner that stalls. The graph, respawning
what dies, still decides within the bounds the same scene is held to without a fault; no output
carries a stamp its inputs did not; no process outlives the graph. (A stamp that jumps back, a
looped bag, is test_looped_bag.py.)"""

from __future__ import annotations

import pytest

from loadshare_ros.sim import faults
from loadshare_ros.sim.make_scene_bag import record_random_scene
from loadshare_ros.sim.offline import judge_snapshot

SEED = 515  # a box that the live graph decides (test_live_population.py)
HOLD = 300  # [frames] 10 s held: a respawned node is back with the hand still on the object,
# also on a loaded machine (docs/benchmarks.md#faults-mid-lift)
BACK_WITHIN = 15.0  # [s] from the fault to the faulty part's next output (a planner restarts idle)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("faults")
    return record_random_scene(SEED, folder, alone=80, hold=HOLD)


@pytest.mark.parametrize("fault", [None, *faults.FAULTS])
def test_the_graph_decides_through_the_fault(fault, scene, tmp_path):
    bag, truth = scene
    run = faults.run(bag, fault, tmp_path)
    log = run.output[-3000:]
    # what a second listener (faults' own) received after the fault: the graph's observer or the
    # node, when one of them misses an output
    assert run.returncode == 0, f"outputs after the fault {run.after}\n{log}"
    figures, failures = judge_snapshot(run.decision, truth)
    print(
        f"{fault}: back after {run.back_s} s, outputs after it {run.after}, "
        + ", ".join(f"{k} {v:.3f}" for k, v in figures.items())
    )
    assert not failures, f"{fault}: {failures}\n{log}"
    assert not run.stale, run.stale
    assert not run.orphans, f"processes alive after the graph: {run.orphans}"
    if fault is None:
        return
    assert run.back_s is not None and run.back_s <= BACK_WITHIN, (run.back_s, log)
    kind, name = fault.split(":", 1)
    if kind == "kill":
        assert f"respawned: {name} x1" in run.output, log
    if name == "human_grasp_detector":  # resumed from its state file: the same latch, not a new one
        assert run.after["object_cog"] == 1, run.after
