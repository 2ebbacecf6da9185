"""Grasp feasibility, and the first feasible grasp along the ranking.

Feasibility of a grasp pose G (grasp convention of docs/interface.md, the hand's ``grasp_frame`` is
placed on G, or on G turned half a turn about its approach axis, which the three-finger hand
cannot tell apart): IK for G, then for the straight line back to the pre-grasp (G moved
``pregrasp_distance`` back along its approach z) and up to the lifted pose (G moved
``lift_height`` up the support normal), every ``continuity.path_step`` along them seeded with its
neighbour's solution: the solutions are continuous when each one converges from its neighbour and
no joint moves more than ``continuity.max_joint_step`` between neighbours (no flip). Where the
lines from G's configuration flip or collide, they are walked again from G's other IK branches
(the 7-DOF arm reaches G with its elbow elsewhere), ``WALK_BRANCHES`` more at most. Every sample
(``check.step`` apart) of home -> pre-grasp -> grasp -> hand closed -> lift must be
collision-free: self-collision, a slab under the support plane, the object's bounding boxes (the
hand may touch the object from the pre-grasp on). When the straight joint motion from home to
the pre-grasp collides, the hand comes down onto the pre-grasp from ``VIA_HEIGHT`` above it.
Where the approach from ``pregrasp_distance`` is infeasible, shorter and longer stand-offs are tried
(``pregrasp_min_distance``, ``pregrasp_max_distance``): beside the arm, a sideways approach reaches
its pre-grasp only close in; above a crate's lower wall, the open fingers clear the taller walls'
box only farther out.
Poses in the cloud frame are mapped to the arm's base frame through the configured ``base_pose``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterator, Sequence

import numpy as np

from loadshare_ros.core.arm.config import ARM_JOINTS, ArmConfig, ArmError, GraspRejected
from loadshare_ros.core.arm.ik import IkSolver
from loadshare_ros.core.arm.model import RobotModel, hand_closed, hand_open
from loadshare_ros.core.arm.scene import Scene, check_scene, object_width
from loadshare_ros.core.arm.trajectory import Trajectory, time_parameterise

ALTERNATIVE_SEEDS = 8  # more IK seeds tried when the grasp configuration collides or its walks fail
# Rejections another IK branch of the grasp may avoid; unreachable and joint_limits are the
# pose's own (no seed of the table reaches it within the limits).
BRANCH_BOUND = ("discontinuity", "collision")
# Branches walked in all after the first: of the population's grasps that another branch saved,
# three in four were on the first or second one tried; each failing branch costs a walk.
WALK_BRANCHES = 2
SAME_BRANCH = 0.1  # [rad] IK solutions of the grasp closer than this in every joint are one branch
# Panda joint 2 (shoulder) in the base frame, and an upper bound of the grasp frame's distance
# from it: the sum of the link offsets |(0.0825, 0.316)| + |(0.0825, 0.384)| + |(0.088, 0.107)|
# + the hand's 0.08 m = 0.938 m (triangle inequality).
SHOULDER = np.array([0.0, 0.0, 0.333])
MAX_REACH = 0.94
OUT_OF_REACH = f"the arm reaches {MAX_REACH} m"
STANDOFF_STEP = 0.03  # [m] between the pre-grasp stand-offs tried (Planner.standoffs)
VIA_HEIGHT = 0.25  # [m] above the pre-grasp, where the hand comes down from when needed
START_LIMIT_TOLERANCE = 0.01  # [rad] a measured start may overshoot a joint limit by this much
# A half turn about the grasp's z (approach) axis: swaps the hand's finger sides, same grasp.
TURN_OVER = np.diag([-1.0, -1.0, 1.0, 1.0])
# Outcomes kept for a replan on the same scene, start and parameters: a new ranking of the same
# candidates (the human grasp refined frame by frame) repeats most of the last one's poses.
REMEMBERED = 256
Rejection = tuple[int, str, str]  # (ranking index, reason, detail)


@dataclasses.dataclass(frozen=True)
class MotionPlan:
    """A feasible grasp: its ranking index, the pose the hand takes (4, 4, cloud frame; the
    ranked pose, or that pose turned over about its approach axis when ``turned``), the three IK
    solutions (7,), the closed hand (4,) and the trajectory."""

    index: int
    pose: np.ndarray
    turned: bool
    q_pregrasp: np.ndarray
    q_grasp: np.ndarray
    q_lift: np.ndarray
    hand_closed: np.ndarray
    trajectory: Trajectory


def dense(path: np.ndarray, step: float) -> np.ndarray:
    """(S, n) configurations along the polyline ``path`` (K, n), at most ``step`` apart in every
    joint, every vertex included."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, math.ceil(float(np.abs(b - a).max()) / step))
        s = np.linspace(0.0, 1.0, n + 1)[1:, None]
        out.append(a + s * (b - a))
    return np.vstack(out)


