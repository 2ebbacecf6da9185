"""human_grasp_detector as a real node in its own process, over real DDS on loopback."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import spin_until
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from loadshare_ros.core.frames import frame_from_z, matrix_to_quat
from loadshare_ros.nodes.common import LATCHED_QOS, SENSOR_QOS
from loadshare_ros.nodes.conversions import cloud_from_points, cloud_to_xyz, pose_from_arrays

FRAME = "camera_depth_optical_frame"
NORMAL = np.array([0.0, -0.8, -0.6])  # up, in the optical frame of a camera looking down
AXES = frame_from_z(NORMAL, x_hint=np.array([1.0, 0.0, 0.0]))
FOOT = np.array([0.0, 0.3, 2.0])
SIZE = np.array([0.40, 0.30, 0.20])


def box_cloud(rng: np.random.Generator, hand: bool = False) -> np.ndarray:
    """Top and front faces of a box on the plane (noisy), plus a hand-sized blob at its edge."""
    u = rng.uniform(-0.5, 0.5, size=(3000, 2))
    top = np.column_stack([u[:, 0] * SIZE[0], u[:, 1] * SIZE[1], np.full(3000, SIZE[2])])
    front = np.column_stack([u[:, 0] * SIZE[0], np.full(3000, -SIZE[1] / 2), (u[:, 1] + 0.5) * SIZE[2]])
    local = np.concatenate([top, front])
    if hand:
        # Palm over the -x top edge, 3-10 cm out of the box.
        blob = rng.uniform([-0.30, -0.05, 0.17], [-0.23, 0.05, 0.23], size=(400, 3))
        local = np.concatenate([local, blob])
    points = FOOT + local @ AXES.T
    return (points + rng.normal(scale=0.002, size=points.shape)).astype(np.float32)


class Harness:
    def __init__(self, node):
        self.node = node
        self.cloud_pub = node.create_publisher(PointCloud2, "/loadshare/target_cloud", SENSOR_QOS)
        self.plane_pub = node.create_publisher(PoseStamped, "/loadshare/support_plane", LATCHED_QOS)
        self.received = {"object_cloud": [], "object_cog": [], "human_grasp": []}
        for topic, msg_type in (
            ("object_cloud", PointCloud2),
            ("object_cog", PointStamped),
            ("human_grasp", PointStamped),
        ):
            node.create_subscription(
                msg_type, f"/loadshare/{topic}", lambda m, t=topic: self.received[t].append(m), LATCHED_QOS
            )
        self.diagnostics = []
        node.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: self.diagnostics.extend(s for s in m.status if "human_grasp_detector" in s.name),
            50,
        )
        self.reset = node.create_client(Trigger, "/loadshare/human_grasp_detector/reset")
        self.stamp = 0
        assert spin_until(
            node,
            lambda: (
                self.cloud_pub.get_subscription_count() > 0
                and self.plane_pub.get_subscription_count() > 0
                and node.count_publishers("/diagnostics") > 0
            ),
        ), "node not discovered"
        plane = PoseStamped(header=Header(frame_id=FRAME))
        plane.pose = pose_from_arrays(FOOT, matrix_to_quat(AXES))
        self.plane_pub.publish(plane)

    def header(self, frame_id: str = FRAME, step: int = 1) -> Header:
        self.stamp += step
        h = Header(frame_id=frame_id)
        h.stamp.sec, h.stamp.nanosec = 100 + self.stamp // 30, (self.stamp % 30) * 33_000_000
        return h

    def expect(self, level: bytes, text: str):
        """A predicate: a status of ``level`` containing ``text`` arrived after this call."""
        n = len(self.diagnostics)
        return lambda: any(s.level == level and text in s.message for s in self.diagnostics[n:])

    def clouds(self) -> int:
        """How many clouds the detector has counted, by its latest diagnostic."""
        for status in reversed(self.diagnostics):
            for kv in status.values:
                if kv.key == "count.clouds":
                    return int(kv.value)
        return 0

    def send(self, msg: PointCloud2, wait_for=None, what: str = "") -> None:
        """Publish one cloud and spin until the detector counted it (or ``wait_for()``); best
        effort may lose a message right after discovery, so it is sent again after a while."""
        n = self.clouds()
        arrived = wait_for or (lambda: self.clouds() > n)
        for _ in range(5):
            self.cloud_pub.publish(msg)
            if spin_until(self.node, arrived, timeout=2.0):
                return
        raise AssertionError(f"no diagnostic after {what or 'a cloud'}")


@pytest.fixture
def harness(start_node, ros_node):
    proc = start_node("human_grasp_detector")
    h = Harness(ros_node)
    yield h
    assert proc.stop() == 0, proc.output


def latch(h: Harness, rng) -> None:
    """Ten clouds of the box alone, and the object_cog and object_cloud they latch.

    A node just started may match the target cloud before the latched support_plane, and
    clouds it takes without the plane latch nothing: the box is sent until the node reports
    it waiting with a plane (an OK "waiting", not the WARN "waiting for support_plane")."""
    cogs, clouds = len(h.received["object_cog"]), len(h.received["object_cloud"])
    n = len(h.diagnostics)

    def planed() -> bool:
        return any(s.level == DiagnosticStatus.OK and s.message == "waiting" for s in h.diagnostics[n:])

    h.send(cloud_from_points(h.header(), box_cloud(rng)), wait_for=planed, what="a cloud with the plane in")
    for _ in range(10):  # reference_frames in config/loadshare.yaml
        h.send(cloud_from_points(h.header(), box_cloud(rng)))
    assert spin_until(
        h.node, lambda: len(h.received["object_cog"]) > cogs and len(h.received["object_cloud"]) > clouds
    ), "not latched"


def test_latches_cog_then_reports_grasp(harness):
    h, rng = harness, np.random.default_rng(0)
    latch(h, rng)
    cog = h.received["object_cog"][-1]
    assert cog.header.frame_id == FRAME and cog.header.stamp.sec >= 100
    truth = FOOT + AXES @ (SIZE * [0, 0, 0.5])
    estimate = np.array([cog.point.x, cog.point.y, cog.point.z])
    d = estimate - truth
    assert np.linalg.norm(d - np.dot(d, NORMAL) * NORMAL) < 0.02
    assert len(cloud_to_xyz(h.received["object_cloud"][-1]).reshape(-1, 3)) > 1000
    assert not h.received["human_grasp"]
    for _ in range(3):  # grasp_frames
        h.send(cloud_from_points(h.header(), box_cloud(rng, hand=True)))
    assert spin_until(h.node, lambda: h.received["human_grasp"])
    g = h.received["human_grasp"][-1]
    grasp = AXES.T @ (np.array([g.point.x, g.point.y, g.point.z]) - FOOT)  # box frame
    assert -0.21 < grasp[0] < -0.17 and abs(grasp[1]) < 0.06 and 0.17 < grasp[2] < 0.23
    assert g.header.frame_id == FRAME
    # The CoG stays latched: no new object_cog while the hand is there.
    assert len(h.received["object_cog"]) == 1
    # Reset forgets: the next still frames latch again.
    assert h.reset.wait_for_service(timeout_sec=5.0)
    future = h.reset.call_async(Trigger.Request())
    assert spin_until(h.node, future.done) and future.result().success
    latch(h, rng)
    assert len(h.received["object_cog"]) == 2


def bad_clouds(h: Harness) -> list[tuple[str, PointCloud2]]:
    good = cloud_from_points(h.header(step=0), box_cloud(np.random.default_rng(1)))
    fields = [
        PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, n in enumerate("xyz")
    ]

    def cloud(data: bytes, width: int, point_step: int = 12, fields=fields) -> PointCloud2:
        return PointCloud2(
            header=h.header(step=0),
            height=1,
            width=width,
            fields=fields,
            point_step=point_step,
            row_step=point_step * width,
            data=data,
            is_dense=False,
        )

    nan = np.full((50, 3), np.nan, np.float32)
    return [
        ("data length", cloud(bytes(good.data)[:-5], good.width)),
        ("point_step too small", cloud(bytes(good.data), good.width * 12 // 8, point_step=8)),
        ("missing z", cloud(bytes(good.data), good.width, fields=fields[:2])),
        (
            "unsupported datatype",
            cloud(
                bytes(good.data),
                good.width,
                fields=[
                    PointField(name=n, offset=4 * i, datatype=7 if n != "z" else 99, count=1)
                    for i, n in enumerate("xyz")
                ],
            ),
        ),
        ("zero points", cloud(b"", 0)),
        ("all NaN", cloud_from_points(h.header(step=0), nan)),
        ("Inf", cloud_from_points(h.header(step=0), np.full((50, 3), np.inf, np.float32))),
        ("1e30", cloud_from_points(h.header(step=0), np.full((50, 3), 1e30, np.float32))),
    ]


def test_survives_bad_input_and_processes_the_next_good_cloud(harness):
    h, rng = harness, np.random.default_rng(2)
    for label, msg in bad_clouds(h):
        h.send(msg, wait_for=h.expect(DiagnosticStatus.ERROR, "target_cloud rejected"), what=label)
    # A support plane with a zero quaternion is refused; the node keeps the good one.
    bad_plane = PoseStamped(header=Header(frame_id=FRAME))
    bad_plane.pose = pose_from_arrays(FOOT, np.zeros(4))
    arrived = h.expect(DiagnosticStatus.ERROR, "support_plane ignored")
    h.plane_pub.publish(bad_plane)
    assert spin_until(h.node, arrived, timeout=10.0)
    latch(h, rng)  # good clouds are processed normally
    # A changing frame_id warns and forgets the reference (it was in the other frame).
    h.send(
        cloud_from_points(h.header(frame_id="other_frame"), box_cloud(rng)),
        wait_for=h.expect(DiagnosticStatus.WARN, "frame_id changed"),
    )
    # A stamp going backwards warns and drops the frame.
    h.send(
        cloud_from_points(h.header(frame_id="other_frame", step=-5), box_cloud(rng)),
        wait_for=h.expect(DiagnosticStatus.WARN, "backwards"),
    )
    assert all(m.header.frame_id == FRAME for m in h.received["object_cog"])


def test_a_stamp_jumping_back_starts_over_without_a_reset(harness):
    """A looped bag: the stamps jump back to the recording's start. The detector forgets the
    object and latches it again (before, it dropped every frame of the second pass)."""
    h, rng = harness, np.random.default_rng(3)
    for _ in range(10):
        h.send(cloud_from_points(h.header(step=15), box_cloud(rng)))  # half a second apart
    assert spin_until(h.node, lambda: h.received["object_cog"])
    for _ in range(3):
        h.send(cloud_from_points(h.header(step=15), box_cloud(rng, hand=True)))
    assert spin_until(h.node, lambda: h.received["human_grasp"])
    h.stamp = 0  # 6.5 s back
    jumped = h.expect(DiagnosticStatus.WARN, "jumped back")
    h.send(cloud_from_points(h.header(step=15), box_cloud(rng)), jumped, "the jump")
    for _ in range(9):
        h.send(cloud_from_points(h.header(step=15), box_cloud(rng)))
    assert spin_until(h.node, lambda: len(h.received["object_cog"]) == 2)
    assert len(h.received["human_grasp"]) == 1
    # a frame a little older than the last (reordered, not a new recording) is still dropped
    h.stamp -= 20
    h.send(cloud_from_points(h.header(), box_cloud(rng)), h.expect(DiagnosticStatus.WARN, "frame dropped"))


def test_a_killed_node_resumes_mid_lift_from_its_state_file(start_node, ros_node, tmp_path):
    """kill -9 while the human holds the object: the respawned node reads state_file, and on
    its first cloud republishes the saved object and grasp with their original headers instead
    of latching the held object as a new reference. A clean stop deletes the file; a file that
    was not kept alive, or whose object is not in view, is not resumed."""
    import os
    import signal
    import time

    def endpoints() -> set[bytes]:
        infos = (
            *ros_node.get_subscriptions_info_by_topic("/loadshare/target_cloud"),
            *ros_node.get_publishers_info_by_topic("/diagnostics"),
        )
        return {bytes(e.endpoint_gid) for e in infos}

    def restart() -> object:
        """Start the node again, and wait until its own cloud subscription and diagnostics
        publisher are discovered: the killed node's stay discovered for a while, and a warning
        the node gives once is lost before that."""
        before = endpoints()
        proc = start_node("human_grasp_detector", *arg)
        assert spin_until(ros_node, lambda: len(endpoints() - before) >= 2, 60)
        return proc

    def kill(proc) -> None:
        os.kill(proc.proc.pid, signal.SIGKILL)
        proc.proc.wait(10)
        # the next node counts its clouds from 0: the dead node's last diagnostics, still in
        # this node's queue, are taken first; one taken after the clear would make send()
        # count a cloud the new node never got
        spin_until(ros_node, lambda: False, 0.5)
        h.diagnostics.clear()

    state = tmp_path / "detector.npz"
    arg = ("-p", f"state_file:={state}")
    proc = start_node("human_grasp_detector", *arg)
    h, rng = Harness(ros_node), np.random.default_rng(4)
    latch(h, rng)
    for _ in range(3):
        h.send(cloud_from_points(h.header(), box_cloud(rng, hand=True)))
    assert spin_until(h.node, lambda: h.received["human_grasp"]) and state.exists()
    cog, grasp = h.received["object_cog"][-1], h.received["human_grasp"][-1]
    kill(proc)
    for topic in h.received.values():
        topic.clear()

    proc = restart()
    h.send(
        cloud_from_points(h.header(), box_cloud(rng, hand=True)),
        wait_for=h.expect(DiagnosticStatus.OK, "resumed the latched object"),
    )
    assert spin_until(ros_node, lambda: h.received["object_cog"] and h.received["human_grasp"], 10)
    assert h.received["object_cog"][-1] == cog and h.received["human_grasp"][-1] == grasp
    for _ in range(3):  # the hand's frames go on updating the grasp, nothing is latched anew
        h.send(cloud_from_points(h.header(), box_cloud(rng, hand=True)))
    assert len(h.received["object_cog"]) == 1

    assert proc.stop() == 0 and not state.exists()  # a clean stop ends the lift
    h.diagnostics.clear()

    # a crash long ago: the file was not kept alive, it is not resumed
    proc = start_node("human_grasp_detector", *arg)
    assert spin_until(ros_node, lambda: h.cloud_pub.get_subscription_count() > 0, 30)
    latch(h, rng)
    kill(proc)
    old = time.time() - 120
    os.utime(state, (old, old))
    proc = start_node("human_grasp_detector", *arg)
    # (the killed node's endpoints stay discovered for a while: wait for the file itself)
    assert spin_until(ros_node, lambda: not state.exists(), 30)

    # another object in view: not resumed either
    latch(h, rng)
    kill(proc)
    restart()
    elsewhere = cloud_from_points(h.header(), box_cloud(rng) + np.float32(0.5))
    h.send(elsewhere, wait_for=h.expect(DiagnosticStatus.WARN, "state_file not resumed"))
