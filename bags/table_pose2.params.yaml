# cell of the table_pose2 recording, by the population's cell rule (sim/cell.py) but 0.40 m
# beyond the footprint's farthest corner instead of 0.30: Panda on the floor at world
# (-0.733, 0.513, 0), yaw -35.0 deg, across the table from the human (who holds the top's +x edge),
# facing it. From 0.30 m the best grasps (the near edge, hidden from the camera) need pre-grasp
# lines that fold the arm onto its own base; the selected grasp cost 1.14x the best.
# base_pose: panda_link0 in camera_depth_optical_frame, x y z [m] qx qy qz qw.
/**/arm_executor:
  ros__parameters:
    base_pose: [-0.733206, -0.114062, 2.272535, 0.839061, 0.264555, -0.14295, 0.453379]
