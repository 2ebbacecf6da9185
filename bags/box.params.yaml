# cell of the box recording, by the population's cell rule (sim/cell.py): Panda on
# the floor at world (0.470, 0.171, 0), yaw -160.0 deg, across the object from the human
# (who holds the -x face's top edge), 0.30 m beyond the footprint's farthest corner, facing it.
# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.
/**/arm_executor:
  ros__parameters:
    base_pose: [0.469846, 0.073574, 1.986142, 0.152772, 0.866414, -0.468159, 0.082549]
