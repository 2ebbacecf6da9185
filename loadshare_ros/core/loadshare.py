"""Load-sharing ranking of candidate grasps: the QP of eqs. (5)-(8), batched over candidates.

Each agent i grasps the object at p_i (object frame: origin at the centre of gravity, z up the
support normal) and applies the wrench x_i = [f_i; tau_i] (tau_i about its own grasp point). For
one task wrench w = [f_t; tau_t] the agents minimise

    c = sum_i e_i^2 (|f_i|^2 + omega_i^2 |tau_i|^2)
    s.t. sum_i f_i = f_t,   sum_i p_i x f_i + tau_i = tau_t          (E x = w)

The human has e = 1, the robot e = epsilon. With Q = blockdiag(e_i^2 I, e_i^2 omega_i^2 I) the
minimum is x* = Q^-1 E^T M^-1 w with M = E Q^-1 E^T (6x6), and its cost w^T M^-1 w. Summed
over the K poses of a task the cost is trace(M^-1 sum_k w_k w_k^T): K poses cost no more than one.

M keeps a block structure for any number of agents, which is what makes the batch cheap:

    M = [[beta I, -[c]x], [[c]x, D]],   beta = sum b_i,  c = sum b_i p_i,
    D = sum b_i ((a_i + |p_i|^2) I - p_i p_i^T),   b_i = 1/e_i^2,  a_i = 1/omega_i^2,

so M^-1 follows from one 3x3 Schur complement S = D + [c]x [c]x / beta per candidate.

Force and torque limits make the problem an inequality QP; it is solved with OSQP only for the
candidates whose closed-form optimum breaks a limit (``solve_limited``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from loadshare_ros.core.errors import ConfigError, LoadshareError
from loadshare_ros.core.frames import cross, skew
from loadshare_ros.core.params import check_ranges, param
from loadshare_ros.core.pointcloud import MAX_COORDINATE, measured_mask

GRAVITY = 9.81  # m/s^2


class RankingError(LoadshareError):
    """Inputs the load-sharing QP cannot rank (non-finite positions, empty task...)."""


@dataclasses.dataclass(frozen=True)
class Agent:
    """One agent's weights and limits in the cost.

    Attributes:
        effort: e_i, the weight of this agent's effort relative to the human's (human = 1).
        omega: omega_i [1/m], the weight of torque against force (about 1 / hand size).
        max_force: largest |f_i| [N]; 0 = unlimited.
        max_torque: largest |tau_i| [N m]; 0 = unlimited.
    """

    effort: float = 1.0
    omega: float = 5.0
    max_force: float = 0.0
    max_torque: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.effort) and self.effort > 0):
            raise ConfigError(f"agent effort weight must be finite and > 0, got {self.effort}")
        if not (np.isfinite(self.omega) and self.omega > 0):
            raise ConfigError(f"agent omega must be finite and > 0, got {self.omega}")
        if not (self.max_force >= 0 and self.max_torque >= 0):
            raise ConfigError("agent limits must be >= 0 (0 = unlimited)")

    @property
    def limited(self) -> bool:
        return self.max_force > 0 or self.max_torque > 0


@dataclasses.dataclass(frozen=True)
class PostPlannerConfig:
    """Parameters of the post-planner (``qp_postplanner`` node, ``config/loadshare.yaml``)."""

    epsilon: float = param(1.0, "epsilon", "desired effort ratio robot/human (1 = equal shares; "
                           "< 1 gives the robot more load)", 1e-3, 1e3)
    omega_human: float = param(5.0, "omega_human", "torque-vs-force weight of the human hand "
                               "[1/m], about 1 / hand size", 1e-3, 1e3)
    omega_robot: float = param(5.0, "omega_robot", "torque-vs-force weight of the robot hand "
                               "[1/m], about 1 / gripper size", 1e-3, 1e3)
    mass: float = param(1.0, "mass", "object mass [kg] for the lift task (the ranking does not "
                        "depend on it without force limits)", 1e-6, 1e4)
    task: str = param("lift", "task", "task wrenches: 'lift' (weight up the support normal) or "
                      "'custom' (task_wrenches)", choices=("lift", "custom"))
    task_wrenches: tuple = param((0.0, 0.0, GRAVITY, 0.0, 0.0, 0.0), "task_wrenches",
                                 "custom task: flat list of 6-vectors [fx fy fz tx ty tz] in the "
                                 "object frame [N, N m], one per pose")
    human_clearance: float = param(0.10, "human_clearance", "candidates closer than this to the "
                                   "human grasp are dropped for safety [m]", 0.0, 10.0)
    robot_max_force: float = param(0.0, "robot.max_force", "largest robot force [N], 0 = "
                                   "unlimited", 0.0, 1e5)
    robot_max_torque: float = param(0.0, "robot.max_torque", "largest robot torque [N m], 0 = "
                                    "unlimited", 0.0, 1e5)
    human_max_force: float = param(0.0, "human.max_force", "largest human force [N], 0 = "
                                   "unlimited", 0.0, 1e5)
    cog_sigma: float = param(0.0, "cog_sigma", "isotropic std. dev. of the CoG estimate [m]; "
                             "> 0 ranks by expected cost", 0.0, 1.0)
    solver: str = param("closed_form", "solver", "'closed_form' (batched, OSQP only where a limit "
                        "is active) or 'osqp' (one QP per candidate and pose)",
                        choices=("closed_form", "osqp"))

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.task == "custom":
            w = np.asarray(self.task_wrenches, dtype=float)
            if w.size == 0 or w.size % 6:
                raise ConfigError("task_wrenches must hold a multiple of 6 values (one 6-vector "
                                 f"per pose), got {w.size}")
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


def lift_wrench(mass: float) -> np.ndarray:
    """(1, 6) task wrench of a quasi-static lift: the weight, up the support normal (+z)."""
    return np.array([[0.0, 0.0, mass * GRAVITY, 0.0, 0.0, 0.0]])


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


@dataclasses.dataclass(frozen=True)
class NormalSystem:
    """M = E Q^-1 E^T of N configurations, held by its blocks (see the module docstring).

    Attributes:
        agents: the placed agents, then the new one.
        fixed: (M, 3) positions of the placed agents [m].
        candidates: (3, N) candidate positions of the new agent [m], component-major so that
            every operation is contiguous (as ``c``).
        beta: sum of b_i = 1/e_i^2 over the agents.
        c: (3, N) sum of b_i p_i.
        s_inv: the inverse of the Schur complement S = D + [c]x [c]x / beta, as its six
            distinct entries (00, 01, 02, 11, 12, 22), each (N,): separate small arrays are
            several times faster than one (3, 3, N) block (no fresh pages on every call).
    """

    agents: tuple[Agent, ...]
    fixed: np.ndarray
    candidates: np.ndarray
    beta: float
    c: np.ndarray
    s_inv: tuple[np.ndarray, ...]

    def configuration(self, j: int) -> np.ndarray:
        """(n, 3) positions of every agent with candidate j."""
        return np.vstack([self.fixed, self.candidates[:, j]])

    def solve(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The dual y = M^-1 w of one wrench (6,) for every configuration.

        From M y = w: S y_t = t - c x f / beta, then y_f = (f + c x y_t) / beta.

        Returns:
            (y_f, y_t), each (3, N).
        """
        f, t = np.asarray(wrench[:3], dtype=float), np.asarray(wrench[3:], dtype=float)
        r = t[:, None] - cross(self.c, f[:, None]) / self.beta
        s00, s01, s02, s11, s12, s22 = self.s_inv
        y_t = np.stack([s00 * r[0] + s01 * r[1] + s02 * r[2], s01 * r[0] + s11 * r[1] + s12 * r[2],
                        s02 * r[0] + s12 * r[1] + s22 * r[2]])
        y_f = (f[:, None] + cross(self.c, y_t)) / self.beta
        return y_f, y_t

    def quadratic(self, wrench: np.ndarray) -> np.ndarray:
        """w^T M^-1 w (N,): the minimum cost of one task wrench w (6,)."""
        f, t = np.asarray(wrench[:3], dtype=float), np.asarray(wrench[3:], dtype=float)
        r = t[:, None] - cross(self.c, f[:, None]) / self.beta
        s00, s01, s02, s11, s12, s22 = self.s_inv
        r0, r1, r2 = r
        return f @ f / self.beta + r0 * (s00 * r0 + 2 * (s01 * r1 + s02 * r2)) \
            + r1 * (s11 * r1 + 2 * s12 * r2) + s22 * r2 * r2


