"""IK benchmark: the arm executor's solver against plain Pinocchio CLIK.

1,000 reachable grasp-frame poses: forward kinematics of random collision-free configurations
(self-collision and the floor under the base, hand open). Shipped solver: ``ArmModel.solve_ik``
as the executor calls it (home seed, then ``ik.seeds - 1`` seeds from the random table).
Baseline: the CLIK loop of Pinocchio's documentation (damped pseudo-inverse of the Jlog6-
corrected Jacobian, step 0.1, damping 1e-12, 1,000 iterations, one seed = home, clamped to the
joint limits). Both succeed at position error <= 1 mm and orientation error <= 0.5 deg inside
the limits; every solution is first checked independently (full model's forward kinematics).
Targets: >= 99.5 % success, median <= 1 ms, p95 <= 5 ms. Last line: the ratio to the baseline.

    python bench/bench_ik.py [--poses 1000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from loadshare_ros.core.arm import PANDA_READY, ArmConfig, ArmModel, Scene  # noqa: E402

POS_TOL, ANG_TOL = 1e-3, math.radians(0.5)


def reachable_poses(arm: ArmModel, n: int, seed: int = 2024) -> np.ndarray:
    """(n, 4, 4) grasp-frame poses of random collision-free configurations (base frame)."""
    rng = np.random.default_rng(seed)
    poses = []
    while len(poses) < n:
        q = rng.uniform(arm.lower[:7], arm.upper[:7])
        if not arm.in_collision(np.concatenate([q, arm.hand_open()])):
            poses.append(arm.tcp_pose(q).copy())
    return np.array(poses)


def clik_baseline(
    arm: ArmModel,
    target: np.ndarray,
    seed: np.ndarray,
    iterations: int = 1000,
    dt: float = 0.1,
    damp: float = 1e-12,
) -> np.ndarray:
    """Pinocchio's documented CLIK, clamped to the joint limits; returns the final q (7,)."""
    model, data, fid = arm.ik_model, arm.ik_model.createData(), arm.ik_model.getFrameId("grasp_frame")
    lo, hi = arm.lower[:7], arm.upper[:7]
    desired = pin.SE3(target)
    q = seed.copy()
    for _ in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        current_to_desired = data.oMf[fid].actInv(desired)
        err = pin.log6(current_to_desired).vector
        if np.linalg.norm(err[:3]) <= POS_TOL and np.linalg.norm(err[3:]) <= ANG_TOL:
            break
        jac = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
        jac = -pin.Jlog6(current_to_desired.inverse()) @ jac
        v = -jac.T @ np.linalg.solve(jac @ jac.T + damp * np.eye(6), err)
        q = np.clip(pin.integrate(model, q, v * dt), lo, hi)
    return q


def verify(arm: ArmModel, q: np.ndarray, target: np.ndarray) -> bool:
    """Success judged on the full arm + hand model, independently of the solver's own check."""
    if np.any(q < arm.lower[:7]) or np.any(q > arm.upper[:7]):
        return False
    full = arm.full(np.concatenate([q, arm.hand_open()]))
    pin.framesForwardKinematics(arm.model, arm.data, full)
    reached = arm.data.oMf[arm.model.getFrameId("grasp_frame")]
    pos = np.linalg.norm(reached.translation - target[:3, 3])
    ang = np.linalg.norm(pin.log3(reached.rotation.T @ target[:3, :3]))
    return bool(pos <= POS_TOL and ang <= ANG_TOL)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    arm = ArmModel(ArmConfig(base_pose=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)))
    arm.set_scene(Scene(np.zeros(3), np.array([0.0, 0.0, 1.0])))
    targets = reachable_poses(arm, args.poses)
    home = np.array(PANDA_READY)
    seeds = arm.config.ik_seeds - 1

    times = np.empty((args.repeats, len(targets)))
    ok = np.zeros(len(targets), dtype=bool)
    for r in range(args.repeats):
        for i, target in enumerate(targets):
            start = time.perf_counter()
            result = arm.solve_ik(target, [home], seeds)
            times[r, i] = time.perf_counter() - start
            if r == 0:
                ok[i] = result.success and verify(arm, result.q, target)
                if result.success and not ok[i]:
                    raise SystemExit(f"pose {i}: the solver claims success, the check disagrees")
    shipped = np.median(times, axis=0) * 1e3

    base_times = np.empty(len(targets))
    base_ok = np.zeros(len(targets), dtype=bool)
    for i, target in enumerate(targets):
        start = time.perf_counter()
        q = clik_baseline(arm, target, home)
        base_times[i] = time.perf_counter() - start
        base_ok[i] = verify(arm, q, target)
    base_ms = base_times * 1e3

    print(
        f"{len(targets)} reachable poses (FK of random collision-free configurations), "
        f"success = <= 1 mm and <= 0.5 deg inside the joint limits"
    )
    print(
        f"shipped DLS ({arm.config.ik_seeds} seeds): success {ok.mean() * 100:.1f} %, "
        f"median {np.median(shipped):.3f} ms, p95 {np.percentile(shipped, 95):.3f} ms "
        f"(median of {args.repeats} repeats per pose)"
    )
    print(
        f"baseline CLIK (1 seed):     success {base_ok.mean() * 100:.1f} %, "
        f"median {np.median(base_ms):.3f} ms, p95 {np.percentile(base_ms, 95):.3f} ms"
    )
    targets_met = ok.mean() >= 0.995 and np.median(shipped) <= 1.0 and np.percentile(shipped, 95) <= 5.0
    print(f"targets (>= 99.5 %, median <= 1 ms, p95 <= 5 ms): {'met' if targets_met else 'NOT met'}")
    print(
        f"ratio vs baseline: median time {np.median(base_ms) / np.median(shipped):.1f}x faster, "
        f"p95 {np.percentile(base_ms, 95) / np.percentile(shipped, 95):.1f}x faster, success "
        f"{ok.mean() * 100:.1f} % vs {base_ok.mean() * 100:.1f} %"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
