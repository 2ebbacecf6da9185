"""The graph's decision offline: the five nodes' core calls on a sequence of depth frames, in the
order the nodes make them, with no DDS; and its verdict against a scene's ground truth.

``decide(frames, configs)`` runs cloud_filter's chain and the detector on every frame, then the
pre-planner, the post-planner and the executor on what the detector latched and reported (as
the latched topics leave them once the hand holds still). ``judge(decision, truth, configs)``
checks it against the bounds of the population benchmark and names the first failing stage.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import yaml

from loadshare_ros.core.frames import frame_from_z, quat_to_matrix
from loadshare_ros.core.grasps import GraspError, GraspPlan, PrePlannerConfig, plan_grasps
from loadshare_ros.core.human_grasp import DetectorState, HumanGraspConfig, step
from loadshare_ros.core.loadshare import PostPlannerConfig, Ranking, RankingError, rank_about
from loadshare_ros.core.params import from_params
from loadshare_ros.core.target import CloudFilterConfig, TargetError, extract_target

# Bounds of the population benchmark (issue 14's targets): metres, frames, cost ratios.
COG_BOUND = {"box": 0.02}  # in the support plane (the box kind); others OTHER_COG_BOUND
OTHER_COG_BOUND = 0.04
GRASP_BOUND = 0.03
GRASP_LATENCY = 5  # frames after the touch
LATCH_LATENCY = 20  # frames after the first frame of the object alone
SURFACE_BOUND = 0.01
COST_BOUND = 1.10  # true cost over the best true cost among the candidates


@dataclasses.dataclass(frozen=True)
class Configs:
    """One config per node, as its parameter files set them."""

    cloud_filter: CloudFilterConfig = CloudFilterConfig()
    detector: HumanGraspConfig = HumanGraspConfig()
    preplanner: PrePlannerConfig = PrePlannerConfig()
    postplanner: PostPlannerConfig = PostPlannerConfig()
    arm: object = None  # core.arm.ArmConfig: imported only when the executor runs (Pinocchio)


SECTIONS = {
    "cloud_filter": ("cloud_filter", CloudFilterConfig),
    "human_grasp_detector": ("detector", HumanGraspConfig),
    "ega_preplanner": ("preplanner", PrePlannerConfig),
    "qp_postplanner": ("postplanner", PostPlannerConfig),
}


def load_configs(*param_files: str | Path | dict, executor: bool = True) -> Configs:
    """The nodes' configs from ROS 2 parameter files (or their parsed dicts), later ones
    overriding earlier ones (as ``--params-file`` given twice); sections named ``/**/<node>``
    or ``/<ns>/<node>``."""
    values: dict[str, dict] = {}
    for source in param_files:
        data = source if isinstance(source, dict) else yaml.safe_load(Path(source).read_text())
        for key, section in (data or {}).items():
            values.setdefault(key.split("/")[-1], {}).update(section.get("ros__parameters", {}))
    kwargs = {field: from_params(cls, values.get(node, {})) for node, (field, cls) in SECTIONS.items()}
    if executor:
        from loadshare_ros.core.arm import ArmConfig

        kwargs["arm"] = from_params(ArmConfig, values.get("arm_executor", {}))
    return Configs(**kwargs)


@dataclasses.dataclass
class Decision:
    """What the graph published for one sequence, and where it stopped.

    Attributes:
        targets: per frame, the target's point count, or the TargetError stage that ended it.
        latched_frame: frame the object was latched on, or None.
        cog: (3,) the latched CoG [m], or None.
        plane: (point (3,), up normal (3,)) of the latching frame's support plane, or None.
        grasp_reports: (frame, (3,) grasp) of every frame that published a human grasp.
        plan: the pre-planner's candidates (None when it did not run or failed: ``errors``).
        ranking: the post-planner's ranking of ``plan``'s candidates.
        selected: index into ``plan`` of the executed grasp, or None.
        rejections: the executor's (rank, reason, detail) of the grasps it rejected.
        errors: stage -> message of the stages that raised.
        ms: stage -> milliseconds spent (the frame stages summed over frames).
    """

    targets: list = dataclasses.field(default_factory=list)
    latched_frame: int | None = None
    cog: np.ndarray | None = None
    plane: tuple[np.ndarray, np.ndarray] | None = None
    grasp_reports: list = dataclasses.field(default_factory=list)
    plan: GraspPlan | None = None
    ranking: Ranking | None = None
    selected: int | None = None
    rejections: list = dataclasses.field(default_factory=list)
    errors: dict = dataclasses.field(default_factory=dict)
    ms: dict = dataclasses.field(default_factory=dict)
    object_cloud: np.ndarray | None = None

    @property
    def grasp(self) -> np.ndarray | None:
        """The last human grasp published (the one the planners end with)."""
        return self.grasp_reports[-1][1] if self.grasp_reports else None

    def _time(self, stage: str, start: float) -> None:
        self.ms[stage] = self.ms.get(stage, 0.0) + 1000.0 * (time.perf_counter() - start)


def decide(frames: Iterable[np.ndarray], configs: Configs, executor: bool = True) -> Decision:
    """Run the graph's stages on (H, W, 3) or (N, 3) camera-frame clouds, in order.

    Bad frames are what the nodes make of them: a TargetError drops the frame, the detector
    keeps its state. The planners run once, on the final latched inputs.
    """
    out = Decision()
    state = DetectorState()
    for k, xyz in enumerate(frames):
        start = time.perf_counter()
        try:
            target = extract_target(xyz, configs.cloud_filter)
        except TargetError as exc:
            out.targets.append(exc.stage)
            continue
        finally:
            out._time("cloud_filter", start)
        out.targets.append(len(target.points))
        start = time.perf_counter()
        plane = (target.foot, target.plane[:3])
        state, update = step(state, target.points, plane, configs.detector)
        out._time("detector", start)
        if update.latched:
            out.latched_frame, out.cog, out.plane = k, state.reference.cog, plane
            out.object_cloud = state.reference.cloud
        if update.grasp is not None:
            out.grasp_reports.append((k, update.grasp))
    if out.latched_frame is None:
        return out
    start = time.perf_counter()
    try:
        out.plan = plan_grasps(out.object_cloud, out.plane, configs.preplanner, out.grasp)
    except GraspError as exc:
        out.errors["preplanner"] = str(exc)
        return out
    finally:
        out._time("preplanner", start)
    if out.grasp is None or not len(out.plan):
        return out
    start = time.perf_counter()
    try:
        out.ranking = rank_in_object_frame(
            configs.postplanner, out.cog, out.plane[1], out.grasp, out.plan.positions
        )
    except RankingError as exc:
        out.errors["postplanner"] = str(exc)
        return out
    finally:
        out._time("postplanner", start)
    if executor and len(out.ranking.order):
        start = time.perf_counter()
        _execute(out, configs)
        out._time("executor", start)
    return out


def rank_in_object_frame(
    config: PostPlannerConfig, cog: np.ndarray, normal: np.ndarray, human: np.ndarray, candidates: np.ndarray
) -> Ranking:
    """The post-planner's ranking in the object frame at ``cog``, z along the support normal and
    x from the camera's x (the support_plane pose's axes), positions in the camera frame."""
    axes = frame_from_z(np.asarray(normal, float), x_hint=(1.0, 0.0, 0.0))
    return rank_about(config, cog, axes, human, candidates)


def executor_inputs(out: Decision):
    """The executor's inputs from a decision ranked by the post-planner: the ranked grasp poses
    (N, 4, 4), best first, and the arm's scene (the support plane and the object's boxes)."""
    from loadshare_ros.core.arm import grasp_transforms, scene_of

    order = out.ranking.order
    point, normal = out.plane
    scene = scene_of(point, frame_from_z(normal, x_hint=(1.0, 0.0, 0.0)), out.object_cloud)
    return grasp_transforms(out.plan.positions[order], out.plan.quats[order]), scene


def _execute(out: Decision, configs: Configs) -> None:
    from loadshare_ros.core.arm import ArmError, ArmModel

    order = out.ranking.order
    try:
        plan, out.rejections = ArmModel(configs.arm).select(*executor_inputs(out))
    except ArmError as exc:
        out.errors["executor"] = str(exc)
        return
    if plan is not None:
        out.selected = int(order[plan.index])


# ---- the verdict against the ground truth ---------------------------------------------------


def true_costs(truth: dict, positions: np.ndarray, config: PostPlannerConfig | None = None) -> np.ndarray:
    """(N,) costs of grasps at ``positions`` (camera frame) from the true CoG and human grasp."""
    config = config or PostPlannerConfig()
    normal = np.array(truth["support_plane"]["normal"])
    return rank_in_object_frame(
        dataclasses.replace(config, human_clearance=0.0),
        truth["object"]["cog"],
        normal,
        truth["human_grasp"]["point"],
        positions,
    ).costs


def surface_distance(truth: dict, points: np.ndarray) -> np.ndarray:
    """(N,) distance [m] of camera-frame points to the nearest surface of the object's parts."""
    points = np.atleast_2d(points)
    best = np.full(len(points), np.inf)
    for part in truth["object"]["parts"]:
        local = (points - np.array(part["center"])) @ quat_to_matrix(np.array(part["quaternion"]))
        half = np.array(part["size"]) / 2
        if part["shape"] == "cylinder":  # (radial, axial) of a solid cylinder along its z
            local = np.column_stack([np.linalg.norm(local[:, :2], axis=1), local[:, 2]])
            half = np.array([half[0], half[2]])
        excess = np.abs(local) - half
        outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
        inside = -np.max(excess, axis=1)  # > 0 inside: the depth to the nearest face
        best = np.minimum(best, np.where(outside > 0, outside, inside))
    return best


