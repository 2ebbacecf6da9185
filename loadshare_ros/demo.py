"""The post-planner demo: start qp_postplanner in its own process (as ``ros2 run`` would),
publish the bundled example scene (config/example_scene.yaml) on its input topics, and print the
ranking it publishes. Exits 0 when the ranking arrived, 1 on timeout.

    python -m loadshare_ros.demo [--scene FILE] [--timeout 30] [-- ROS ARGS for the node]
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
import yaml
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, WrenchStamped
from std_msgs.msg import Float64MultiArray

from loadshare_ros.node_table import share_dir
from loadshare_ros.nodes.common import LATCHED_QOS
from loadshare_ros.nodes.conversions import pose_array_from_arrays, pose_from_arrays
from loadshare_ros.processes import child_env, stop_stuck

SHARE = share_dir() / "config"


def publish_scene(node, scene: dict) -> list:
    """Publish the four inputs of qp_postplanner from a scene dict; returns the publishers."""
    header = PoseStamped().header
    header.frame_id = scene["frame_id"]
    header.stamp = node.get_clock().now().to_msg()
    pubs = {
        t: node.create_publisher(m, f"/loadshare/{t}", LATCHED_QOS)
        for t, m in (
            ("support_plane", PoseStamped),
            ("object_cog", PointStamped),
            ("human_grasp", PointStamped),
            ("grasp_candidates", PoseArray),
        )
    }
    while pubs["grasp_candidates"].get_subscription_count() == 0:
        rclpy.spin_once(node, timeout_sec=0.1)
    plane = scene["support_plane"]
    pubs["support_plane"].publish(
        PoseStamped(header=header, pose=pose_from_arrays(plane["position"], plane["orientation"]))
    )
    for topic in ("object_cog", "human_grasp"):
        msg = PointStamped(header=header)
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in scene[topic])
        pubs[topic].publish(msg)
    cands = scene["grasp_candidates"]
    pubs["grasp_candidates"].publish(
        pose_array_from_arrays(
            header, np.array([c["position"] for c in cands]), np.array([c["orientation"] for c in cands])
        )
    )
    return list(pubs.values())


def print_ranking(details: Float64MultiArray, robot: WrenchStamped, scene: dict) -> None:
    rows = np.array(details.data).reshape(-1, 4)
    cands = scene["grasp_candidates"]
    print(f"{len(rows)} of {len(cands)} candidates ranked (index 0 = best):")
    print(" rank  cand        position [m]           cost   robot share  squeeze [N]")
    for r, (cost, share, squeeze, idx) in enumerate(rows):
        p = cands[int(idx)]["position"]
        squeeze += 0.0  # no "-0.000"
        print(
            f" {r:4d}  {int(idx):4d}  ({p[0]:6.3f}, {p[1]:6.3f}, {p[2]:6.3f})  {cost:8.3f}  "
            f"{share:10.1%}  {squeeze:10.3f}"
        )
    f = robot.wrench.force
    print(
        f"robot wrench at the best grasp ({robot.header.frame_id}): force ({f.x:.3f}, {f.y:.3f}, {f.z:.3f}) N"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", type=Path, default=SHARE / "example_scene.yaml")
    parser.add_argument("--timeout", type=float, default=30.0)
    parser.add_argument("ros_args", nargs="*", help="extra --ros-args for the node (after --)")
    args = parser.parse_args(argv)
    scene = yaml.safe_load(args.scene.read_text())
    print(scene["description"])

    node_proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "loadshare_ros.nodes.qp_postplanner",
            "--ros-args",
            "--params-file",
            str(SHARE / "loadshare.yaml"),
            *args.ros_args,
        ],
        env=child_env(),
    )
    rclpy.init()
    node = rclpy.create_node("loadshare_demo")
    got: dict[str, object] = {}
    node.create_subscription(
        Float64MultiArray, "/loadshare/ranked_details", lambda m: got.__setitem__("details", m), LATCHED_QOS
    )
    node.create_subscription(
        WrenchStamped, "/loadshare/robot_wrench", lambda m: got.__setitem__("robot", m), LATCHED_QOS
    )
    try:
        publish_scene(node, scene)
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline and not ("details" in got and "robot" in got):
            rclpy.spin_once(node, timeout_sec=0.1)
        if "details" not in got or "robot" not in got:
            print(f"no ranking within {args.timeout} s", file=sys.stderr)
            return 1
        print_ranking(got["details"], got["robot"], scene)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        node_proc.send_signal(signal.SIGINT)
        stop_stuck(node_proc, 10.0)


if __name__ == "__main__":
    sys.exit(main())
