"""How another stack (a MoveIt picker, a force controller) listens to loadshare_ros's ranking.

``/loadshare/ranking`` carries the whole ranking in one stamped message: a sensor_msgs/PointCloud2
with one point per ranked grasp, best first, and one FLOAT64 field per column (x y z qx qy qz qw
cost robot_share internal_force opening fx fy fz tx ty tz candidate_index; the README). It is
published reliable + transient local: subscribe with the same QoS and you receive the last
ranking even if you start after it was published. Only numpy and the message types are needed.

    python examples/ranked_grasps_listener.py [--once]
"""

import argparse

import numpy as np
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField

LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def rows(msg: PointCloud2) -> np.ndarray:
    """The ranking as a structured array, one row per grasp, fields by name."""
    if any(f.datatype != PointField.FLOAT64 or f.count != 1 for f in msg.fields):
        raise ValueError("every ranking field is one FLOAT64")
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": [f.name for f in msg.fields],
            "formats": [order + "f8"] * len(msg.fields),
            "offsets": [f.offset for f in msg.fields],
            "itemsize": msg.point_step,
        }
    )
    return np.frombuffer(bytes(msg.data), dtype=dtype, count=msg.width * msg.height)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--once", action="store_true", help="exit after the first ranking")
    args, ros_args = parser.parse_known_args()
    rclpy.init(args=ros_args)
    node = rclpy.create_node("ranked_grasps_listener")
    received, printed = [], 0
    node.create_subscription(PointCloud2, "/loadshare/ranking", received.append, LATCHED)
    try:
        while rclpy.ok() and not (args.once and printed):
            rclpy.spin_once(node, timeout_sec=0.1)
            while received:
                msg = received.pop(0)
                grasps = rows(msg)
                printed += 1
                if not len(grasps):
                    print("no grasp can be ranked", flush=True)
                    continue
                best = grasps[0]  # index 0 = best (ascending cost)
                print(
                    f"{len(grasps)} grasps in {msg.header.frame_id}; best at ({best['x']:.3f}, "
                    f"{best['y']:.3f}, {best['z']:.3f}), quaternion ({best['qx']:.3f}, {best['qy']:.3f}, "
                    f"{best['qz']:.3f}, {best['qw']:.3f}), cost {best['cost']:.3f}, robot share "
                    f"{best['robot_share']:.2f}",
                    flush=True,
                )
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
