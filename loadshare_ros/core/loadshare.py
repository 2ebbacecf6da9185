"""Load-sharing ranking of candidate grasps: the QP of eqs. (5)-(8), batched over candidates.

Each agent i grasps the object at p_i (object frame: origin at the centre of gravity, z up the
support normal) and applies the wrench x_i = [f_i; tau_i] (tau_i about its own grasp point). For
one task wrench w = [f_t; tau_t] the agents minimise

    c = sum_i e_i^2 (|f_i|^2 + omega_i^2 |tau_i|^2)
    s.t. sum_i f_i = f_t,   sum_i p_i x f_i + tau_i = tau_t          (E x = w)

The human has e = 1, the robot e = epsilon. The minimum is w^T M^-1 w with M = E Q^-1 E^T (6x6);
summed over the K poses of a task the cost is trace(M^-1 sum_k w_k w_k^T): K poses cost no more
than one.

This module holds the post-planner's parameters and the ranking (``rank``); the agents and the
task are ``core.agents``, the closed form batched over the candidates ``core.normal_system``.
Force and torque limits make the problem an inequality QP; it is solved with OSQP
(``core.limited_qp``) only for the candidates whose closed-form optimum breaks a limit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from loadshare_ros.core.agents import GRAVITY, Agent, lift_wrench, wrench_second_moment
from loadshare_ros.core.errors import ConfigError, LoadshareError
from loadshare_ros.core.limited_qp import apply_limits, solve_limited
from loadshare_ros.core.normal_system import agent_wrenches, normal_system, total_cost
from loadshare_ros.core.params import check_ranges, param
from loadshare_ros.core.pointcloud import MAX_COORDINATE, measured_mask


class RankingError(LoadshareError):
    """Inputs the load-sharing QP cannot rank (non-finite positions, empty task...)."""


@dataclasses.dataclass(frozen=True)
class PostPlannerConfig:
    """Parameters of the post-planner (``qp_postplanner`` node, ``config/loadshare.yaml``)."""

    epsilon: float = param(
        1.0,
        "epsilon",
        "desired effort ratio robot/human (1 = equal shares; < 1 gives the robot more load)",
        1e-3,
        1e3,
    )
    omega_human: float = param(
        5.0, "omega_human", "torque-vs-force weight of the human hand [1/m], about 1 / hand size", 1e-3, 1e3
    )
    omega_robot: float = param(
        5.0,
        "omega_robot",
        "torque-vs-force weight of the robot hand [1/m], about 1 / gripper size",
        1e-3,
        1e3,
    )
    mass: float = param(
        1.0,
        "mass",
        "object mass [kg] for the lift task (the ranking does not depend on it without force limits)",
        1e-6,
        1e4,
    )
    task: str = param(
        "lift",
        "task",
        "task wrenches: 'lift' (weight up the support normal) or 'custom' (task_wrenches)",
        choices=("lift", "custom"),
    )
    task_wrenches: tuple = param(
        (0.0, 0.0, GRAVITY, 0.0, 0.0, 0.0),
        "task_wrenches",
        "custom task: flat list of 6-vectors [fx fy fz tx ty tz] in the object frame [N, N m], one per pose",
    )
    human_clearance: float = param(
        0.10,
        "human_clearance",
        "candidates closer than this to the human grasp are dropped for safety [m]",
        0.0,
        10.0,
    )
    robot_max_force: float = param(0.0, "robot.max_force", "largest robot force [N], 0 = unlimited", 0.0, 1e5)
    robot_max_torque: float = param(
        0.0, "robot.max_torque", "largest robot torque [N m], 0 = unlimited", 0.0, 1e5
    )
    human_max_force: float = param(0.0, "human.max_force", "largest human force [N], 0 = unlimited", 0.0, 1e5)
    cog_sigma: float = param(
        0.0, "cog_sigma", "isotropic std. dev. of the CoG estimate [m]; > 0 ranks by expected cost", 0.0, 1.0
    )
    solver: str = param(
        "closed_form",
        "solver",
        "'closed_form' (batched, OSQP only where a limit "
        "is active) or 'osqp' (one QP per candidate and pose)",
        choices=("closed_form", "osqp"),
    )

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.task == "custom":
            w = np.asarray(self.task_wrenches, dtype=float)
            if w.size == 0 or w.size % 6:
                raise ConfigError(
                    f"task_wrenches must hold a multiple of 6 values (one 6-vector per pose), got {w.size}"
                )
            if not np.all(np.isfinite(w)):
                raise ConfigError("task_wrenches must be finite")

    def human(self) -> Agent:
        return Agent(1.0, self.omega_human, self.human_max_force, 0.0)

    def robot(self) -> Agent:
        return Agent(self.epsilon, self.omega_robot, self.robot_max_force, self.robot_max_torque)

    def wrenches(self) -> np.ndarray:
        """(K, 6) task wrenches in the object frame [N, N m]."""
        if self.task == "lift":
            return lift_wrench(self.mass)
        return np.asarray(self.task_wrenches, dtype=float).reshape(-1, 6)


@dataclasses.dataclass(frozen=True)
class Ranking:
    """The ranking of N candidates for the new agent.

    Attributes:
        order: (R,) indices of the ranked candidates, ascending total cost (index 0 = best);
            candidates that are too close to a placed agent or cannot meet the limits are left out.
        costs: (N,) total (expected) cost per candidate; inf where not ranked.
        wrenches: (N, n, 6) optimal [f, tau] of each agent (placed agents first, the new one last)
            at the first task pose, object frame [N, N m]; NaN where not ranked.
        robot_share: (N,) the new agent's force along the first task force over its magnitude
            squared (for a lift: the fraction of the weight it carries); NaN where not ranked.
        internal_force: (N,) squeeze between the first agent and the new one [N]: half the
            difference of their forces along the line joining them, > 0 pushing together.
        too_close: (N,) bool, dropped by the clearance rule.
        infeasible: (N,) bool, dropped because no wrenches meet the limits.
        limited: (N,) bool, a limit was active and the candidate was solved with OSQP.
    """

    order: np.ndarray
    costs: np.ndarray
    wrenches: np.ndarray
    robot_share: np.ndarray
    internal_force: np.ndarray
    too_close: np.ndarray
    infeasible: np.ndarray
    limited: np.ndarray


def solve_qp(positions: np.ndarray, agents: Sequence[Agent], wrench: np.ndarray) -> tuple[float, np.ndarray]:
    """The equality-only QP for one configuration and task wrench, by OSQP (the generic path).

    Returns:
        (cost, x) with x (6n,).
    """
    result = solve_limited(
        positions, [dataclasses.replace(a, max_force=0.0, max_torque=0.0) for a in agents], wrench
    )
    if result is None:  # cannot happen without limits: E has full row rank
        raise RankingError("OSQP failed on an equality-only problem")
    return result


def _checked(
    fixed_positions: np.ndarray,
    candidates: np.ndarray,
    wrenches: np.ndarray,
    fixed_agents: Sequence[Agent],
    solver: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``rank``'s positions (M, 3), candidates (N, 3) and wrenches (K, 6) as float arrays.

    Raises:
        RankingError: see ``rank``.
    """
    fixed = np.asarray(fixed_positions, dtype=float).reshape(-1, 3)
    cand = np.asarray(candidates, dtype=float).reshape(-1, 3)
    w = np.asarray(wrenches, dtype=float).reshape(-1, 6)
    if len(fixed) != len(fixed_agents) or len(fixed) == 0:
        raise RankingError(f"{len(fixed)} placed positions for {len(fixed_agents)} placed agents")
    if not (np.all(np.isfinite(fixed)) and np.all(np.isfinite(cand)) and np.all(np.isfinite(w))):
        raise RankingError("non-finite grasp position or task wrench")
    if len(w) == 0:
        raise RankingError("the task has no wrench")
    if solver not in ("closed_form", "osqp"):
        raise RankingError(f"unknown solver {solver!r}")
    return fixed, cand, w


