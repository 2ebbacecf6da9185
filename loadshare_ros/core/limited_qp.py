"""The load-sharing QP (``core.loadshare``) of one configuration in its generic form, solved by
OSQP: min x^T Q x subject to E x = w and the agents' norm limits. It solves the candidates whose
closed-form optimum (``core.normal_system``) breaks a limit (``apply_limits``), every candidate
with ``rank``'s solver 'osqp', and ``loadshare.solve_qp``, the reference of the closed form.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from loadshare_ros.core.agents import Agent
from loadshare_ros.core.frames import skew
from loadshare_ros.core.normal_system import NormalSystem, agent_wrenches


def equality_matrix(positions: np.ndarray) -> np.ndarray:
    """E (6, 6n) of the equilibrium E x = w for n agents at ``positions`` (n, 3)."""
    n = len(positions)
    e = np.zeros((6, 6 * n))
    for i, p in enumerate(positions):
        e[:3, 6 * i : 6 * i + 3] = np.eye(3)
        e[3:, 6 * i : 6 * i + 3] = skew(p)
        e[3:, 6 * i + 3 : 6 * i + 6] = np.eye(3)
    return e


def cost_matrix(agents: Sequence[Agent]) -> np.ndarray:
    """Q (6n, 6n) of the cost x^T Q x."""
    diag = np.concatenate([[a.effort**2] * 3 + [(a.effort * a.omega) ** 2] * 3 for a in agents])
    return np.diag(diag)


def _osqp(
    q: np.ndarray, a: np.ndarray, lower: np.ndarray, upper: np.ndarray, x0: np.ndarray | None
) -> np.ndarray | None:
    """argmin x.q.x subject to lower <= a x <= upper, by OSQP (warm-started at ``x0``); None
    when the constraints cannot be met."""
    import osqp  # imported here: only candidates with active limits need it
    from scipy import sparse

    solver = osqp.OSQP()
    solver.setup(
        P=sparse.csc_matrix(2 * q),
        q=np.zeros(len(q)),
        A=sparse.csc_matrix(a),
        l=lower,
        u=upper,
        eps_abs=1e-10,
        eps_rel=1e-10,
        max_iter=20000,
        polishing=True,
        verbose=False,
    )
    if x0 is not None:
        solver.warm_start(x=x0)
    result = solver.solve(raise_error=False)
    return None if "infeasible" in result.info.status else result.x


def solve_limited(
    positions: np.ndarray,
    agents: Sequence[Agent],
    wrench: np.ndarray,
    x0: np.ndarray | None = None,
    tolerance: float = 1e-4,
    max_cuts: int = 100,
) -> tuple[float, np.ndarray] | None:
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
    n = len(agents)
    q = cost_matrix(agents)
    eq = equality_matrix(np.asarray(positions, dtype=float))
    w = np.asarray(wrench, dtype=float)
    limits = [
        (6 * i + 3 * k, lim)
        for i, ag in enumerate(agents)
        for k, lim in enumerate((ag.max_force, ag.max_torque))
        if lim > 0
    ]
    rows = [eq]
    lower, upper = [w], [w]
    for col, lim in limits:
        box = np.zeros((3, 6 * n))
        box[:, col : col + 3] = np.eye(3)
        rows.append(box)
        lower.append(np.full(3, -lim))
        upper.append(np.full(3, lim))
    for _ in range(max_cuts):
        x = _osqp(q, np.vstack(rows), np.concatenate(lower), np.concatenate(upper), x0)
        if x is None:
            return None
        cuts, bounds = [], []
        for col, lim in limits:
            v = x[col : col + 3]
            norm = np.linalg.norm(v)
            if norm > lim * (1 + tolerance):
                cut = np.zeros(6 * n)
                cut[col : col + 3] = v / norm
                cuts.append(cut)
                bounds.append(lim)
        if not cuts:
            return float(x @ q @ x), x
        rows.append(np.array(cuts))
        lower.append(np.full(len(cuts), -np.inf))
        upper.append(np.array(bounds))
        x0 = x
    return None


def apply_limits(
    system: NormalSystem,
    w: np.ndarray,
    costs: np.ndarray,
    wrench0: np.ndarray,
    infeasible: np.ndarray,
    limited: np.ndarray,
    candidates: np.ndarray,
) -> None:
    """Replace the closed form by the limited QP on each (candidate, pose) that breaks a limit.

    Args:
        system: the N configurations' ``normal_system``; w: (K, 6) task wrenches.
        costs: (N,) closed-form total costs; wrench0: (N, n, 6) the agents' closed-form wrenches
            at the first pose; infeasible, limited: (N,) bool flags (``Ranking``'s).
        candidates: (N,) bool, the candidates to check.

    Updates ``costs``, ``wrench0``, ``infeasible`` and ``limited`` in place.
    """
    agents = system.agents
    max_f = np.array([a.max_force or np.inf for a in agents])
    max_t = np.array([a.max_torque or np.inf for a in agents])
    for k, wk in enumerate(w):  # a loop over the task's poses; every candidate at once
        x = agent_wrenches(system, wk)
        bad = (np.linalg.norm(x[:, :, :3], axis=2) > max_f * (1 + 1e-9)) | (
            np.linalg.norm(x[:, :, 3:], axis=2) > max_t * (1 + 1e-9)
        )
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
