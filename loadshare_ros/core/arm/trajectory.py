"""Time parameterisation of joint-space polylines under velocity and acceleration limits."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

TRAJECTORY_DT = 0.05  # [s] time between trajectory samples


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A joint trajectory sampled every few tens of milliseconds.

    Attributes:
        joint_names: the 7 arm joints, then the 4 actuated hand joints.
        times: (T,) time from start [s], increasing.
        positions: (T, 11) [rad]; velocities: (T, 11) [rad/s].
        waypoints: sample index of each of home, (above_pregrasp when the hand comes down onto
            the pre-grasp), pregrasp, grasp, closed, lift.
    """

    joint_names: tuple[str, ...]
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    waypoints: dict[str, int]


def time_parameterise(
    segments: Sequence[np.ndarray],
    names: Sequence[str],
    joint_names: tuple[str, ...],
    velocity_limit: np.ndarray,
    acceleration_limit: np.ndarray,
    dt: float = TRAJECTORY_DT,
) -> Trajectory:
    """Time-parameterise joint-space polylines, one after the other, stopping between them.

    Each segment (K, n) is a polyline q(sigma), sigma in [0, 1] proportional to the largest
    joint motion along it; sigma(t) is a quintic (minimum-jerk) scaling
    10 tau^3 - 15 tau^4 + 6 tau^5 whose duration T keeps every joint within its velocity limit
    (peak sigma' = 1.875 / T) and, over the segment's chord, its acceleration limit (peak
    sigma'' = 5.7735 / T^2). Samples every ``dt`` seconds, velocities q'(t) = dq/dsigma * sigma'(t).

    Args:
        segments: polylines of configurations (K, n) [rad], each starting where the previous ends.
        names: the waypoint names: the start, then the end of each segment.
        joint_names: the n joints' names.
        velocity_limit: (n,) [rad/s]; acceleration_limit: (n,) [rad/s^2], what the motion may use.
        dt: sample spacing [s].
    """
    first = segments[0][0]
    times, positions, velocities = [0.0], [first], [np.zeros_like(first)]
    marks = {names[0]: 0}
    t0 = 0.0
    for name, path in zip(names[1:], segments):
        steps = np.diff(path, axis=0)
        length = np.abs(steps).max(axis=1)
        total = float(length.sum())
        if total < 1e-12:
            marks[name] = len(times) - 1
            continue
        sigma = np.concatenate([[0.0], np.cumsum(length)]) / total
        width = np.where(length > 0, length / total, 1.0)  # sigma span of each piece
        slope = steps / width[:, None]  # dq/dsigma on each piece (0 on repeated points)
        slope_max = np.abs(slope).max(axis=0)
        chord = np.abs(path[-1] - path[0])
        duration = max(
            1.875 * float((slope_max / velocity_limit).max()),
            math.sqrt(5.7735 * float((np.maximum(chord, 1e-12) / acceleration_limit).max())),
            dt,
        )
        n = math.ceil(duration / dt)
        tau = np.arange(1, n + 1) / n
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / duration
        piece = np.clip(np.searchsorted(sigma, s, side="right") - 1, 0, len(steps) - 1)
        frac = (s - sigma[piece]) / width[piece]
        times += list(t0 + tau * duration)
        positions += list(path[piece] + frac[:, None] * steps[piece])
        velocities += list(slope[piece] * ds[:, None])
        t0 += duration
        marks[name] = len(times) - 1
    return Trajectory(joint_names, np.array(times), np.array(positions), np.array(velocities), marks)