def normal_system(fixed_positions: np.ndarray, fixed_agents: Sequence[Agent],
                  candidates: np.ndarray, new_agent: Agent) -> NormalSystem:
    """The blocks of M for placed agents at fixed positions and N candidates of a new agent.

    Args:
        fixed_positions: (M, 3) positions of the placed agents relative to the CoG [m].
        fixed_agents: their weights.
        candidates: (N, 3) candidate positions of the new agent [m].
        new_agent: its weights.
    """
    agents = [*fixed_agents, new_agent]
    b = np.array([1.0 / a.effort**2 for a in agents])
    a = np.array([1.0 / a.omega**2 for a in agents])
    beta = float(b.sum())
    fixed = np.asarray(fixed_positions, dtype=float).reshape(-1, 3)
    p = np.ascontiguousarray(np.asarray(candidates, dtype=float).reshape(-1, 3).T)  # (3, N)
    bn, an = b[-1], a[-1]
    # The placed agents' share of c and D is the same for every candidate: computed once.
    c_fixed = b[:-1] @ fixed
    d_fixed = np.einsum("i,i,jk->jk", b[:-1], a[:-1] + np.sum(fixed**2, axis=1), np.eye(3)) \
        - np.einsum("i,ij,ik->jk", b[:-1], fixed, fixed)
    c = c_fixed[:, None] + bn * p
    diag = bn * (an + np.sum(p * p, axis=0)) - np.sum(c * c, axis=0) / beta
    s = [d_fixed[i, j] - bn * p[i] * p[j] + c[i] * c[j] / beta + (diag if i == j else 0.0)
         for i, j in _SYM]
    return NormalSystem(tuple(agents), fixed, p, beta, c, _inv3_sym(*s))


