"""ArmModel: the arm executor's entry point, the robot model with its IK solver and planner."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from loadshare_ros.core.arm.config import ArmConfig
from loadshare_ros.core.arm.ik import IkResult, IkSolver
from loadshare_ros.core.arm.model import RobotModel, hand_closed, hand_open
from loadshare_ros.core.arm.planner import MotionPlan, Planner, Rejection
from loadshare_ros.core.arm.scene import Scene
from loadshare_ros.core.arm.trajectory import Trajectory


class ArmModel(RobotModel):
    """The Panda arm with the Barrett-style hand: kinematics and collisions (RobotModel), IK
    (IkSolver), trajectories and grasp planning (Planner), with one ArmConfig.

    Reuses its Pinocchio Data objects: one instance per thread.
    """

    def __init__(
        self, config: ArmConfig | None = None, hand_urdf: Path | None = None, visual: bool = False
    ) -> None:
        super().__init__(hand_urdf, visual)
        config = config or ArmConfig()
        self.ik = IkSolver(self, config)
        self.planner = Planner(self, self.ik, config)

    @property
    def config(self) -> ArmConfig:
        """The parameters. A new value (the node's base pose from /tf_static) applies to the IK
        and the planning at once; the IK's seed table stays that of the first ``ik.random_seed``."""
        return self.planner.config

    @config.setter
    def config(self, config: ArmConfig) -> None:
        self.ik.config = self.planner.config = config

    def solve_ik(
        self, target: np.ndarray, seeds: Sequence[np.ndarray], table_seeds: int = 0, limits: bool = True
    ) -> IkResult:
        """IkSolver.solve: the grasp frame on ``target`` (4, 4, base frame)."""
        return self.ik.solve(target, seeds, table_seeds, limits)

    def hand_open(self) -> np.ndarray:
        """(4,) hand joints of the widest opening (model.hand_open)."""
        return hand_open()

    def hand_closed(self, width: float) -> np.ndarray:
        """(4,) hand joints closed on an object ``width`` [m] wide (model.hand_closed)."""
        return hand_closed(width)

    def set_scene(self, scene: Scene) -> None:
        """Planner.set_scene: place the support slab and the object boxes (cloud frame)."""
        self.planner.set_scene(scene)

    def trajectory(self, segments: Sequence[np.ndarray], names: Sequence[str]) -> Trajectory:
        """Planner.trajectory: full-configuration polylines timed within the scaled limits."""
        return self.planner.trajectory(segments, names)

    def plan(self, index: int, grasp: np.ndarray, start: np.ndarray | None = None) -> MotionPlan:
        """Planner.plan: the motion to one grasp pose (cloud frame), or GraspRejected."""
        return self.planner.plan(index, grasp, start)

    def select(
        self,
        grasps: np.ndarray,
        scene: Scene,
        max_candidates: int | None = None,
        start: np.ndarray | None = None,
    ) -> tuple[MotionPlan | None, list[Rejection]]:
        """Planner.select: the plan of the first feasible grasp of the ranking, and the rejections."""
        return self.planner.select(grasps, scene, max_candidates, start)
