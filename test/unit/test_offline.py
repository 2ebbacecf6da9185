"""The graph's decision offline (sim.offline) on population scenes: the CI-sized population run,
and the verdict's own checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import PARAMS_FILE

from loadshare_ros.sim import population
from loadshare_ros.sim.cell import cell_params
from loadshare_ros.sim.offline import (
    Decision,
    judge,
    load_configs,
    run_scene,
    surface_distance,
    true_costs,
)
from loadshare_ros.sim.scenes import make_scene
from loadshare_ros.sim.sequence import KINECT, ground_truth

# Seeds apart from the benchmark's 0..199, both noise models in turn: a CI-sized population.
SEEDS = range(500, 520)


@pytest.fixture(scope="module")
def verdicts() -> list:
    out = []
    for i, seed in enumerate(SEEDS):
        draw = population.draw(seed, 1.0 if i % 2 == 0 else 0.0)
        scene = population.build(draw)
        configs = load_configs(PARAMS_FILE, cell_params(scene))
        model = dataclasses.replace(KINECT, noise_persistence=draw.noise_persistence)
        decision, verdict, _ = run_scene(scene, configs, model, seed)
        out.append((draw, decision, verdict))
        print(seed, draw.kind, verdict.failures)
    return out


def share(verdicts, ok) -> float:
    return sum(1 for v in verdicts if ok(*v)) / len(verdicts)


def test_population_scenes_latch_without_a_hand_and_never_see_one_alone(verdicts):
    for draw, decision, verdict in verdicts:
        assert decision.latched_frame is not None and decision.latched_frame < 20, (draw.seed, verdict)
        assert verdict.figures["grasp_reports_alone"] == 0, draw.seed


def test_population_perception_and_ranking_hold_their_measured_rates(verdicts):
    """Regression guards at what this release measures on these 20 scenes (the targets and the
    full population's figures: docs/benchmarks.md, bench/bench_population.py)."""
    assert (
        share(
            verdicts, lambda d, dec, v: "cog_error" in v.figures and ("detector", "cog_off") not in v.failures
        )
        >= 0.85
    )
    assert share(verdicts, lambda d, dec, v: v.figures.get("grasp_error", 1.0) <= 0.03) >= 0.85
    ranked = [v for v in verdicts if "top_cost_ratio" in v[2].figures]
    assert len(ranked) >= 12
    assert share(ranked, lambda d, dec, v: v.figures["top_cost_ratio"] <= 1.1) >= 0.9


def test_population_decisions_hold_their_measured_rate(verdicts):
    # this release: 19 of the 20 decided, 15 of them within 10% of the best candidate's cost
    assert share(verdicts, lambda d, dec, v: dec.selected is not None) >= 0.9
    assert (
        share(
            verdicts,
            lambda d, dec, v: dec.selected is not None and ("executor", "selected_off") not in v.failures,
        )
        >= 0.7
    )


def test_surface_distance_of_a_box_and_a_cylinder():
    truth = ground_truth(make_scene("box"), KINECT, 0)
    part = truth["object"]["parts"][0]
    centre, half = np.array(part["center"]), np.array(part["size"]) / 2
    from loadshare_ros.core.frames import quat_to_matrix

    rot = quat_to_matrix(np.array(part["quaternion"]))
    local = np.array(
        [
            [half[0], 0.0, 0.0],
            [half[0] + 0.02, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [half[0] + 0.03, half[1] + 0.04, 0.0],
        ]
    )
    np.testing.assert_allclose(
        surface_distance(truth, centre + local @ rot.T), [0.0, 0.02, half.min(), 0.05], atol=1e-6
    )
    cylinder = {
        "object": {
            "parts": [
                {
                    "center": [0, 0, 0],
                    "quaternion": [0, 0, 0, 1],
                    "size": [0.2, 0.2, 0.4],
                    "shape": "cylinder",
                }
            ]
        }
    }
    np.testing.assert_allclose(
        surface_distance(cylinder, [[0.13, 0, 0], [0, 0, 0.25], [0.05, 0, 0]]), [0.03, 0.05, 0.05], atol=1e-9
    )


def test_true_costs_put_the_truth_optimum_first():
    truth = ground_truth(make_scene("table_pose1"), KINECT, 0)
    human, cog = np.array(truth["human_grasp"]["point"]), np.array(truth["object"]["cog"])
    mirrored = 2 * cog - human  # opposite the human through the CoG: shares the load evenly
    costs = true_costs(truth, np.array([mirrored, human + 0.3 * (cog - human), cog + [0.3, 0, 0]]))
    assert np.argmin(costs) == 0


def test_judge_names_the_first_failing_stage():
    truth = ground_truth(make_scene("box"), KINECT, 0)
    assert judge(Decision(targets=["plane"] * 10), truth).first == ("cloud_filter", "no_target_plane")
    assert judge(Decision(targets=[100] * 10), truth).first == ("detector", "never_latched")
    late = Decision(
        targets=[100] * 30,
        latched_frame=truth["frames"]["touch"],
        cog=np.array(truth["object"]["cog"]),
        plane=(np.zeros(3), np.array(truth["support_plane"]["normal"])),
    )
    assert judge(late, truth).first == ("detector", "latched_with_hand")
