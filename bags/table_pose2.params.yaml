# cell of the table_pose2 recording: Panda on the floor at world (-0.61, -0.36, 0), yaw 75 deg
# (base x axis towards the front edge's -x end), in front of the table's -x end, away from the
# human (who holds the +x end); 0.5 m clear of the table.
# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.
/**/arm_executor:
  ros__parameters:
    base_pose: [-0.61, 0.3646, 1.542, 0.697976, -0.535576, 0.289394, 0.377145]
