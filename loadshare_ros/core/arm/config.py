"""The arm executor's parameters, errors and the constants its modules share."""

from __future__ import annotations

import dataclasses

import numpy as np

from loadshare_ros.core.errors import ConfigError, LoadshareError
from loadshare_ros.core.frames import base_frame_param, base_pose_param, pose_matrix
from loadshare_ros.core.params import check_ranges, param

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
HAND_JOINTS = ("bh_j11_joint", "bh_j12_joint", "bh_j22_joint", "bh_j32_joint")  # actuated; the rest mimic
HAND_HALF_OPENING = 0.18  # [m] half the distance of opposing straight fingers' inner faces (URDF)
FINGER_LENGTH = 0.126  # [m] proximal 0.07 + distal 0.056
PALM_HALF_WIDTH = 0.045  # [m] half the palm across the closing direction
REASONS = ("unreachable", "joint_limits", "collision", "discontinuity")
PANDA_READY = (0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398)
# The default home: the hand raised over the base (grasp frame 0.08 m ahead of it, 0.82 m up,
# fingers down), clear of any object that stands beyond the base's footprint. From the Panda's
# "ready" pose (the grasp frame 0.31 m ahead, 0.51 m up) the open fingers hang into an object
# whose near corner stands 0.30 m from the base, as a cell that faces the object places it.
HOME_RAISED = (0.0, -0.85, 0.0, -1.45, 0.0, 0.85, 0.785398)


class ArmError(LoadshareError):
    """Inputs the arm executor cannot use (non-finite poses, bad base pose...)."""


class GraspRejected(ArmError):
    """A grasp is not feasible; ``reason`` is one of REASONS."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


def reason_counts(rejections: list[tuple[int, str, str]]) -> dict[str, int]:
    """Number of rejections per reason, every reason of REASONS present."""
    counts = dict.fromkeys(REASONS, 0)
    for _, reason, _ in rejections:
        counts[reason] += 1
    return counts


@dataclasses.dataclass(frozen=True)
class ArmConfig:
    """Parameters of the arm executor (``arm_executor`` node, ``config/loadshare.yaml``)."""

    base_pose: tuple = base_pose_param()
    base_frame: str = base_frame_param()
    lift_height: float = param(0.05, "lift_height", "lift up the support normal after grasping [m]", 0.0, 0.5)
    pregrasp_distance: float = param(
        0.15,
        "pregrasp_distance",
        "pre-grasp stand-off back along the approach direction [m]; more than the fingers' 0.126 m reach",
        0.0,
        0.5,
    )
    pregrasp_min_distance: float = param(
        0.06,
        "pregrasp_min_distance",
        "shortest pre-grasp stand-off [m]: where the approach from pregrasp_distance is out of "
        "reach, flips or collides, stand-offs 0.03 m shorter and longer in turn are tried, "
        "down to this one",
        0.0,
        0.5,
    )
    pregrasp_max_distance: float = param(
        0.24,
        "pregrasp_max_distance",
        "longest pre-grasp stand-off tried [m] (see pregrasp_min_distance): the open fingers clear "
        "an object's box from farther out",
        0.0,
        0.5,
    )
    ik_max_iterations: int = param(
        60, "ik.max_iterations", "damped least-squares iterations per IK seed", 1, 10000
    )
    ik_tolerance: float = param(
        1e-3, "ik.tolerance", "IK success: largest position error of the grasp frame [m]", 1e-6, 0.01
    )
    ik_angular_tolerance: float = param(
        0.0087266,
        "ik.angular_tolerance",
        "IK success: largest orientation error of the grasp frame [rad] (0.5 deg)",
        1e-6,
        0.1,
    )
    ik_seeds: int = param(
        12,
        "ik.seeds",
        "IK seeds per grasp pose: the current (home) "
        "configuration, then the nearest configurations of a seeded random "
        "table",
        1,
        1000,
    )
    ik_damping: float = param(
        0.05, "ik.damping", "Levenberg-Marquardt damping, times the squared error norm", 0.0, 10.0
    )
    ik_random_seed: int = param(
        0, "ik.random_seed", "seed of the random IK restarts (results are reproducible)", 0, 2**31 - 1
    )
    home: tuple = param(
        HOME_RAISED,
        "home",
        "home configuration of the 7 arm joints, start of "
        "every trajectory [rad]; the default raises the hand over the base",
    )
    continuity_path_step: float = param(
        0.01,
        "continuity.path_step",
        "spacing of the IK solutions along the straight approach and lift [m]",
        1e-3,
        0.1,
    )
    continuity_max_joint_step: float = param(
        0.25,
        "continuity.max_joint_step",
        "largest joint motion between neighbouring solutions on the approach and lift (more is a flip) [rad]",
        0.01,
        6.3,
    )
    check_step: float = param(
        0.05, "check.step", "largest joint motion between collision-checked samples [rad]", 1e-3, 1.0
    )
    velocity_scale: float = param(
        0.5,
        "velocity_scale",
        "fraction of the joint velocity and acceleration limits the trajectory may use",
        0.01,
        1.0,
    )

    def __post_init__(self) -> None:
        check_ranges(self)
        pose_matrix(self.base_pose, "base_pose")
        if len(self.home) != len(ARM_JOINTS) or not np.all(np.isfinite(self.home)):
            raise ConfigError(f"home must hold {len(ARM_JOINTS)} finite joint angles")

    def base_transform(self) -> np.ndarray:
        """(4, 4) pose of the arm base in the cloud frame."""
        return pose_matrix(self.base_pose)
