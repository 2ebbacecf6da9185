"""The closed form of the load-sharing QP (``core.loadshare``), batched over the candidates.

With Q = blockdiag(e_i^2 I, e_i^2 omega_i^2 I) the minimum of x^T Q x subject to E x = w is
x* = Q^-1 E^T M^-1 w with M = E Q^-1 E^T (6x6), and its cost w^T M^-1 w. M keeps a block
structure for any number of agents, which is what makes the batch cheap:

    M = [[beta I, -[c]x], [[c]x, D]],   beta = sum b_i,  c = sum b_i p_i,
    D = sum b_i ((a_i + |p_i|^2) I - p_i p_i^T),   b_i = 1/e_i^2,  a_i = 1/omega_i^2,

so M^-1 follows from one 3x3 Schur complement S = D + [c]x [c]x / beta per candidate.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from loadshare_ros.core.agents import Agent, equivalent_wrenches
from loadshare_ros.core.frames import cross, skew

_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))  # the distinct entries of a symmetric 3x3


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

    def configuration(self, j: int | np.integer) -> np.ndarray:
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
        y_t = np.stack(
            [
                s00 * r[0] + s01 * r[1] + s02 * r[2],
                s01 * r[0] + s11 * r[1] + s12 * r[2],
                s02 * r[0] + s12 * r[1] + s22 * r[2],
            ]
        )
        y_f = (f[:, None] + cross(self.c, y_t)) / self.beta
        return y_f, y_t

    def quadratic(self, wrench: np.ndarray) -> np.ndarray:
        """w^T M^-1 w (N,): the minimum cost of one task wrench w (6,)."""
        f, t = np.asarray(wrench[:3], dtype=float), np.asarray(wrench[3:], dtype=float)
        r = t[:, None] - cross(self.c, f[:, None]) / self.beta
        s00, s01, s02, s11, s12, s22 = self.s_inv
        r0, r1, r2 = r
        return (
            f @ f / self.beta
            + r0 * (s00 * r0 + 2 * (s01 * r1 + s02 * r2))
            + r1 * (s11 * r1 + 2 * s12 * r2)
            + s22 * r2 * r2
        )


def normal_system(
    fixed_positions: np.ndarray, fixed_agents: Sequence[Agent], candidates: np.ndarray, new_agent: Agent
) -> NormalSystem:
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
    d_fixed = np.einsum("i,i,jk->jk", b[:-1], a[:-1] + np.sum(fixed**2, axis=1), np.eye(3)) - np.einsum(
        "i,ij,ik->jk", b[:-1], fixed, fixed
    )
    c = c_fixed[:, None] + bn * p
    diag = bn * (an + np.sum(p * p, axis=0)) - np.sum(c * c, axis=0) / beta
    s = [d_fixed[i, j] - bn * p[i] * p[j] + c[i] * c[j] / beta + (diag if i == j else 0.0) for i, j in _SYM]
    return NormalSystem(tuple(agents), fixed, p, beta, c, _inv3_sym(*s))


def _inv3_sym(a, b, c, d, e, f) -> tuple[np.ndarray, ...]:
    """Inverses of symmetric positive definite 3x3 matrices [[a b c] [b d e] [c e f]], each (N,),
    by their adjugates; returns the six distinct entries like the input."""
    i00, i01, i02 = d * f - e * e, c * e - b * f, b * e - c * d
    inv_det = 1.0 / (a * i00 + b * i01 + c * i02)
    return (
        i00 * inv_det,
        i01 * inv_det,
        i02 * inv_det,
        (a * f - c * c) * inv_det,
        (b * c - a * e) * inv_det,
        (a * d - b * b) * inv_det,
    )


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