def coarse_to_fine(n: int, stride: int = 16) -> np.ndarray:
    """0 .. n-1 in the order a collision is found soonest: the last one (the pre-grasp, where a
    motion ends), every ``stride``-th, then those halfway between, and so on to every one."""
    if n == 0:
        return np.zeros(0, dtype=int)
    order, seen = [np.array([n - 1])], np.zeros(n, dtype=bool)
    seen[n - 1] = True
    while stride >= 1:
        k = np.arange(0, n, stride)
        k = k[~seen[k]]
        seen[k] = True
        order.append(k)
        stride //= 2
    return np.concatenate(order)


def _scene_key(scene: Scene) -> tuple:
    """A scene's arrays as bytes: two scenes with equal keys give every grasp the same plan."""
    return tuple(
        None if a is None else (np.shape(a), np.asarray(a, dtype=float).tobytes())
        for a in (getattr(scene, f.name) for f in dataclasses.fields(scene))
    )


def with_hand(path: np.ndarray, hand: np.ndarray) -> np.ndarray:
    """(K, 11) full configurations of an arm path (K, 7) with the hand joints (4,) fixed."""
    return np.column_stack([path, np.tile(hand, (len(path), 1))])


class Planner:
    """Plans the motion to grasp poses on a RobotModel with its IkSolver, in the scene last set."""

    def __init__(self, robot: RobotModel, ik: IkSolver, config: ArmConfig) -> None:
        self.robot, self.ik, self.config = robot, ik, config
        self.scene: Scene | None = None
        self._outcomes: dict[bytes, MotionPlan | GraspRejected] = {}  # grasp pose -> its outcome
        self._outcomes_for: tuple | None = None  # (config, scene, start) they hold for

    def set_scene(self, scene: Scene) -> None:
        """Place the support slab and the object boxes (cloud frame) for the plans that follow."""
        self.robot.place_scene(scene, self.config.base_transform())
        self.scene = scene

    def trajectory(self, segments: Sequence[np.ndarray], names: Sequence[str]) -> Trajectory:
        """The polylines of full configurations (7 arm then 4 hand joints) [rad] timed within
        ``velocity_scale`` times the joints' velocity and acceleration limits (time_parameterise)."""
        scale = self.config.velocity_scale
        return time_parameterise(
            segments,
            names,
            self.robot.joint_names,
            scale * self.robot.velocity_limit,
            scale * self.robot.acceleration_limit,
        )

    def select(
        self,
        grasps: np.ndarray,
        scene: Scene,
        max_candidates: int | None = None,
        start: np.ndarray | None = None,
    ) -> tuple[MotionPlan | None, list[Rejection]]:
        """Walk the ranking and plan the first feasible grasp. A pose walked since the scene,
        the start or the parameters last changed is not planned again (``forget``).

        Args:
            grasps: (N, 4, 4) grasp poses in the cloud frame, best first.
            scene: support plane and object boxes, cloud frame.
            max_candidates: stop after this many (None: all).
            start: (7,) the arm's measured configuration [rad], where the motion starts (None:
                the ``home`` parameter).
        Returns:
            (the plan of the first feasible grasp or None, the (index, reason, detail) of every
            grasp rejected before it).
        Raises:
            ArmError: a pose, the scene or the start is not finite, or the start is not 7 joints
                within the joint limits (``START_LIMIT_TOLERANCE``).
        """
        grasps = np.asarray(grasps, dtype=float)
        if start is not None:
            start = np.asarray(start, dtype=float)
            if start.shape != (len(ARM_JOINTS),) or not np.all(np.isfinite(start)):
                raise ArmError(f"the start configuration must be {len(ARM_JOINTS)} finite joint angles")
            lo = self.robot.lower[:7] - START_LIMIT_TOLERANCE
            hi = self.robot.upper[:7] + START_LIMIT_TOLERANCE
            if np.any(start < lo) or np.any(start > hi):
                raise ArmError(
                    f"the start configuration {np.round(start, 3).tolist()} is outside the joint limits"
                )
        if grasps.ndim != 3 or grasps.shape[1:] != (4, 4) or not np.all(np.isfinite(grasps)):
            raise ArmError("grasp poses must be finite (N, 4, 4) transforms")
        check_scene(scene)
        self.set_scene(scene)
        inputs = (self.config, _scene_key(scene), None if start is None else start.tobytes())
        if inputs != self._outcomes_for or len(self._outcomes) > REMEMBERED:
            self._outcomes, self._outcomes_for = {}, inputs
        rejections: list[Rejection] = []
        for i in range(len(grasps) if max_candidates is None else min(len(grasps), max_candidates)):
            pose = grasps[i].tobytes()
            outcome = self._outcomes.get(pose)
            if outcome is None:
                outcome = self._outcomes[pose] = self._plan_either_way(i, grasps[i], start)
            if isinstance(outcome, MotionPlan):
                return dataclasses.replace(outcome, index=i), rejections
            rejections.append((i, outcome.reason, outcome.detail))
        return None, rejections

    def forget(self) -> None:
        """Drop the outcomes kept for a replan (``select`` plans every grasp again)."""
        self._outcomes, self._outcomes_for = {}, None

    def _plan_either_way(
        self, index: int, grasp: np.ndarray, start: np.ndarray | None
    ) -> MotionPlan | GraspRejected:
        """The plan of the grasp, else of the grasp turned over (the hand is symmetric under a
        half turn about its approach axis), else the grasp's own rejection."""
        try:
            return self.plan(index, grasp, start)
        except GraspRejected as exc:
            first = exc
        if first.detail.endswith(OUT_OF_REACH):  # the turned-over pose is just as far
            return first
        try:
            return dataclasses.replace(self.plan(index, grasp @ TURN_OVER, start), turned=True)
        except GraspRejected:
            return first

    def plan(self, index: int, grasp: np.ndarray, start: np.ndarray | None = None) -> MotionPlan:
        """The motion to one grasp pose, or GraspRejected saying why not.

        The grasp configuration is solved first (seeded with the start, then the seed table); the approach
        and the lift are straight Cartesian lines walked from it in steps of at most
        ``continuity.path_step``, each IK seeded with its neighbour's solution; where they flip or
        collide, from the grasp's other collision-free IK branches in turn (``_free_grasps``).
        The rejection is the first branch's. The hand's closing and the lift are checked before
        the approach: every stand-off shares them.

        Args:
            index: the grasp's index in the ranking (kept in the plan).
            grasp: (4, 4) grasp pose in the cloud frame (docs/interface.md convention).
            start: (7,) the arm's configuration the motion starts from [rad] (None: ``home``).
        Raises:
            ArmError: no scene set yet.
            GraspRejected: unreachable, joint_limits, collision or discontinuity.
        """
        cfg, scene = self.config, self.scene
        if scene is None:
            raise ArmError("set_scene() first: the support plane is unknown")
        base_inv = np.linalg.inv(cfg.base_transform())
        t_grasp = base_inv @ grasp
        up = base_inv[:3, :3] @ (np.asarray(scene.plane_normal) / np.linalg.norm(scene.plane_normal))
        home = np.asarray(cfg.home if start is None else start, dtype=float)

        reach = float(np.linalg.norm(t_grasp[:3, 3] - SHOULDER))
        if reach > MAX_REACH:  # no IK needed to know
            raise GraspRejected("unreachable", f"grasp pose {reach:.2f} m from the shoulder, {OUT_OF_REACH}")
        q_grasp = self._ik_or_reject("grasp", t_grasp, [home], cfg.ik_seeds - 1)
        opened, closed = hand_open(), hand_closed(object_width(scene, grasp))
        begin = np.concatenate([home, opened])
        if self.robot.in_collision(begin):
            raise GraspRejected("collision", f"start configuration: {self._pair_text(begin)}")
        first: GraspRejected | None = None
        # one check at the grasp itself before walking the lines rejects most colliding grasps at
        # a fraction of the cost
        for q in itertools.islice(self._free_grasps(q_grasp, t_grasp, opened), 1 + WALK_BRANCHES):
            try:
                return self._plan_from(index, grasp, t_grasp, q, up, begin, opened, closed)
            except GraspRejected as exc:
                first = first or exc
                # the pose itself out of reach (or of the limits) from every seed: so from every branch
                if exc.reason not in BRANCH_BOUND:
                    break
        assert first is not None  # _free_grasps yields or raises
        raise first

    def _plan_from(
        self,
        index: int,
        grasp: np.ndarray,
        t_grasp: np.ndarray,
        q_grasp: np.ndarray,
        up: np.ndarray,
        begin: np.ndarray,
        opened: np.ndarray,
        closed: np.ndarray,
    ) -> MotionPlan:
        """The motion through the collision-free grasp configuration ``q_grasp`` (plan)."""
        cfg = self.config
        at_grasp = np.concatenate([q_grasp, opened])
        lift = StraightLine(self, "lift", t_grasp, up, q_grasp).to(cfg.lift_height)
        closing = [np.array([at_grasp, np.concatenate([q_grasp, closed])]), with_hand(lift, closed)]
        # the stand-offs share the closing and the lift: checked once, before any of them
        self._check(closing, ("grasp", "closed", "lift"), hand_touches_object=True)
        first: GraspRejected | None = None
        back = StraightLine(self, "pre-grasp", t_grasp, -t_grasp[:3, 2], q_grasp)  # one walk for all
        for standoff in self.standoffs():
            try:
                approach = with_hand(back.to(standoff)[::-1], opened)
                self._check([approach], ("pregrasp", "grasp"), hand_touches_object=True)
                to_pregrasp, names = self._to_pregrasp(begin, opened, t_grasp, approach[0, :7], up, standoff)
                break
            except GraspRejected as exc:
                first = first or exc
        else:
            assert first is not None  # standoffs() is never empty
            raise first
        q_pre = approach[0, :7]
        grasping = [approach, *closing]
        return MotionPlan(
            index,
            grasp,
            False,
            q_pre,
            q_grasp,
            lift[-1],
            closed,
            self.trajectory(to_pregrasp + grasping, names + ("grasp", "closed", "lift")),
        )

    def standoffs(self) -> np.ndarray:
        """The pre-grasp stand-offs tried in turn [m]: ``pregrasp_distance``, then one step
        shorter, one step longer and so on, steps at most ``STANDOFF_STEP``, within
        ``pregrasp_min_distance`` .. ``pregrasp_max_distance``."""
        cfg = self.config
        preferred = cfg.pregrasp_distance

        def steps(bound: float) -> np.ndarray:  # from the preferred to the bound, the preferred left out
            n = math.ceil(abs(bound - preferred) / STANDOFF_STEP - 1e-9)
            return np.linspace(preferred, bound, n + 1)[1:]

        shorter = steps(min(cfg.pregrasp_min_distance, preferred))
        longer = steps(max(cfg.pregrasp_max_distance, preferred))
        both = [x for pair in itertools.zip_longest(shorter, longer) for x in pair if x is not None]
        return np.array([preferred, *both])

    def _to_pregrasp(
        self,
        begin: np.ndarray,
        opened: np.ndarray,
        t_grasp: np.ndarray,
        q_pre: np.ndarray,
        up: np.ndarray,
        standoff: float,
    ) -> tuple[list[np.ndarray], tuple[str, ...]]:
        """The collision-free segments from the start ``begin`` (11,) to the pre-grasp ``standoff``
        back from the grasp, the hand ``opened``, and their waypoint names: the straight joint
        motion, else down onto the pre-grasp from ``VIA_HEIGHT`` above it."""
        direct = [np.array([begin, np.concatenate([q_pre, opened])])]
        names: tuple[str, ...] = ("home", "pregrasp")
        if self._collision(direct, names, hand_touches_object=False, coarse=True) is None:
            return direct, names
        t_pre = t_grasp.copy()
        t_pre[:3, 3] -= standoff * t_grasp[:3, 2]
        down = StraightLine(self, "above pre-grasp", t_pre, up, q_pre).to(VIA_HEIGHT)[::-1]
        to_pregrasp = [np.array([begin, np.concatenate([down[0], opened])]), with_hand(down, opened)]
        names = ("home", "above_pregrasp", "pregrasp")
        self._check(to_pregrasp, names, hand_touches_object=False, coarse=True)
        return to_pregrasp, names

    def _free_grasps(
        self, q_grasp: np.ndarray, t_grasp: np.ndarray, opened: np.ndarray
    ) -> Iterator[np.ndarray]:
        """The collision-free arm configurations at the grasp, each on its own IK branch:
        ``q_grasp`` if it is one, then the other IK solutions from the next
        ``ALTERNATIVE_SEEDS`` table seeds. The 7-DOF arm reaches one pose with its elbow
        elsewhere: above a table's leg, not into it; or on a branch the lift or the approach
        can follow, where from another a joint flips or the arm meets the object.

        Raises:
            GraspRejected: collision, when every solution tried collides (q_grasp's pair).
        """

        def collision(q: np.ndarray) -> GraspRejected | None:
            return self._collision([np.concatenate([q, opened])[None]], ("grasp",), hand_touches_object=True)

        first = collision(q_grasp)
        free = first is None
        if free:
            yield q_grasp
        tried = [q_grasp]
        for q in self._alternative_grasps(t_grasp):
            if any(np.abs(q - t).max() < SAME_BRANCH for t in tried):
                continue  # a branch already tried
            tried.append(q)
            if collision(q) is None:
                free = True
                yield q
        if not free:
            assert first is not None
            raise first

    def _alternative_grasps(self, t_grasp: np.ndarray) -> Iterator[np.ndarray]:
        """The IK solutions of t_grasp from the table seeds after those that gave q_grasp."""
        tried = self.config.ik_seeds - 1  # the home seed and these table seeds gave q_grasp
        for k in self.ik.nearest_seeds(t_grasp, tried + 1 + ALTERNATIVE_SEEDS)[tried:]:
            result = self.ik.solve(t_grasp, [self.ik.seed_q[k]])
            if result.success:
                yield result.q

    def _collision(
        self,
        segments: Sequence[np.ndarray],
        names: tuple[str, ...],
        hand_touches_object: bool,
        coarse: bool = False,
    ) -> GraspRejected | None:
        """The rejection (collision) at a colliding sample of the segments (each checked after its
        first configuration; a one-configuration segment is checked itself), None when every
        sample is free: the first colliding sample along them, or with ``coarse`` the first one
        found checking coarse to fine (``coarse_to_fine``): a motion from home that collides, as
        most near the base do, is found after a few samples instead of most of them."""
        step = self.config.check_step
        samples = [dense(path, step)[1 if len(path) > 1 else 0 :] for path in segments]
        segment = np.repeat(np.arange(len(samples)), [len(q) for q in samples])
        path = np.concatenate(samples)
        self.robot.set_pairs(hand_touches_object)
        try:
            for k in coarse_to_fine(len(path)) if coarse else range(len(path)):
                if self.robot.in_collision(path[k]):
                    where = " -> ".join(names[segment[k] : segment[k] + 2])
                    return GraspRejected("collision", f"{where}: {self._pair_text(path[k])}")
            return None
        finally:
            self.robot.set_pairs(hand_touches_object=False)

    def _check(
        self,
        segments: Sequence[np.ndarray],
        names: tuple[str, ...],
        hand_touches_object: bool,
        coarse: bool = False,
    ) -> None:
        """Raise the collision of the segments (``_collision``), if any."""
        rejection = self._collision(segments, names, hand_touches_object, coarse)
        if rejection is not None:
            raise rejection

    def _pair_text(self, q: np.ndarray) -> str:
        pair = self.robot.colliding_pair(q)
        return f"{pair[0]} with {pair[1]}" if pair else "collision"

    def _ik_or_reject(
        self, what: str, target: np.ndarray, seeds: list[np.ndarray], table_seeds: int
    ) -> np.ndarray:
        """The IK solution of target (seeds, then table seeds), or GraspRejected: joint_limits
        when only a solution outside the limits exists, else unreachable."""
        result = self.ik.solve(target, seeds, table_seeds)
        if result.success:
            return result.q
        free = self.ik.solve(target, [result.q, *seeds], 2, limits=False)
        if free.success:
            # a revolute joint a full turn out is the same joint inside its range
            lo, hi = self.robot.lower[:7], self.robot.upper[:7]
            wrapped = lo + np.mod(free.q - lo, 2 * math.pi)
            if np.all(wrapped <= hi):
                return wrapped
            raise GraspRejected("joint_limits", f"{what} pose needs joints outside their limits")
        raise GraspRejected(
            "unreachable",
            f"{what} pose out of reach (best error "
            f"{result.position_error * 1e3:.1f} mm, "
            f"{math.degrees(result.angle_error):.1f} deg)",
        )