def _inv3_sym(a, b, c, d, e, f) -> tuple[np.ndarray, ...]:
    """Inverses of symmetric positive definite 3x3 matrices [[a b c] [b d e] [c e f]], each (N,),
    by their adjugates; returns the six distinct entries like the input."""
    i00, i01, i02 = d * f - e * e, c * e - b * f, b * e - c * d
    inv_det = 1.0 / (a * i00 + b * i01 + c * i02)
    return (i00 * inv_det, i01 * inv_det, i02 * inv_det, (a * f - c * c) * inv_det,
            (b * c - a * e) * inv_det, (a * d - b * b) * inv_det)


def wrench_second_moment(wrenches: np.ndarray, cog_sigma: float = 0.0) -> np.ndarray:
    """sum_k E[w_k w_k^T] (6, 6), with an isotropic CoG error of std. dev. ``cog_sigma``.

    A CoG error delta moves the torque of the task force about the estimated CoG by
    delta x f (the wrench is linear in the CoG), so E[w w^T] gains sigma^2 (|f|^2 I - f f^T)
    on its torque block and nothing elsewhere (E[delta] = 0).
    """
    w = np.asarray(wrenches, dtype=float).reshape(-1, 6)
    sigma = w.T @ w
    if cog_sigma > 0:
        f = w[:, :3]
        sigma[3:, 3:] += cog_sigma**2 * (np.sum(f * f) * np.eye(3) - f.T @ f)
    return sigma


def equivalent_wrenches(second_moment: np.ndarray) -> np.ndarray:
    """At most 6 wrenches whose second moment equals ``second_moment`` (6, 6).

    The total cost sum_k w_k^T M^-1 w_k = trace(M^-1 sum_k w_k w_k^T) only depends on the
    second moment, so a task of any length K costs as much to rank as at most 6 wrenches: the
    columns of a square root of it.

    Returns:
        (r, 6) wrenches, r <= 6 (the numerical rank).
    """
    values, vectors = np.linalg.eigh(second_moment)
    keep = values > 1e-12 * max(values.max(), 1e-300)
    return (vectors[:, keep] * np.sqrt(values[keep])).T


def agent_wrenches(system: NormalSystem, wrench: np.ndarray) -> np.ndarray:
    """Optimal wrenches x* = Q^-1 E^T M^-1 w of every agent for one task wrench.

    Agent i applies f_i = b_i (y_f + y_t x p_i) and tau_i = b_i a_i y_t.

    Args:
        system: the N configurations' ``normal_system``.
        wrench: (6,) task wrench [N, N m].
    Returns:
        (N, n, 6) [f_i, tau_i] per candidate and agent (placed agents first, the new one last).
    """
    y_f, y_t = system.solve(wrench)
    positions = [p[:, None] for p in system.fixed] + [system.candidates]
    out = np.empty((len(system.agents), 6, y_f.shape[1]))  # filled component-major: contiguous
    for i, (agent, p) in enumerate(zip(system.agents, positions)):  # the few agents
        b, a = 1.0 / agent.effort**2, 1.0 / agent.omega**2
        out[i, :3] = b * (y_f + cross(y_t, p))
        out[i, 3:] = b * a * y_t
    return out.transpose(2, 0, 1)


