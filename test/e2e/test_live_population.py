"""Population scenes through the whole graph as a live camera feeds it: five node processes over
DDS, the recording played at 30 Hz with the live QoS (best effort, the newest two frames, no
lossless replay), the object alone for 2.7 s, then held; each scene's own cell file."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import ROOT

from loadshare_ros.sim.make_scene_bag import record_random_scene
from loadshare_ros.sim.offline import judge_snapshot

# A stool, a bench and a box with per-frame noise, whose top-ranked grasp the executor takes in
# the offline chain. Not every scene the offline chain decides is decided live: the live graph
# latches other frames, so other candidates. On table 503 all of them failed the executor; on
# stool 507, whose top-ranked approaches fail, the grasp executed varies from run to run
# (docs/limitations.md, live runs).
SEEDS = (519, 508, 515)


def run_live(seed: int, folder) -> tuple[dict, dict, str]:
    """Record population scene ``seed`` (2.7 s of the object alone) and play it into the graph."""
    bag, truth = record_random_scene(seed, folder, alone=80, hold=24)
    # 30 Hz, the live camera's QoS and fresh stamps: what a Kinect driver gives the graph
    live = ["--rate", "1.0", "--live-qos", "--restamp", "--timeout", "90"]
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "loadshare_ros.graph",
            "--bag",
            str(bag),
            *live,
            "--json",
            str(folder / "decision.json"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=200,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads((folder / "decision.json").read_text()), truth, proc.stdout


@pytest.mark.parametrize("seed", SEEDS)
def test_live_feed_of_a_population_scene_decides_within_the_bounds(seed, tmp_path):
    snap, truth, stdout = run_live(seed, tmp_path)
    kind = truth["population"]["kind"]
    figures, failures = judge_snapshot(snap, truth)
    print(f"{kind} {seed}: " + ", ".join(f"{k} {v:.3f}" for k, v in figures.items()))
    assert not failures, f"{kind} {seed}: {failures}\n{stdout[-2000:]}"
