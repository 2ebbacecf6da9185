"""The agents of the load-sharing QP (``core.loadshare``) and the task they share: each agent's
weights and limits, the task's wrenches and their second moment (all that a task's cost depends
on)."""

from __future__ import annotations

import dataclasses

import numpy as np

from loadshare_ros.core.errors import ConfigError

GRAVITY = 9.81  # m/s^2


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


def lift_wrench(mass: float) -> np.ndarray:
    """(1, 6) task wrench of a quasi-static lift: the weight, up the support normal (+z)."""
    return np.array([[0.0, 0.0, mass * GRAVITY, 0.0, 0.0, 0.0]])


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
