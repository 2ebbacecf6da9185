# cell of the chair recording: Panda on a 0.30 m pedestal (mobile base) at world (0.10, -0.45), yaw
# 90 deg (facing the chair), 0.25 m in front of the seat's front edge, right of the human (who holds
# the seat's -x edge). From here it reaches both the right front leg's front face and the
# backrest's top: whichever of them the pre-planner ranks best in a run.
# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.
/**/arm_executor:
  ros__parameters:
    base_pose: [0.1, 0.162966, 1.302284, 0.622098, -0.622098, 0.336145, 0.336145]
