# cell of the chair recording: Panda on a 0.30 m pedestal (mobile base) at world (0.10, -0.45, 0.30),
# yaw 90 deg (facing the chair), 0.25 m in front of the seat's front edge, right of the human (who
# holds the seat's -x edge). From here it reaches the right front leg's front face and the
# backrest's -x side near its top (the best grasps it can take in most runs), not the backrest's
# top face from above.
# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.
/**/arm_executor:
  ros__parameters:
    base_pose: [0.1, 0.162966, 1.302284, 0.622098, -0.622098, 0.336145, 0.336145]
