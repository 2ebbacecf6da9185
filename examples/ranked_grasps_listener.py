"""How another stack (a MoveIt picker, a force controller) listens to loadshare_ros's ranking.

The ranking is published reliable + transient local: subscribe with the same QoS and you receive
the last ranking even if you start after it was published.

    python examples/ranked_grasps_listener.py [--once]
"""

import argparse

import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--once", action="store_true", help="exit after the first ranking")
    args, ros_args = parser.parse_known_args()
    rclpy.init(args=ros_args)
    node = rclpy.create_node("ranked_grasps_listener")
    latest = {}

    def on_costs(msg: Float64MultiArray) -> None:
        latest["costs"] = list(msg.data)

    def on_grasps(msg: PoseArray) -> None:
        latest["grasps"] = msg

    node.create_subscription(Float64MultiArray, "/loadshare/ranked_costs", on_costs, LATCHED)
    node.create_subscription(PoseArray, "/loadshare/ranked_grasps", on_grasps, LATCHED)
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
            grasps, costs = latest.get("grasps"), latest.get("costs")
            if grasps is None or costs is None or len(costs) != len(grasps.poses):
                continue  # the two topics arrive separately: wait for a matching pair
            if grasps.poses:
                best = grasps.poses[0]  # index 0 = best (ascending cost)
                p, q = best.position, best.orientation
                print(f"{len(grasps.poses)} grasps in {grasps.header.frame_id}; best at "
                      f"({p.x:.3f}, {p.y:.3f}, {p.z:.3f}), quaternion ({q.x:.3f}, {q.y:.3f}, "
                      f"{q.z:.3f}, {q.w:.3f}), cost {costs[0]:.3f}", flush=True)
            else:
                print("no grasp can be ranked", flush=True)
            latest.clear()
            if args.once:
                break
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
