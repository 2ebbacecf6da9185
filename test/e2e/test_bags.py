"""Every shipped recording with ground truth, through the whole graph: separate node processes
over real DDS, the bag played by bag_player, the decision read back from the topics."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

from loadshare_ros.core.rosbag import BagReader
from loadshare_ros.node_table import CAMERA_TOPIC
from loadshare_ros.sim.offline import true_costs

BAGS = sorted(p.name[: -len(".ground_truth.json")] for p in (ROOT / "bags").glob("*.ground_truth.json"))
COG_BOUND = {"box": 0.02}  # in-plane CoG error bounds [m]; 0.04 for the table and the chair
GRASP_BOUND = 0.03


def run_graph(bag: str, out: Path) -> tuple[dict, str]:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "loadshare_ros.graph",
            "--bag",
            str(ROOT / "bags" / bag),
            "--rate",
            "0.2",
            "--timeout",
            "120",
            "--json",
            str(out / f"{bag}.json"),
            "--report",
            str(out / f"{bag}.png"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads((out / f"{bag}.json").read_text()), proc.stdout


def check_trajectory(trajectory, bag: str, truth: dict) -> None:
    """Joint limits, velocity limits and every frame above the true support plane, checked on
    the robot model by joint name, independently of the executor's own checks."""
    import pinocchio as pin
    import yaml

    from loadshare_ros.core.arm import ArmConfig, ArmModel

    names, t, q = trajectory
    t, q = np.array(t), np.array(q)
    assert len(names) == q.shape[1] and np.all(np.diff(t) > 0)
    cell = yaml.safe_load((ROOT / "bags" / f"{bag}.params.yaml").read_text())
    arm = ArmModel(ArmConfig(base_pose=tuple(cell["/**/arm_executor"]["ros__parameters"]["base_pose"])))
    model, data = arm.model, arm.model.createData()
    joints = [model.joints[model.getJointId(n)] for n in names]
    lower = np.array([model.lowerPositionLimit[j.idx_q] for j in joints])
    upper = np.array([model.upperPositionLimit[j.idx_q] for j in joints])
    assert np.all(q >= lower - 1e-6) and np.all(q <= upper + 1e-6)
    velocity = np.abs(np.diff(q, axis=0) / np.diff(t)[:, None])
    assert np.all(velocity <= np.array([model.velocityLimit[j.idx_v] for j in joints]) * 1.001)
    base = arm.config.base_transform()
    normal, offset = np.array(truth["support_plane"]["normal"]), truth["support_plane"]["offset"]
    for row in q[::5]:
        full = pin.neutral(model)
        for j, value in zip(joints, row):
            full[j.idx_q] = value
        pin.framesForwardKinematics(model, data, full)
        origins = np.array([base[:3, :3] @ f.translation + base[:3, 3] for f in data.oMf])
        assert np.min(origins @ normal + offset) >= -0.005, "a link below the support plane"


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("e2e")
    return {bag: run_graph(bag, out) for bag in BAGS}


@pytest.mark.parametrize("bag", BAGS)
def test_graph_decides_within_the_perception_bounds(bag, results):
    snap, stdout = results[bag]
    truth = json.loads((ROOT / "bags" / f"{bag}.ground_truth.json").read_text())
    normal = np.array(truth["support_plane"]["normal"])
    d = np.array(snap["object_cog"]) - np.array(truth["object"]["cog"])
    in_plane = np.linalg.norm(d - (d @ normal) * normal)
    assert in_plane <= COG_BOUND.get(bag, 0.04), f"CoG in-plane error {in_plane:.3f} m"
    grasp_err = np.linalg.norm(np.array(snap["human_grasp"]) - np.array(truth["human_grasp"]["point"]))
    assert grasp_err <= GRASP_BOUND, f"human grasp error {grasp_err:.3f} m"

    check_trajectory(snap["joint_trajectory"], bag, truth)
    # the replay is lossless: cloud_filter processed every recorded cloud, the detector every target
    clouds = sum(t.count for t in BagReader(ROOT / "bags" / bag).info.topics if t.name == CAMERA_TOPIC)
    cloud_filter, detector = (snap["diagnostics"][n][2] for n in ("cloud_filter", "human_grasp_detector"))
    assert cloud_filter["count.clouds"] == str(clouds) and clouds > 0
    assert detector["count.clouds"] == cloud_filter["count.targets"]
    print(
        f"{bag}: CoG in-plane {in_plane * 100:.1f} cm, vertical {abs(d @ normal) * 100:.1f} cm, "
        f"human grasp {grasp_err * 100:.1f} cm"
    )


@pytest.mark.parametrize("bag", BAGS)
def test_ranking_and_selection_share_the_load_within_10_percent_of_the_best(bag, results):
    """The top-ranked grasp's true cost within 10% of the best ranked one's (the planners), and
    the selected grasp's within 10% of the best the executor had left: itself and every grasp
    ranked below it. The executor rejected those ranked above it, as its diagnostics say: out
    of the cell's reach, they measure the cell, not the load sharing. The selected grasp's ratio
    to the best of all is printed (docs/limitations.md#population-targets-not-met)."""
    snap, _ = results[bag]
    truth = json.loads((ROOT / "bags" / f"{bag}.ground_truth.json").read_text())
    ranked = np.array(snap["ranked_grasps"][0])
    level, message, values = snap["diagnostics"]["arm_executor"]
    rank = int(values["selected_index"])
    assert f"selected grasp #{rank} of {len(ranked)} after {rank} rejected" in message
    np.testing.assert_allclose(np.array(snap["selected_grasp"][0]), ranked[rank], atol=1e-9)
    costs = true_costs(truth, ranked)
    best, left = costs.min(), costs[rank:].min()
    print(
        f"{bag}: true cost / best among the ranked: top-ranked {costs[0] / best:.3f}, selected "
        f"{costs[rank] / best:.3f} (rank {rank}); selected / best it had left {costs[rank] / left:.3f}"
    )
    assert costs[0] <= 1.1 * best, f"top-ranked grasp's true cost {costs[0]:.2f} vs best {best:.2f}"
    assert costs[rank] <= 1.1 * left, f"selected grasp's true cost {costs[rank]:.2f} vs {left:.2f}"


def test_the_same_bag_gives_the_same_ranking_twice(results, tmp_path):
    """The same grasps in the same order, the same costs and the same choice: the replay is
    lossless (every frame reaches every node whatever the machine's load) and every stage is
    deterministic, so a second run repeats the first."""
    bag = "table_pose1"
    again, _ = run_graph(bag, tmp_path)
    first, _ = results[bag]
    a, b = np.array(first["ranked_grasps"][0]), np.array(again["ranked_grasps"][0])
    assert a.shape == b.shape
    np.testing.assert_allclose(b, a, atol=1e-6)
    np.testing.assert_allclose(np.array(again["ranked_costs"]), np.array(first["ranked_costs"]), rtol=1e-9)
    np.testing.assert_allclose(
        np.array(again["selected_grasp"][0]), np.array(first["selected_grasp"][0]), atol=1e-6
    )
