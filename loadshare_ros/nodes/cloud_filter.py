"""cloud_filter: the target object and its support plane from the depth camera's cloud.

Input: /camera/depth/points (sensor_msgs/PointCloud2, any layout, read from its serialized
bytes without copying the points; sensor QoS: of the frames that arrive while one is being
processed the newest two wait, older ones are dropped, never queued). Outputs:
target_cloud (x y z float32, unorganized, sensor QoS), support_plane (PoseStamped, latched:
position = foot of the target's centroid on the plane, z axis = plane normal, up, towards the
camera), /diagnostics with per-stage timings.

Every output carries the header of its input cloud. A cloud that cannot be read (layout
errors) is an ERROR, one without a target (empty, all NaN, no plane, no cluster) a WARN; a
changing frame_id or a stamp going backwards is a WARN and the cloud is still processed.
With ``crop.frame: base`` and ``base_frame`` set, the base's pose comes from /tf_static; a cloud
whose frame the tree does not yet connect to the base is a WARN and skipped.
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from loadshare_ros.core.errors import LoadshareError
from loadshare_ros.core.frames import frame_from_z, matrix_to_quat
from loadshare_ros.core.pointcloud import CloudLayoutError
from loadshare_ros.core.target import CloudFilterConfig, TargetError, extract_target
from loadshare_ros.node_table import CAMERA_TOPIC
from loadshare_ros.nodes.common import (
    ERROR,
    LATCHED_QOS,
    OK,
    SENSOR_OVERRIDES,
    SENSOR_QOS,
    WARN,
    LoadshareNode,
    run,
)
from loadshare_ros.nodes.conversions import (
    cloud_from_points,
    pose_from_arrays,
    stamp_ns,
    xyz_from_cdr,
)
from loadshare_ros.nodes.static_transforms import StaticTransforms, waiting_message


class CloudFilter(LoadshareNode):
    def __init__(self) -> None:
        super().__init__("cloud_filter", CloudFilterConfig)
        self._pub_target = self.create_publisher(
            PointCloud2, "target_cloud", SENSOR_QOS, qos_overriding_options=SENSOR_OVERRIDES
        )
        self._pub_plane = self.create_publisher(PoseStamped, "support_plane", LATCHED_QOS)
        # raw: the serialized bytes, read without copying the points (conversions.xyz_from_cdr)
        self.create_subscription(
            PointCloud2,
            CAMERA_TOPIC,
            self._on_cloud,
            SENSOR_QOS,
            raw=True,
            qos_overriding_options=SENSOR_OVERRIDES,
        )
        self.create_service(Trigger, "~/reset", self._reset)
        self._transforms = StaticTransforms(self)
        self._last_frame: str | None = None
        self._last_stamp: int | None = None
        self.diagnostics.report(OK, f"waiting for {CAMERA_TOPIC}")

    def _reset(self, request, response):
        self._last_frame = self._last_stamp = None
        response.success, response.message = True, "forgot the last frame_id and stamp"
        self.diagnostics.report(OK, "reset")
        return response

    def _on_cloud(self, data: bytes) -> None:
        self.diagnostics.count("clouds")
        start = time.perf_counter()
        try:
            header, xyz = xyz_from_cdr(data)
        except CloudLayoutError as exc:
            self.diagnostics.count("bad_layout")
            self.diagnostics.report(ERROR, f"unreadable cloud ({type(exc).__name__}): {exc}")
            return
        self._check_sequence(header)
        convert_ms = 1000.0 * (time.perf_counter() - start)
        config = self.config
        if config.crop_frame == "base":
            config = self._transforms.base_config(config, header.frame_id)
            if config is None:
                self.diagnostics.count("no_transform")
                self.diagnostics.report(WARN, waiting_message(self.config, header.frame_id))
                return
        try:
            target = extract_target(xyz, config)
        except TargetError as exc:
            self.diagnostics.count(f"no_target_{exc.stage}")
            self.diagnostics.report(
                WARN, f"no target: {exc}", stage=exc.stage, **_flat(exc.counts, exc.timings)
            )
            return
        except LoadshareError as exc:  # a cloud the chain cannot handle: reported, the node goes on
            self.diagnostics.count("chain_errors")
            self.diagnostics.report(ERROR, f"filter chain failed: {exc}", frame_id=header.frame_id)
            return
        start = time.perf_counter()
        plane = PoseStamped(header=header)
        rotation = frame_from_z(target.plane[:3], x_hint=(1.0, 0.0, 0.0))
        plane.pose = pose_from_arrays(target.foot, matrix_to_quat(rotation))
        # the plane first: the detector then pairs each target with its own frame's plane
        self._pub_plane.publish(plane)
        self._pub_target.publish(cloud_from_points(header, target.points))
        publish_ms = 1000.0 * (time.perf_counter() - start)
        self.diagnostics.count("targets")
        self.diagnostics.report(
            OK,
            f"target {len(target.points)} points, {target.clusters} clusters, "
            f"{target.timings['total']:.1f} ms",
            clusters=target.clusters,
            normal=" ".join(f"{v:.4f}" for v in target.plane[:3]),
            plane_offset=float(target.plane[3]),
            **{"ms.convert": convert_ms, "ms.publish": publish_ms},
            **_flat(target.counts, target.timings),
        )

    def _check_sequence(self, header: Header) -> None:
        frame, stamp = header.frame_id, stamp_ns(header.stamp)
        if self._last_frame is not None and frame != self._last_frame:
            self.diagnostics.count("frame_changes")
            self.diagnostics.report(
                WARN,
                f"frame_id changed from {self._last_frame!r} to {frame!r}; outputs follow the input's frame",
            )
        if self._last_stamp is not None and stamp < self._last_stamp:
            self.diagnostics.count("stamps_backwards")
            self.diagnostics.report(
                WARN,
                f"stamp went backwards by {(self._last_stamp - stamp) / 1e9:.3f} s "
                "(bag restarted or clock reset?); processing it",
            )
        self._last_frame, self._last_stamp = frame, stamp


def _flat(counts: dict, timings: dict) -> dict:
    return {**{f"points.{k}": v for k, v in counts.items()}, **{f"ms.{k}": v for k, v in timings.items()}}


def main(args=None) -> int:
    return run(lambda: CloudFilter(), args)


if __name__ == "__main__":
    sys.exit(main())
