# cell of the chair recording: Panda on a 0.30 m pedestal (mobile base) at world (0.55, 0.20, 0.30),
# yaw 180 deg: across the chair from the human (who holds the seat's -x edge), 0.30 m beyond its +x
# legs, the way two people carry a chair from opposite sides. From here it reaches the backrest's
# top from above (the grasp that shares the load best) at any yaw from 135 to 225 deg; it does not
# reach the legs near the floor.
# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.
/**/arm_executor:
  ros__parameters:
    base_pose: [0.55, -0.193251, 1.845984, 0.0, -0.87978, 0.475381, 0.0]
