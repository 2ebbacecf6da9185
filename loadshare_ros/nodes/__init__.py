"""Thin rclpy nodes: parameters, QoS, topics, conversions and diagnostics around the core."""
