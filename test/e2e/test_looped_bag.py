"""A looped recording over DDS: each pass's stamps jump back to the recording's start, and the
graph starts over on every pass, without a ``~/reset`` (before, the detector dropped every frame
of the second pass as older than the last)."""

from __future__ import annotations

from conftest import spin_until
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped

from loadshare_ros.nodes.common import LATCHED_QOS
from loadshare_ros.sim.make_scene_bag import record_random_scene
from loadshare_ros.sim.offline import cog_error


def test_a_looped_bag_latches_the_object_on_every_pass(start_node, ros_node, tmp_path):
    # population box 515: 54 frames, 1.8 s from the first stamp to the last, touched at frame 30
    bag, truth = record_random_scene(515, tmp_path, alone=24, hold=24, noise="mixed")
    cell = bag.with_name(bag.name + ".params.yaml")
    cogs, grasps, jumps = [], [], [0]
    ros_node.create_subscription(PointStamped, "/loadshare/object_cog", cogs.append, LATCHED_QOS)
    ros_node.create_subscription(PointStamped, "/loadshare/human_grasp", grasps.append, LATCHED_QOS)

    def on_diagnostics(msg: DiagnosticArray) -> None:  # the detector counts the jumps it saw
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name.endswith("human_grasp_detector") and "count.stamp_jumps" in values:
                jumps.append(int(values["count.stamp_jumps"]))

    ros_node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)
    start_node("cloud_filter", "--params-file", str(cell))
    start_node("human_grasp_detector", "--params-file", str(cell))
    assert spin_until(ros_node, lambda: ros_node.count_subscribers("/loadshare/target_cloud") > 0, 30)
    start_node(
        "bag_player",
        "-p",
        f"bag:={bag}",
        "-p",
        "loop:=true",
        "-p",
        "reliable:=true",
        "-p",
        "wait_subscribers:=1",
    )
    # three passes: latched and grasped on each
    assert spin_until(ros_node, lambda: len(cogs) >= 3 and len(grasps) >= 3 and max(jumps) >= 2, 60), (
        len(cogs),
        len(grasps),
        max(jumps),
    )
    # each pass latched the object alone (before the touch at frame 30), its CoG within the box
    # bound; not the same CoG on every pass: it is the latching frame's, and a frame lost at
    # start-up moves the first pass's latch a frame later and its CoG by up to ~1 cm
    first = 1_700_000_000 * 10**9
    stamps = [c.header.stamp.sec * 10**9 + c.header.stamp.nanosec - first for c in cogs[:3]]
    assert all(s < 30 / 30 * 1e9 for s in stamps), stamps
    errors = [cog_error(truth, [c.point.x, c.point.y, c.point.z]) for c in cogs[:3]]
    assert all(ok for _, ok in errors), errors