class StraightLine:
    """IK solutions along a straight line from a solved pose, its orientation fixed, each seeded
    with its neighbour's solution: poses every ``continuity.path_step``, then the exact end.

    The walk is extended on demand and kept, so the pre-grasp stand-offs tried in turn share one
    (a shorter one's poses are a longer one's first ones), and once a pose has failed every
    longer line fails with it, without solving again.
    """

    def __init__(
        self, planner: Planner, what: str, start: np.ndarray, direction: np.ndarray, q_start: np.ndarray
    ) -> None:
        self._planner, self._what = planner, what
        self._start, self._direction = start, np.asarray(direction, dtype=float)
        self._path = [q_start]  # the solutions at 0, 1, 2... steps
        self._failed: GraspRejected | None = None

    def to(self, distance: float) -> np.ndarray:
        """(K, 7) the solutions from the start to ``distance`` [m] along the line.

        Raises:
            GraspRejected: a pose on the line has no solution near its neighbour's
                (discontinuity when that pose is reachable from elsewhere, else unreachable or
                joint_limits), or a joint jumps more than ``continuity.max_joint_step``
                between neighbours (discontinuity).
        """
        step = self._planner.config.continuity_path_step
        whole = math.floor(distance / step + 1e-9)
        while len(self._path) <= whole:
            if self._failed is not None:
                raise self._failed
            try:
                self._path.append(self._solve(len(self._path) * step, self._path[-1]))
            except GraspRejected as exc:
                self._failed = exc
                raise
        path = self._path[: whole + 1]
        if distance - whole * step > 1e-9:  # the end, less than a step on
            path = [*path, self._solve(distance, path[-1])]
        return np.array(path if len(path) > 1 else path * 2)  # a segment even at distance 0

    def _solve(self, distance: float, seed: np.ndarray) -> np.ndarray:
        planner = self._planner
        target = self._start.copy()
        target[:3, 3] = self._start[:3, 3] + distance * self._direction
        result = planner.ik.solve(target, [seed])
        if not result.success:
            # raises unreachable or joint_limits unless the pose is reachable from elsewhere
            planner._ik_or_reject(self._what, target, [], planner.config.ik_seeds)
            raise GraspRejected(
                "discontinuity",
                f"{self._what}: the straight line leaves the grasp's IK branch {distance * 100:.0f} cm out",
            )
        jump = float(np.abs(result.q - seed).max())
        if jump > planner.config.continuity_max_joint_step:
            raise GraspRejected(
                "discontinuity", f"{self._what}: a joint jumps {jump:.2f} rad between neighbouring poses"
            )
        return result.q
