"""ROS-free core of loadshare_ros: one module per stage, pure functions on numpy arrays.

Nothing under this package imports rclpy or message types (test/unit/test_architecture.py).
"""
