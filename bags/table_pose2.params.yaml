# cell of the table_pose2 recording, by the population's cell rule (sim/population.py): Panda on
# the floor at world (-0.651, 0.456, 0), yaw -35.0 deg, across the object from the human
# (who holds the top's +x edge), 0.30 m beyond the footprint's farthest corner, facing it.
# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.
/**/arm_executor:
  ros__parameters:
    base_pose: [-0.65129, -0.082629, 2.224557, 0.839061, 0.264555, -0.14295, 0.453379]
