"""6-D inverse kinematics of the grasp frame: damped least squares from a list of seeds, then
from the nearest entries of a seeded table of random configurations."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Sequence

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv

from loadshare_ros.core.arm.config import ArmConfig, ArmError
from loadshare_ros.core.arm.model import RobotModel

SEED_TABLE_SIZE = 4000  # random configurations whose grasp frames seed the IK
STALL_ITERATIONS = 5  # IK iterations without a 10% better error before the next seed
MAX_IK_STEP = 0.5  # [rad] largest joint change per IK iteration


@dataclasses.dataclass(frozen=True)
class IkResult:
    """Outcome of one IK solve: q (7,), success, errors [m], [rad], iterations over all seeds."""

    q: np.ndarray
    success: bool
    position_error: float
    angle_error: float
    iterations: int


class IkSolver:
    """IK of the grasp frame on a RobotModel's 7-DOF ``ik_model``, with the ``ik.*`` parameters.

    Attributes:
        seed_q: (SEED_TABLE_SIZE, 7) the random table's configurations [rad] (``ik.random_seed``).
    """

    def __init__(self, robot: RobotModel, config: ArmConfig, table_size: int = SEED_TABLE_SIZE) -> None:
        self.robot, self.config = robot, config
        rng = np.random.default_rng(config.ik_random_seed)
        self.seed_q = rng.uniform(robot.lower[:7], robot.upper[:7], size=(table_size, 7))
        poses = np.array([robot.tcp_pose(q) for q in self.seed_q])
        self._seed_p = poses[:, :3, 3].copy()
        self._seed_r = poses[:, :3, :3].reshape(table_size, 9).copy()

    def solve(
        self, target: np.ndarray, seeds: Sequence[np.ndarray], table_seeds: int = 0, limits: bool = True
    ) -> IkResult:
        """6-D IK of the grasp frame by damped least squares (Levenberg-Marquardt).

        Each seed is iterated up to ``ik.max_iterations`` times (stopped early when the error
        stalls): dq = J^T (J J^T + (lambda |e|^2 + 1e-9) I)^-1 e with e the local twist error
        [position; log3 of the rotation error] and J the local frame Jacobian, then clamped to
        the joint limits (``limits``).

        Args:
            target: (4, 4) desired grasp-frame pose in the base frame.
            seeds: (7,) start configurations tried first, in order (e.g. the current state).
            table_seeds: number of random configurations tried after them: those of the seed
                table whose grasp frame is nearest to the target.
            limits: clamp to the joint limits (False: solve without them, for diagnosis).
        Returns:
            The first successful solution, else the one with the smallest error.
        Raises:
            ArmError: no seed at all (``seeds`` empty and ``table_seeds`` 0).
        """
        cfg = self.config
        lo, hi = self.robot.lower[:7], self.robot.upper[:7]
        if not limits:
            lo, hi = np.full(7, -np.inf), np.full(7, np.inf)
        r_t, p_t = target[:3, :3], target[:3, 3]
        best: IkResult | None = None
        best_err, iterations = np.inf, 0
        for q in self._starts(target, seeds, table_seeds, lo, hi):
            q, pos_err, ang_err, n = self._dls(q, r_t, p_t, lo, hi)
            iterations += n
            if pos_err <= cfg.ik_tolerance and ang_err <= cfg.ik_angular_tolerance:
                return IkResult(q, True, pos_err, ang_err, iterations)
            err = pos_err / cfg.ik_tolerance + ang_err / cfg.ik_angular_tolerance
            if err < best_err:
                best, best_err = IkResult(q, False, pos_err, ang_err, 0), err
        if best is None:
            raise ArmError("IK needs at least one seed")
        return dataclasses.replace(best, iterations=iterations)

    def _starts(
        self,
        target: np.ndarray,
        seeds: Sequence[np.ndarray],
        table_seeds: int,
        lo: np.ndarray,
        hi: np.ndarray,
    ) -> Iterator[np.ndarray]:
        """The given seeds clamped to [lo, hi], then the table's nearest configurations."""
        for seed in seeds:
            yield np.clip(np.asarray(seed, dtype=float), lo, hi)
        if table_seeds > 0:  # only reached when the given seeds failed: look the table up now
            for k in self.nearest_seeds(target, table_seeds):
                yield self.seed_q[k].copy()

    def nearest_seeds(self, target: np.ndarray, k: int) -> np.ndarray:
        """Indices of the k table entries nearest to the target: |dp|^2 + (0.1 m)^2 (3 - tr(R_t^T R))."""
        d = ((self._seed_p - target[:3, 3]) ** 2).sum(axis=1)
        d += 0.01 * (3.0 - self._seed_r @ target[:3, :3].ravel())
        k = min(k, len(d))
        nearest = np.argpartition(d, k - 1)[:k]
        return nearest[np.argsort(d[nearest])]

    def _dls(
        self, q: np.ndarray, r_t: np.ndarray, p_t: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, float, float, int]:
        """Iterate one seed; returns (q, position error [m], angle error [rad], iterations)."""
        model, data, fid = self.robot.ik_model, self.robot.ik_data, self.robot.tcp_frame
        tol_p, tol_a = self.config.ik_tolerance, self.config.ik_angular_tolerance
        damping = self.config.ik_damping
        eye = np.eye(6)
        best, best_it = np.inf, 0
        pos_err = ang_err = np.inf
        for it in range(self.config.ik_max_iterations):
            pin.computeJointJacobians(model, data, q)
            m = pin.updateFramePlacement(model, data, fid)
            r = m.rotation
            dp = p_t - m.translation
            w = pin.log3(r.T @ r_t)
            pos_err, ang_err = math.sqrt(dp @ dp), math.sqrt(w @ w)
            if pos_err <= tol_p and ang_err <= tol_a:
                return q, pos_err, ang_err, it
            score = pos_err + 0.1 * ang_err
            if score < 0.9 * best:
                best, best_it = score, it
            elif it - best_it >= STALL_ITERATIONS:  # stuck (a joint limit, a local minimum): next seed
                return q, pos_err, ang_err, it
            e = np.concatenate([r.T @ dp, w])
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
            lam = (damping * (e @ e) + 1e-9) * eye
            dq = jac.T @ dposv(jac @ jac.T + lam, e)[1]  # SPD solve without numpy's overhead
            blocked = ((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))
            if blocked.any():  # joints at a limit drop out; the others make up for them
                jac = jac * ~blocked
                dq = jac.T @ dposv(jac @ jac.T + lam, e)[1]
            step = np.abs(dq).max()
            if step > MAX_IK_STEP:  # stay where the linearisation holds
                dq *= MAX_IK_STEP / step
            q = np.minimum(np.maximum(q + dq, lo), hi)
        return q, pos_err, ang_err, self.config.ik_max_iterations