@dataclasses.dataclass(frozen=True)
class Verdict:
    """One scene's figures and checks.

    Attributes:
        figures: name -> value (errors [m], latencies [frames], cost ratios), NaN where unknown.
        failures: (stage, reason) of every check that failed, in the graph's order.
        graspable: the ground truth says some face fits the open hand.
    """

    figures: dict
    failures: tuple
    graspable: bool

    @property
    def first(self) -> tuple[str, str] | None:
        return self.failures[0] if self.failures else None


def cog_error(truth: dict, cog) -> tuple[float, bool]:
    """The estimated ``cog``'s distance [m] from the true one in the support plane, and whether it
    is within the object kind's bound."""
    kind = truth.get("population", {}).get("kind", truth["scene"])
    normal = np.array(truth["support_plane"]["normal"])
    d = np.asarray(cog) - np.array(truth["object"]["cog"])
    error = float(np.linalg.norm(d - (d @ normal) * normal))
    return error, error <= COG_BOUND.get(kind, OTHER_COG_BOUND)


def judge(decision: Decision, truth: dict) -> Verdict:
    """Check a decision against the ground truth (bounds at the top of this module)."""
    frames = truth["frames"]
    alone_end, touch = frames["alone"][1], frames["touch"]
    fig: dict = {}
    fail: list[tuple[str, str]] = []
    graspable = bool(truth.get("graspable", {}).get("any", True))

    misses = [t for t in decision.targets if isinstance(t, str)]
    fig["frames_without_target"] = len(misses)
    if decision.latched_frame is None:
        stage = max(set(misses), key=misses.count) if len(misses) > len(decision.targets) / 2 else None
        fail.append(("cloud_filter", f"no_target_{stage}") if stage else ("detector", "never_latched"))
        return Verdict(fig, tuple(fail), graspable)
    fig["latch_frame"] = decision.latched_frame
    if decision.latched_frame > alone_end:
        fail.append(("detector", "latched_with_hand"))
    elif decision.latched_frame >= LATCH_LATENCY:
        fail.append(("detector", "latched_late"))
    fig["cog_error"], cog_ok = cog_error(truth, decision.cog)
    if not cog_ok:
        fail.append(("detector", "cog_off"))
    early = [k for k, _ in decision.grasp_reports if k <= alone_end]
    fig["grasp_reports_alone"] = len(early)
    if early:
        fail.append(("detector", "grasp_on_object_alone"))
    if decision.grasp is None:
        fail.append(("detector", "no_human_grasp"))
    else:
        fig["grasp_latency"] = decision.grasp_reports[0][0] - touch if not early else float("nan")
        fig["grasp_error"] = float(np.linalg.norm(decision.grasp - np.array(truth["human_grasp"]["point"])))
        if fig["grasp_error"] > GRASP_BOUND:
            fail.append(("detector", "grasp_off"))
        if not early and fig["grasp_latency"] > GRASP_LATENCY:
            fail.append(("detector", "grasp_late"))
    if "preplanner" in decision.errors:
        fail.append(("preplanner", "error"))
    plan = decision.plan
    if plan is None:
        return Verdict(fig, tuple(fail), graspable)
    fig["candidates"] = len(plan)
    if not len(plan):
        fail.append(("preplanner", "no_candidates"))
        return Verdict(fig, tuple(fail), graspable)
    off = surface_distance(truth, plan.positions)
    fig["surface_error"] = float(off.max())
    fig["candidates_off_surface"] = int(np.sum(off > SURFACE_BOUND))
    if fig["candidates_off_surface"]:
        fail.append(("preplanner", "off_surface"))
    ranking = decision.ranking
    if ranking is None or not len(ranking.order):
        fail.append(("postplanner", "nothing_ranked" if ranking is not None else "not_run"))
        return Verdict(fig, tuple(fail), graspable)
    costs = true_costs(truth, plan.positions[ranking.order])
    best = costs.min()
    fig["top_cost_ratio"] = float(costs[0] / best)
    if fig["top_cost_ratio"] > COST_BOUND:
        fail.append(("postplanner", "top_ranked_off"))
    if decision.selected is None:
        reasons = [r for _, r, _ in decision.rejections] or ["not_run"]
        fail.append(("executor", f"none_reachable_{max(set(reasons), key=reasons.count)}"))
    else:
        chosen = int(np.flatnonzero(ranking.order == decision.selected)[0])
        fig["selected_rank"] = chosen
        fig["selected_cost_ratio"] = float(costs[chosen] / best)
        if fig["selected_cost_ratio"] > COST_BOUND:
            fail.append(("executor", "selected_off"))
    return Verdict(fig, tuple(fail), graspable)


