"""Kinect v1 scene simulator (importable without rclpy): camera model, scenes, ground truth."""

from loadshare_ros.sim.camera import DepthFrame, KinectModel, render
from loadshare_ros.sim.scenes import SCENES, FrameLayout, Part, Scene, make_scene

__all__ = ["SCENES", "DepthFrame", "FrameLayout", "KinectModel", "Part", "Scene", "make_scene", "render"]
