# cell of the table_pose1 recording, by the population's cell rule (sim/cell.py): Panda on
# the floor at world (0.750, -0.000, 0), yaw 180.0 deg, across the object from the human
# (who holds the top's -x edge), 0.30 m beyond the footprint's farthest corner, facing it.
# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.
/**/arm_executor:
  ros__parameters:
    base_pose: [0.75, 0.167292, 1.843099, 0.0, 0.87978, -0.475381, 0.0]