def judge_snapshot(snapshot: dict, truth: dict) -> tuple[dict, list[str]]:
    """Check the running graph's decision (``loadshare_graph --json``) against the ground truth:
    the CoG, the human grasp and the selected grasp's true cost against the best ranked one's.
    Returns (figures, failures); no failure is a decision within the bounds."""
    if not snapshot.get("joint_trajectory"):
        return {}, ["no decision (no joint_trajectory)"]
    error, cog_ok = cog_error(truth, snapshot["object_cog"])
    fig = {
        "cog_error": error,
        "grasp_error": float(
            np.linalg.norm(np.array(snapshot["human_grasp"]) - np.array(truth["human_grasp"]["point"]))
        ),
    }
    ranked, selected = np.array(snapshot["ranked_grasps"][0]), np.array(snapshot["selected_grasp"][0])
    costs = true_costs(truth, np.vstack([ranked, selected]))
    fig["selected_cost_ratio"] = float(costs[-1] / costs[:-1].min())
    failures = []
    if not cog_ok:
        failures.append(f"CoG in-plane error {fig['cog_error']:.3f} m")
    if fig["grasp_error"] > GRASP_BOUND:
        failures.append(f"human grasp error {fig['grasp_error']:.3f} m")
    if fig["selected_cost_ratio"] > COST_BOUND:
        failures.append(f"selected grasp's true cost {fig['selected_cost_ratio']:.3f} x the best")
    return fig, failures


def run_scene(
    scene, configs: Configs, model=None, seed: int = 0, executor: bool = True
) -> tuple[Decision, Verdict, dict]:
    """Simulate ``scene`` (a ``sim.scenes.Scene``) with the Kinect ``model`` and noise ``seed``,
    decide on its frames and judge the decision: (decision, verdict, ground truth)."""
    from loadshare_ros.sim.sequence import KINECT, ground_truth, simulate

    model = model or KINECT
    truth = ground_truth(scene, model, seed)
    decision = decide((frame.xyz for frame in simulate(scene, model, seed)), configs, executor)
    return decision, judge(decision, truth), truth
