"""The arm executor's core: a 7-DOF Panda arm with a Barrett-style hand, IK, collision checks,
grasp feasibility and a time-parameterised joint trajectory.

- ``config``: the parameters (ArmConfig), the errors, the joints and the hand's dimensions;
- ``scene``: the support plane and the object's boxes the arm avoids;
- ``model``: the Pinocchio model of arm and hand, its collision geometry (coal) and kinematics;
- ``ik``: the damped least-squares IK of the grasp frame and its seed table;
- ``trajectory``: time parameterisation, a function of the waypoints and the joint limits;
- ``planner``: one grasp's feasibility and motion, and the first feasible grasp of a ranking;
- ``arm_model``: ArmModel, all of them behind one object, as the node uses them;
- ``poses``: grasp poses and wrenches in the grasp frame.
"""

from loadshare_ros.core.arm.arm_model import ArmModel
from loadshare_ros.core.arm.config import (
    ARM_JOINTS,
    HAND_JOINTS,
    HOME_RAISED,
    PANDA_READY,
    REASONS,
    ArmConfig,
    ArmError,
    GraspRejected,
    reason_counts,
)
from loadshare_ros.core.arm.ik import IkResult, IkSolver
from loadshare_ros.core.arm.model import RobotModel, find_hand_urdf, hand_closed, hand_open, prism
from loadshare_ros.core.arm.planner import MotionPlan, Planner
from loadshare_ros.core.arm.poses import grasp_transforms, wrench_in_grasp_frame
from loadshare_ros.core.arm.scene import MAX_OBJECT_BOXES, Scene, box_footprints, object_boxes, scene_of
from loadshare_ros.core.arm.trajectory import Trajectory, time_parameterise

__all__ = [
    "ARM_JOINTS",
    "HAND_JOINTS",
    "HOME_RAISED",
    "MAX_OBJECT_BOXES",
    "PANDA_READY",
    "REASONS",
    "ArmConfig",
    "ArmError",
    "ArmModel",
    "GraspRejected",
    "IkResult",
    "IkSolver",
    "MotionPlan",
    "Planner",
    "RobotModel",
    "Scene",
    "Trajectory",
    "box_footprints",
    "find_hand_urdf",
    "grasp_transforms",
    "hand_closed",
    "hand_open",
    "object_boxes",
    "prism",
    "reason_counts",
    "scene_of",
    "time_parameterise",
    "wrench_in_grasp_frame",
]