def rank(
    fixed_positions: np.ndarray,
    candidates: np.ndarray,
    wrenches: np.ndarray,
    fixed_agents: Sequence[Agent],
    new_agent: Agent,
    cog_sigma: float = 0.0,
    clearance: float = 0.0,
    solver: str = "closed_form",
) -> Ranking:
    """Rank candidate grasps of a new agent, the placed agents fixed (sequential protocol).

    Args:
        fixed_positions: (M, 3) grasp positions of the agents already placed (the human first),
            relative to the CoG, object frame [m].
        candidates: (N, 3) candidate grasp positions of the new agent, same frame [m].
        wrenches: (K, 6) task wrenches, object frame [N, N m].
        fixed_agents: the M placed agents; new_agent: the one being placed.
        cog_sigma: isotropic std. dev. of the CoG [m]; > 0 ranks by expected cost.
        clearance: candidates closer than this to a placed agent are dropped [m].
        solver: 'closed_form' (batched, OSQP only where a limit is active) or 'osqp' (one QP
            per candidate and pose: the generic formulation, much slower).
    Returns:
        The ranking.
    Raises:
        RankingError: non-finite or mis-shaped inputs, or an empty task.
    """
    fixed, cand, w = _checked(fixed_positions, candidates, wrenches, fixed_agents, solver)
    agents = [*fixed_agents, new_agent]
    n_cand = len(cand)
    too_close = np.zeros(n_cand, dtype=bool)
    if clearance > 0 and n_cand:
        dist = np.linalg.norm(cand[:, None, :] - fixed[None], axis=2)
        too_close = np.any(dist < clearance, axis=1)

    system = normal_system(fixed, fixed_agents, cand, new_agent)
    wrench0 = agent_wrenches(system, w[0])
    infeasible = np.zeros(n_cand, dtype=bool)
    limited = np.zeros(n_cand, dtype=bool)
    if solver == "closed_form":
        costs = total_cost(system, wrench_second_moment(w, cog_sigma))
        if any(a.limited for a in agents):
            apply_limits(system, w, costs, wrench0, infeasible, limited, ~too_close)
    else:
        # The CoG term (zero unless cog_sigma > 0) has no limits: it stays in closed form.
        costs = total_cost(system, wrench_second_moment(w, cog_sigma) - w.T @ w)
        for j in np.flatnonzero(~too_close):
            for k, wk in enumerate(w):
                result = solve_limited(system.configuration(j), agents, wk)
                if result is None:
                    infeasible[j] = True
                    break
                costs[j] += result[0]
                if k == 0:
                    wrench0[j] = result[1].reshape(-1, 6)
        limited[:] = any(a.limited for a in agents)

    ranked = ~(too_close | infeasible)
    costs = np.where(ranked, costs, np.inf)
    order = np.flatnonzero(ranked)
    order = order[np.argsort(costs[order])]

    wc = wrench0.transpose(1, 2, 0)  # (n, 6, N): contiguous when the closed form made it
    wc[:, :, ~ranked] = np.nan
    f_task = w[0, :3]
    with np.errstate(invalid="ignore", divide="ignore"):
        share = f_task @ wc[-1, :3] / (f_task @ f_task)
        line = system.candidates - fixed[0][:, None]
        internal = (
            0.5 * np.sum((wc[0, :3] - wc[-1, :3]) * line, axis=0) / np.sqrt(np.sum(line * line, axis=0))
        )
    return Ranking(order, costs, wrench0, share, internal, too_close, infeasible, limited)


