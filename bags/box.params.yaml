# cell of the box recording: Panda on the floor at world (0.50, -0.55, 0), yaw 42.3 deg, in front of
# the box on the side away from the human (who holds its -x face): the default base_pose of
# config/loadshare.yaml (core/arm.py DEFAULT_BASE_POSE).
# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.
/**/arm_executor:
  ros__parameters:
    base_pose: [0.5, 0.4687, 1.383, 0.82059, -0.317246, 0.171421, 0.443398]