def equality_matrix(positions: np.ndarray) -> np.ndarray:
    """E (6, 6n) of the equilibrium E x = w for n agents at ``positions`` (n, 3)."""
    n = len(positions)
    e = np.zeros((6, 6 * n))
    for i, p in enumerate(positions):
        e[:3, 6 * i:6 * i + 3] = np.eye(3)
        e[3:, 6 * i:6 * i + 3] = skew(p)
        e[3:, 6 * i + 3:6 * i + 6] = np.eye(3)
    return e


def cost_matrix(agents: Sequence[Agent]) -> np.ndarray:
    """Q (6n, 6n) of the cost x^T Q x."""
    diag = np.concatenate([[a.effort**2] * 3 + [(a.effort * a.omega) ** 2] * 3 for a in agents])
    return np.diag(diag)


def solve_limited(positions: np.ndarray, agents: Sequence[Agent], wrench: np.ndarray,
                  x0: np.ndarray | None = None, tolerance: float = 1e-4,
                  max_cuts: int = 100) -> tuple[float, np.ndarray] | None:
    """The QP for one configuration and task wrench with the agents' norm limits, by OSQP.

    OSQP takes linear constraints only, so each norm ball |v| <= L starts as its bounding box and
    is tightened by a cutting plane u.v <= L (u = v/|v|) wherever the solution still lies outside
    it, until every limit holds to ``tolerance`` (relative).

    Args:
        positions: (n, 3) grasp positions [m].
        agents: the n agents with their limits.
        wrench: (6,) task wrench.
        x0: (6n,) warm start (the closed-form optimum).
    Returns:
        (cost, x) with x (6n,) = [f_1, tau_1, ..., f_n, tau_n], or None when the limits cannot
        be met (the problem is primal infeasible).
    """
    import osqp  # imported here: only candidates with active limits need it
    from scipy import sparse

    n = len(agents)
    q = cost_matrix(agents)
    eq = equality_matrix(np.asarray(positions, dtype=float))
    w = np.asarray(wrench, dtype=float)
    limits = [(6 * i + 3 * k, lim) for i, ag in enumerate(agents)
              for k, lim in enumerate((ag.max_force, ag.max_torque)) if lim > 0]
    rows = [eq]
    lower, upper = [w], [w]
    for col, lim in limits:
        box = np.zeros((3, 6 * n))
        box[:, col:col + 3] = np.eye(3)
        rows.append(box)
        lower.append(np.full(3, -lim))
        upper.append(np.full(3, lim))
    for _ in range(max_cuts):
        a = np.vstack(rows)
        solver = osqp.OSQP()
        solver.setup(P=sparse.csc_matrix(2 * q), q=np.zeros(6 * n), A=sparse.csc_matrix(a),
                     l=np.concatenate(lower), u=np.concatenate(upper), eps_abs=1e-10,
                     eps_rel=1e-10, max_iter=20000, polishing=True, verbose=False)
        if x0 is not None:
            solver.warm_start(x=x0)
        result = solver.solve(raise_error=False)
        if "infeasible" in result.info.status:
            return None
        x = result.x
        cuts, bounds = [], []
        for col, lim in limits:
            v = x[col:col + 3]
            norm = np.linalg.norm(v)
            if norm > lim * (1 + tolerance):
                cut = np.zeros(6 * n)
                cut[col:col + 3] = v / norm
                cuts.append(cut)
                bounds.append(lim)
        if not cuts:
            return float(x @ q @ x), x
        rows.append(np.array(cuts))
        lower.append(np.full(len(cuts), -np.inf))
        upper.append(np.array(bounds))
        x0 = x
    return None


def solve_qp(positions: np.ndarray, agents: Sequence[Agent], wrench: np.ndarray) -> tuple[float, np.ndarray]:
    """The equality-only QP for one configuration and task wrench, by OSQP (the generic path).

    Returns:
        (cost, x) with x (6n,).
    """
    result = solve_limited(positions, [dataclasses.replace(a, max_force=0.0, max_torque=0.0)
                                       for a in agents], wrench)
    if result is None:  # cannot happen without limits: E has full row rank
        raise RankingError("OSQP failed on an equality-only problem")
    return result