def rank_about(
    config: PostPlannerConfig, origin: np.ndarray, axes: np.ndarray, human: np.ndarray, candidates: np.ndarray
) -> Ranking:
    """The post-planner's ranking of candidate grasp points for the human's grasp (``rank`` with
    the config's task, agents, CoG sigma, clearance and solver).

    Args:
        origin: (3,) the object frame's origin, the CoG [m]; axes: (3, 3) its axes as columns
            (z = the support normal); human: (3,) and candidates: (N, 3) grasp points [m], all in
            the frame the origin and axes are given in (the cloud's).
    Raises:
        RankingError: as ``rank``, or the origin or a grasp point beyond ``MAX_COORDINATE``.
    """
    origin, axes = np.asarray(origin, dtype=float), np.asarray(axes, dtype=float)
    for name, p in (
        ("the object frame's origin", origin),
        ("the human grasp", human),
        ("a candidate", candidates),
    ):
        if not np.all(measured_mask(np.asarray(p, dtype=float))):
            raise RankingError(f"{name} is non-finite or beyond MAX_COORDINATE = {MAX_COORDINATE:g} m")
    p_human = (np.asarray(human, dtype=float) - origin) @ axes
    return rank(
        p_human[None],
        (np.asarray(candidates, dtype=float) - origin) @ axes,
        config.wrenches(),
        [config.human()],
        config.robot(),
        config.cog_sigma,
        config.human_clearance,
        config.solver,
    )
