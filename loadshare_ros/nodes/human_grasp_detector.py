"""human_grasp_detector: latches the object, estimates its centre of gravity, finds the human grasp.

Inputs: target_cloud (PointCloud2, sensor data QoS) and support_plane (PoseStamped, latched),
both from cloud_filter; each cloud is paired with the plane of the same stamp. Outputs
(reliable, transient local, headers from the cloud): object_cloud (x y z float32, the object
alone), object_cog and human_grasp (PointStamped), /diagnostics. ``~/reset``
(std_srvs/Trigger) forgets the object and the grasp, as does a cloud stamped more than
``common.STAMP_JUMP`` before the newest one (a looped bag, a restarted driver); a cloud a little
older than the last is dropped. The state machine is
``loadshare_ros.core.human_grasp``.

With ``state_file`` set, the latched object and the reported grasp are saved there; a node that
restarts after a crash (a respawn) resumes from the file on its first cloud, republishing the
saved outputs with their original headers, when the file was kept alive until less than
``RESUME_MAX_AGE`` ago, is in the cloud's frame and the object is still where it was. A clean
shutdown, a reset or a forget deletes the file.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import Point, PointStamped, PoseStamped
from rclpy.qos import HistoryPolicy, QoSProfile
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from loadshare_ros.core.errors import FrameError, LoadshareError
from loadshare_ros.core.frames import quat_to_matrix
from loadshare_ros.core.human_grasp import (
    RESUME_OVERLAP,
    DetectorState,
    HumanGraspConfig,
    SavedState,
    StateFileError,
    load_state,
    resume_overlap,
    save_state,
    step,
)
from loadshare_ros.nodes.common import (
    ERROR,
    LATCHED_QOS,
    OK,
    SENSOR_OVERRIDES,
    SENSOR_QOS,
    WARN,
    LoadshareNode,
    StampClock,
    run,
)
from loadshare_ros.nodes.conversions import (
    cloud_from_points,
    cloud_to_xyz,
    pose_to_arrays,
    stamp_from_ns,
    stamp_ns,
)
from loadshare_ros.nodes.latched import remember

# support_plane: latched, with a queue deeper than a replay's target queue (graph.REPLAY_DEPTH),
# so that a lagging detector still receives the plane of every frame it has to process
PLANE_HISTORY = 16
PLANE_QOS = QoSProfile(
    depth=PLANE_HISTORY,
    history=HistoryPolicy.KEEP_LAST,
    reliability=LATCHED_QOS.reliability,
    durability=LATCHED_QOS.durability,
)
# The state file's modification time is refreshed this often while the object is latched, and a
# file older than RESUME_MAX_AGE is from a run that ended long ago, not from a crash just now.
STATE_KEEPALIVE = 1.0  # [s]
RESUME_MAX_AGE = 30.0  # [s]
# The saved grasp is rewritten once the reported grasp moved this far from it: the grasp is
# updated every frame while the hand stays, by far less than the planners replan for.
GRASP_SAVE_DISTANCE = 0.005  # [m]


def point_stamped(header, p: np.ndarray) -> PointStamped:
    return PointStamped(header=header, point=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])))


class HumanGraspDetector(LoadshareNode):
    def __init__(self) -> None:
        super().__init__("human_grasp_detector", HumanGraspConfig)
        self._state = DetectorState()
        self._plane: tuple[np.ndarray, np.ndarray] | None = None
        self._plane_frame = ""
        # the last planes by stamp: a target cloud is paired with its own frame's plane (cloud_filter
        # publishes it first), the latest one when that is gone
        self._planes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._last: tuple[str, int] | None = None  # frame_id and stamp of the last good cloud
        self._stamps = StampClock()
        self._saved: SavedState | None = None  # what the state file holds
        self._touched = 0.0  # time.monotonic() of the state file's last refresh
        self._resume = self._read_state()
        self._pub_cloud = self.create_publisher(PointCloud2, "object_cloud", LATCHED_QOS)
        self._pub_cog = self.create_publisher(PointStamped, "object_cog", LATCHED_QOS)
        self._pub_grasp = self.create_publisher(PointStamped, "human_grasp", LATCHED_QOS)
        self.create_subscription(PoseStamped, "support_plane", self._on_plane, PLANE_QOS)
        self.create_subscription(
            PointCloud2, "target_cloud", self._on_cloud, SENSOR_QOS, qos_overriding_options=SENSOR_OVERRIDES
        )
        self.create_service(Trigger, "~/reset", self._reset)
        self.diagnostics.report(OK, "waiting for target_cloud")

    def on_config(self, config: HumanGraspConfig) -> None:
        self._forget()  # a reference latched under other parameters no longer applies

    def _forget(self) -> None:
        self._state = DetectorState()
        self._last = None
        self._resume = self._saved = None
        self._remove_state()

    def destroy_node(self) -> None:
        self._remove_state()  # a clean stop: the next start begins a new lift
        super().destroy_node()

    def _state_path(self) -> Path | None:
        return Path(self.config.state_file) if self.config.state_file else None

    def _remove_state(self) -> None:
        path = self._state_path()
        if path is not None:
            path.unlink(missing_ok=True)

    def _read_state(self) -> SavedState | None:
        path = self._state_path()
        if path is None or not path.exists():
            return None
        age = time.time() - path.stat().st_mtime
        try:
            if age > RESUME_MAX_AGE:
                raise StateFileError(
                    f"{path} was last kept alive {age:.0f} s ago (a run that ended, "
                    f"not a restart; at most {RESUME_MAX_AGE:.0f} s)"
                )
            return load_state(path, self.config)
        except StateFileError as exc:
            self.diagnostics.report(WARN, f"state_file not resumed: {exc}")
            self._remove_state()
            return None

    def _resume_from(self, saved: SavedState, frame_id: str, stamp: int, points: np.ndarray) -> None:
        """Take the saved state if the first cloud still shows its object, else start over."""
        overlap = 0.0
        if frame_id == saved.frame_id and stamp >= saved.latched_ns:
            overlap = resume_overlap(saved, points, self.config)
        if overlap < RESUME_OVERLAP:
            self.diagnostics.report(
                WARN,
                f"state_file not resumed: the cloud (frame {frame_id!r}) "
                f"shows {overlap:.0%} of the saved object (frame "
                f"{saved.frame_id!r}; {RESUME_OVERLAP:.0%} needed)",
            )
            self._remove_state()
            return
        self._state, self._saved = saved.state, saved
        ref = saved.state.reference
        latched = Header(frame_id=saved.frame_id, stamp=stamp_from_ns(saved.latched_ns))
        self._pub_cloud.publish(cloud_from_points(latched, ref.cloud))
        self._pub_cog.publish(point_stamped(latched, ref.cog))
        if saved.state.grasp is not None:
            grasped = Header(frame_id=saved.frame_id, stamp=stamp_from_ns(saved.grasp_ns))
            self._pub_grasp.publish(point_stamped(grasped, saved.state.grasp))
        self.diagnostics.count("resumed")
        self.diagnostics.report(
            OK, f"resumed the latched object from {self._state_path()} ({overlap:.0%} of it in view)"
        )

    def _save(self, frame_id: str, stamp: int, update) -> None:
        """Keep the state file in step with the published outputs, and alive."""
        path, saved = self._state_path(), self._saved
        if path is None or self._state.reference is None:
            return
        if update.latched:
            saved = SavedState(self._state, frame_id, stamp, 0)
        elif update.grasp is not None and (
            saved.state.grasp is None
            or np.linalg.norm(update.grasp - saved.state.grasp) >= GRASP_SAVE_DISTANCE
        ):
            saved = SavedState(self._state, frame_id, saved.latched_ns, stamp)
        now = time.monotonic()
        try:
            if saved is not self._saved:
                save_state(path, saved)
                self._saved, self._touched = saved, now
            elif now - self._touched >= STATE_KEEPALIVE:
                os.utime(path)
                self._touched = now
        except OSError as exc:
            self.diagnostics.count("state_file_errors")
            self.diagnostics.report(ERROR, f"state_file {path} not written: {exc}")

    def _reset(self, request, response):
        self._stamps.clear()
        self._forget()
        response.success, response.message = True, "forgot the object reference, CoG and grasp"
        self.diagnostics.report(OK, "reset: waiting for the object to be still")
        return response

    def _on_plane(self, msg: PoseStamped) -> None:
        position, quat = pose_to_arrays(msg.pose)
        try:
            normal = quat_to_matrix(quat)[:, 2]
        except FrameError as exc:
            self.diagnostics.report(ERROR, f"support_plane ignored: {exc}")
            return
        if not np.all(np.isfinite(position)):
            self.diagnostics.report(ERROR, f"support_plane ignored: non-finite position {position}")
            return
        self._plane, self._plane_frame = (position, normal), msg.header.frame_id
        remember(self._planes, stamp_ns(msg.header.stamp), self._plane, PLANE_HISTORY)

    def _on_cloud(self, msg: PointCloud2) -> None:
        start = time.perf_counter()
        header, stamp = msg.header, stamp_ns(msg.header.stamp)
        jump = self._stamps.jumped_back(stamp)
        if jump:
            self.diagnostics.count("stamp_jumps")
            self.diagnostics.report(
                WARN,
                f"target_cloud stamp jumped back {jump:.1f} s (a looped bag or "
                "a restarted camera): the object reference is forgotten",
            )
            self._forget()
        if self._last is not None and header.frame_id != self._last[0]:
            self.diagnostics.report(
                WARN,
                f"target_cloud frame_id changed from {self._last[0]!r} to "
                f"{header.frame_id!r}: the object reference is forgotten",
            )
            self._forget()
        if self._last is not None and stamp < self._last[1]:
            self.diagnostics.report(
                WARN,
                "target_cloud stamp went backwards: frame dropped",
                stamp_ns=stamp,
                last_stamp_ns=self._last[1],
            )
            return
        self.diagnostics.count("clouds")
        plane = self._planes.get(stamp, self._plane)
        if plane is not None and self._plane_frame != header.frame_id:
            self.diagnostics.report(
                WARN,
                f"support_plane is in {self._plane_frame!r}, the cloud in "
                f"{header.frame_id!r}: plane not used",
            )
            plane = None
        try:
            points = cloud_to_xyz(msg).reshape(-1, 3)
            if self._resume is not None:
                saved, self._resume = self._resume, None
                self._resume_from(saved, header.frame_id, stamp, points)
            self._state, update = step(self._state, points, plane, self.config)
        except LoadshareError as exc:  # CloudLayoutError, GraspInputError, CogError
            self.diagnostics.count(type(exc).__name__)
            self.diagnostics.report(ERROR, f"target_cloud rejected: {exc}")
            return
        self._last = (header.frame_id, stamp)
        self._save(header.frame_id, stamp, update)
        ref = self._state.reference
        if update.latched:
            self._pub_cloud.publish(cloud_from_points(header, ref.cloud))
            self._pub_cog.publish(point_stamped(header, ref.cog))
        if update.grasp is not None:
            self._pub_grasp.publish(point_stamped(header, update.grasp))
        phase = "waiting" if ref is None else ("grasped" if self._state.grasp is not None else "latched")
        ms = (time.perf_counter() - start) * 1e3
        if ref is None and plane is None and self.config.cog_method != "aabb":
            self.diagnostics.report(WARN, "waiting for support_plane", phase=phase, ms=ms)
        else:
            self.diagnostics.report(
                OK,
                phase,
                phase=phase,
                new_points=update.new_points,
                motion=update.motion,
                overlap=update.overlap,
                ms=ms,
            )


def main(args=None) -> int:
    return run(lambda: HumanGraspDetector(), args)


if __name__ == "__main__":
    sys.exit(main())