def rank(fixed_positions: np.ndarray, candidates: np.ndarray, wrenches: np.ndarray,
         fixed_agents: Sequence[Agent], new_agent: Agent, cog_sigma: float = 0.0,
         clearance: float = 0.0, solver: str = "closed_form") -> Ranking:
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
            _apply_limits(system, w, costs, wrench0, infeasible, limited, ~too_close)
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
        internal = 0.5 * np.sum((wc[0, :3] - wc[-1, :3]) * line, axis=0) \
            / np.sqrt(np.sum(line * line, axis=0))
    return Ranking(order, costs, wrench0, share, internal, too_close, infeasible, limited)


def rank_about(config: PostPlannerConfig, origin: np.ndarray, axes: np.ndarray, human: np.ndarray,
               candidates: np.ndarray) -> Ranking:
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
    for name, p in (("the object frame's origin", origin), ("the human grasp", human),
                    ("a candidate", candidates)):
        if not np.all(measured_mask(np.asarray(p, dtype=float))):
            raise RankingError(f"{name} is non-finite or beyond MAX_COORDINATE = {MAX_COORDINATE:g} m")
    p_human = (np.asarray(human, dtype=float) - origin) @ axes
    return rank(p_human[None], (np.asarray(candidates, dtype=float) - origin) @ axes, config.wrenches(),
                [config.human()], config.robot(), config.cog_sigma, config.human_clearance, config.solver)


def total_cost(system: NormalSystem, second_moment: np.ndarray) -> np.ndarray:
    """trace(M^-1 sum_k w_k w_k^T) (N,) from the task's second moment (6, 6).

    With the dual of each equivalent wrench w_j = [f_j; t_j] (``equivalent_wrenches``) the cost
    is sum_j |f_j|^2 / beta + r_j^T S^-1 r_j, r_j = t_j + [f_j]x c / beta. sum_j r_j r_j^T is a
    quadratic polynomial in c, evaluated for every candidate as one (6, 10) @ (10, N) product
    over the monomials of c: the cost of ranking does not grow with the task's length or rank.
    """
    wrenches = equivalent_wrenches(second_moment)
    f, t = wrenches[:, :3], wrenches[:, 3:]
    b = skew(f) / system.beta  # r_j = t_j + b_j c
    lin = np.einsum("ji,jlk->ilk", t, b) + np.einsum("jik,jl->ilk", b, t)
    quad = np.einsum("jik,jlm->ilkm", b, b)
    coeffs = np.zeros((6, 10))
    for e, (i, k2) in enumerate(_SYM):
        coeffs[e, 0] = t[:, i] @ t[:, k2]
        coeffs[e, 1:4] = lin[i, k2]
        coeffs[e, 4:] = [quad[i, k2, k, m] + (quad[i, k2, m, k] if k != m else 0.0) for k, m in _SYM]
        if i != k2:  # S^-1 is symmetric: off-diagonal entries count twice
            coeffs[e] *= 2
    c = system.c
    monomials = np.vstack([np.ones((1, c.shape[1])), c, [c[k] * c[m] for k, m in _SYM]])
    moments = coeffs @ monomials
    costs = np.full(c.shape[1], np.sum(f * f) / system.beta)
    for e, s_e in enumerate(system.s_inv):
        costs += s_e * moments[e]
    return costs


_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))  # the distinct entries of a symmetric 3x3


def _apply_limits(system, w, costs, wrench0, infeasible, limited, candidates):
    """Replace the closed form by the limited QP on each (candidate, pose) that breaks a limit.

    Updates ``costs``, ``wrench0``, ``infeasible`` and ``limited`` in place.
    """
    agents = system.agents
    max_f = np.array([a.max_force or np.inf for a in agents])
    max_t = np.array([a.max_torque or np.inf for a in agents])
    for k, wk in enumerate(w):  # a loop over the task's poses; every candidate at once
        x = agent_wrenches(system, wk)
        bad = (np.linalg.norm(x[:, :, :3], axis=2) > max_f * (1 + 1e-9)) | \
              (np.linalg.norm(x[:, :, 3:], axis=2) > max_t * (1 + 1e-9))
        bad = np.any(bad, axis=1) & candidates & ~infeasible
        if not np.any(bad):
            continue
        quad = system.quadratic(wk)
        for j in np.flatnonzero(bad):
            limited[j] = True
            result = solve_limited(system.configuration(j), agents, wk, x[j].ravel())
            if result is None:
                infeasible[j] = True
                continue
            costs[j] += result[0] - quad[j]
            if k == 0:
                wrench0[j] = result[1].reshape(-1, 6)
