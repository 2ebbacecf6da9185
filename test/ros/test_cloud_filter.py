"""cloud_filter on real DDS: a real VGA cloud, every bad input of the issue, then good clouds
again, 30 Hz input without a backlog, and a burst that loses no frame it need not."""

from __future__ import annotations

import time

import numpy as np
import pytest
from conftest import REAL_DATA, ROOT, spin_until
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message
from scipy.spatial import cKDTree
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from loadshare_ros.core.frames import quat_to_matrix
from loadshare_ros.core.pcd import read_pcd
from loadshare_ros.nodes.common import LATCHED_QOS, SENSOR_QOS
from loadshare_ros.nodes.conversions import cloud_from_points, cloud_to_xyz, stamp_ns

FRAME = "camera_depth_optical_frame"
NODE = "/loadshare/cloud_filter"


class Harness:
    """Publishes clouds to the node and collects what it answers."""

    def __init__(self, node) -> None:
        self.node = node
        self.pub = node.create_publisher(PointCloud2, "/camera/depth/points", SENSOR_QOS)
        self.targets: list[PointCloud2] = []
        self.planes: list[PoseStamped] = []
        self.diags: list[DiagnosticStatus] = []
        node.create_subscription(PointCloud2, "/loadshare/target_cloud", self.targets.append, SENSOR_QOS)
        node.create_subscription(PoseStamped, "/loadshare/support_plane", self.planes.append, LATCHED_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.sec = 100

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.diags += [s for s in msg.status if s.name == NODE]

    def header(self, frame: str = FRAME, sec: int | None = None) -> Header:
        if sec is None:
            self.sec += 1
            sec = self.sec
        h = Header(frame_id=frame)
        h.stamp.sec = sec
        return h

    def send(self, msg: PointCloud2, expect: str, level: bytes) -> DiagnosticStatus:
        """Publish until a diagnostic of ``level`` containing ``expect`` comes back."""
        seen = len(self.diags)
        for _ in range(5):  # best effort: a cloud may be lost, send it again
            self.pub.publish(msg)
            if spin_until(
                self.node,
                lambda: any(expect in d.message and d.level == level for d in self.diags[seen:]),
                timeout=4.0,
            ):
                return next(d for d in self.diags[seen:] if expect in d.message and d.level == level)
        raise AssertionError(
            f"no {level!r} diagnostic with {expect!r}; got "
            f"{[(d.level, d.message) for d in self.diags[seen:]]}"
        )

    def good(self, cloud: np.ndarray, frame: str = FRAME, sec: int | None = None) -> PointCloud2:
        """Send a good cloud; return the target_cloud answering it (same header)."""
        msg = cloud_from_points(self.header(frame, sec), cloud, layout="openni")
        status = self.send(msg, "target", DiagnosticStatus.OK)
        assert spin_until(
            self.node, lambda: any(t.header.stamp == msg.header.stamp for t in self.targets), 5.0
        )
        target = next(t for t in self.targets if t.header.stamp == msg.header.stamp)
        assert target.header.frame_id == frame
        values = {kv.key: kv.value for kv in status.values}
        for stage in ("crop", "voxel", "plane", "outliers", "cluster", "unstack", "total"):
            assert float(values[f"ms.{stage}"]) >= 0.0
        return target


def _raw(header: Header, fields, point_step: int, width: int, data: bytes, height: int = 1) -> PointCloud2:
    msg = PointCloud2(
        header=header,
        height=height,
        width=width,
        point_step=point_step,
        row_step=point_step * width,
        is_bigendian=False,
        is_dense=False,
    )
    msg.fields = [PointField(name=n, offset=o, datatype=t, count=1) for n, o, t in fields]
    msg.data = data
    return msg


XYZ = [("x", 0, PointField.FLOAT32), ("y", 4, PointField.FLOAT32), ("z", 8, PointField.FLOAT32)]


@pytest.fixture(scope="module")
def real_cloud() -> np.ndarray:
    return read_pcd(REAL_DATA / "mosd_test5.pcd").xyz(finite=False).reshape(480, 640, 3)


def _check_target(target: PointCloud2, plane: PoseStamped) -> None:
    pts = cloud_to_xyz(target)[0]
    assert target.height == 1 and target.point_step == 12 and 200 < len(pts) < 2000
    extent = pts.max(axis=0) - pts.min(axis=0)
    assert np.all(extent < 0.3) and np.all(extent > 0.05)  # one cereal box, 14 x 18 x 14 cm
    normal = quat_to_matrix(
        np.array(
            [
                plane.pose.orientation.x,
                plane.pose.orientation.y,
                plane.pose.orientation.z,
                plane.pose.orientation.w,
            ]
        )
    )[:, 2]
    np.testing.assert_allclose(normal, [0.0, -0.74, -0.67], atol=0.05)  # up, towards the camera


def test_bad_inputs_then_good_clouds(start_node, ros_node, real_cloud):
    proc = start_node("cloud_filter")
    h = Harness(ros_node)
    assert spin_until(ros_node, lambda: h.pub.get_subscription_count() > 0, 30.0), "node not up"
    target = h.good(real_cloud)
    assert spin_until(ros_node, lambda: h.planes and h.planes[-1].header.stamp == target.header.stamp, 5.0)
    _check_target(target, h.planes[-1])

    pts = np.zeros((4, 3), np.float32).tobytes()
    bad = [
        (_raw(h.header(), XYZ, 12, 4, pts[:-1]), "DataLengthError"),
        (_raw(h.header(), XYZ, 8, 4, bytes(32)), "PointStepError"),
        (_raw(h.header(), XYZ[:2], 12, 4, pts), "MissingFieldError"),
        (_raw(h.header(), [("x", 0, 42), *XYZ[1:]], 12, 4, pts), "DatatypeError"),
        (_raw(h.header(), [("x", 0, PointField.UINT32), *XYZ[1:]], 12, 4, pts), "DatatypeError"),
    ]
    for msg, name in bad:
        status = h.send(msg, name, DiagnosticStatus.ERROR)
        assert "unreadable cloud" in status.message
    empty = [
        (_raw(h.header(), XYZ, 12, 0, b"", height=0), "zero points"),
        (cloud_from_points(h.header(), np.full((480, 640, 3), np.nan, np.float32), "openni"), "all NaN"),
        (
            cloud_from_points(
                h.header(),
                np.array([[np.inf, 0, 1], [0, -np.inf, 1], [1e30, 0, 1], [0, 0, 1e30]] * 50, np.float32),
            ),
            "inf and 1e30",
        ),
    ]
    for msg, what in empty:
        status = h.send(msg, "no target", DiagnosticStatus.WARN)
        assert "crop box" in status.message, what

    # inf and 1e30 among good points: dropped, the target is found
    noisy = real_cloud.copy()
    rng = np.random.default_rng(1)
    rows, cols = rng.integers(0, 480, 2000), rng.integers(0, 640, 2000)
    noisy[rows[:1000], cols[:1000]] = np.inf
    noisy[rows[1000:], cols[1000:]] = 1e30
    h.good(noisy)

    # a new frame_id: warned, processed, outputs in the new frame
    seen = len(h.diags)
    target = h.good(real_cloud, frame="kinect2_optical")
    assert any("frame_id changed" in d.message and d.level == DiagnosticStatus.WARN for d in h.diags[seen:])
    assert spin_until(ros_node, lambda: h.planes[-1].header.frame_id == "kinect2_optical", 5.0)

    # a stamp going backwards: warned, processed with its own stamp
    seen = len(h.diags)
    target = h.good(real_cloud, frame="kinect2_optical", sec=5)
    assert target.header.stamp.sec == 5
    assert any("backwards" in d.message and d.level == DiagnosticStatus.WARN for d in h.diags[seen:])

    # and the next good cloud is processed as the first one
    target = h.good(real_cloud)
    assert spin_until(ros_node, lambda: h.planes[-1].header.stamp == target.header.stamp, 5.0)
    _check_target(target, h.planes[-1])
    assert proc.proc.poll() is None, "the node died"
    assert proc.stop() == 0


def test_keeps_up_with_30_hz_without_backlog(start_node, ros_node, real_cloud):
    start_node("cloud_filter")
    h = Harness(ros_node)
    assert spin_until(ros_node, lambda: h.pub.get_subscription_count() > 0, 30.0), "node not up"
    h.good(real_cloud)
    messages = [cloud_from_points(h.header(), real_cloud, layout="openni") for _ in range(60)]
    start = time.monotonic()
    for i, msg in enumerate(messages):  # 2 s at 30 Hz
        while time.monotonic() < start + i / 30.0:
            spin_until(ros_node, lambda: False, timeout=0.005)
        h.pub.publish(msg)
    last = stamp_ns(messages[-1].header.stamp)
    # no backlog: within a second of the last frame, its target (or one of the last few) is out,
    # not a frame from the middle of the burst still in some queue
    assert spin_until(
        ros_node, lambda: h.targets and stamp_ns(h.targets[-1].header.stamp) >= last - 3 * 10**9, 1.5
    ), [t.header.stamp.sec for t in h.targets[-5:]]
    processed = {t.header.stamp.sec for t in h.targets} & {m.header.stamp.sec for m in messages}
    assert len(processed) >= 10  # several frames a second on a shared machine, stale ones dropped


def test_small_objects_cell_gives_the_tin_under_the_can(start_node, ros_node):
    """config/small_objects.params.yaml on the running node (the file's parameters, types
    included, as ros2 run reads them): on mosd_test35 the target is one object, the tin."""
    pcd = read_pcd(REAL_DATA / "mosd_test35.pcd")
    start_node("cloud_filter", params_file=ROOT / "config" / "small_objects.params.yaml")
    h = Harness(ros_node)
    assert spin_until(ros_node, lambda: h.pub.get_subscription_count() > 0, 30.0), "node not up"
    target = cloud_to_xyz(h.good(pcd.xyz(finite=False).reshape(480, 640, 3)))[0]
    xyz = pcd.xyz(finite=False)
    finite = np.isfinite(xyz).all(axis=1)
    objects = pcd.data.reshape(-1)["label"][finite][cKDTree(xyz[finite]).query(target)[1]] // 10
    assert np.bincount(objects).argmax() == 2 and np.mean(objects == 2) >= 0.9


def test_a_burst_loses_only_frames_older_than_the_newest_two(start_node, ros_node, real_cloud):
    """Frames sent at once (a driver's burst, or a moment the node had no core): the newest two
    wait while one is processed, so a node that keeps up on average loses none to one late frame
    (with a queue of one the second newest is lost: this fails)."""
    start_node("cloud_filter")
    h = Harness(ros_node)
    assert spin_until(ros_node, lambda: h.pub.get_subscription_count() > 0, 30.0), "node not up"
    h.good(real_cloud)
    for _ in range(3):
        burst = [cloud_from_points(h.header(), real_cloud, layout="openni") for _ in range(5)]
        stamps = [m.header.stamp.sec for m in burst]
        # serialized first: the burst then takes a few ms, well within the node's first callback
        for data in [serialize_message(m) for m in burst]:
            h.pub.publish(data)
        newest = set(stamps[-2:])
        spin_until(ros_node, lambda n=newest: {t.header.stamp.sec for t in h.targets} >= n, 5.0)
        spin_until(ros_node, lambda: False, 0.3)  # anything older still coming would come now
        processed = [t.header.stamp.sec for t in h.targets if t.header.stamp.sec in stamps]
        if stamps[-1] in processed:  # the newest is never replaced: without it, lost in transport
            break
    assert newest <= set(processed), (stamps, processed)
    assert processed == sorted(processed), (stamps, processed)  # (no backlog: the 30 Hz test)


def test_crop_in_the_base_frame_read_from_tf_static(start_node, ros_node, real_cloud):
    """crop.frame base with base_frame set: the base's pose comes from /tf_static (a chain
    through a common root, as a calibration and robot_state_publisher publish it), not from
    base_pose. Before the tree connects the cloud's frame to the base, clouds are skipped with
    a WARN; afterwards the target is the core's with the looked-up pose."""
    from tf2_msgs.msg import TFMessage

    from loadshare_ros.core.frames import frame_from_z, pose_tuple
    from loadshare_ros.core.target import CloudFilterConfig, extract_target
    from loadshare_ros.nodes.conversions import transform_from_pose
    from loadshare_ros.nodes.static_transforms import TF_STATIC_QOS

    up = np.array([0.0, -0.866, -0.5])  # the camera's pitch, as config/loadshare.yaml's plane.up
    base = np.eye(4)  # the base in the cloud frame: its z up, 0.6 m below the camera's axis
    base[:3, :3], base[:3, 3] = frame_from_z(up, x_hint=(1.0, 0.0, 0.0)), (0.0, 0.6, 1.2)
    crop = {"crop_min": (-1.5, -1.5, -0.5), "crop_max": (1.5, 1.5, 1.5)}
    start_node(
        "cloud_filter",
        "-p",
        "crop.frame:=base",
        "-p",
        "base_frame:=panda_link0",
        "-p",
        "plane.up:=[0.0, 0.0, 1.0]",
        "-p",
        f"crop.min:={list(crop['crop_min'])}",
        "-p",
        f"crop.max:={list(crop['crop_max'])}",
    )
    h = Harness(ros_node)
    assert spin_until(ros_node, lambda: h.pub.get_subscription_count() > 0, 30.0), "node not up"
    cloud = cloud_from_points(h.header(), real_cloud, layout="openni")
    status = h.send(cloud, "waiting for /tf_static", DiagnosticStatus.WARN)
    assert "'panda_link0'" in status.message and not h.targets

    world_camera = np.eye(4)
    world_camera[:3, 3] = (2.0, -1.0, 0.5)
    world_camera[:3, :3] = frame_from_z((0.3, 0.2, 1.0), x_hint=(0.0, 1.0, 0.0))
    tf = ros_node.create_publisher(TFMessage, "/tf_static", TF_STATIC_QOS)
    stamp = h.header()
    tf.publish(
        TFMessage(
            transforms=[
                transform_from_pose(
                    Header(frame_id="world", stamp=stamp.stamp), FRAME, pose_tuple(world_camera)
                ),
                transform_from_pose(
                    Header(frame_id="world", stamp=stamp.stamp),
                    "panda_link0",
                    pose_tuple(world_camera @ base),
                ),
            ]
        )
    )
    target = cloud_to_xyz(h.good(real_cloud))[0]
    expected = extract_target(
        real_cloud,
        CloudFilterConfig(crop_frame="base", base_pose=pose_tuple(base), plane_up=(0.0, 0.0, 1.0), **crop),
    ).points
    np.testing.assert_allclose(np.sort(target, axis=0), np.sort(expected, axis=0), atol=1e-6)
    _check_target(h.targets[-1], h.planes[-1])
