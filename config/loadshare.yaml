# loadshare_ros parameters, one section per node (ros2 run ... --ros-args --params-file).
# The values mirror the defaults of the core's config dataclasses (test/unit/test_config.py
# checks they agree); each parameter's description and range: `ros2 param describe`, README.
# "/**/" matches the node in any namespace (default /loadshare).

/**/qp_postplanner:
  ros__parameters:
    epsilon: 1.0            # desired effort ratio robot/human; 1 = equal shares
    omega_human: 5.0        # torque-vs-force weight of the human hand [1/m]
    omega_robot: 5.0        # torque-vs-force weight of the robot hand [1/m]
    mass: 1.0               # [kg]; the ranking does not depend on it without limits
    task: lift              # lift | custom
    task_wrenches: [0.0, 0.0, 9.81, 0.0, 0.0, 0.0]   # custom: 6-vectors, object frame
    human_clearance: 0.1    # [m] candidates closer to the human grasp are dropped
    robot.max_force: 0.0    # [N], 0 = unlimited
    robot.max_torque: 0.0   # [N m], 0 = unlimited
    human.max_force: 0.0    # [N], 0 = unlimited
    cog_sigma: 0.0          # [m] CoG uncertainty; > 0 ranks by expected cost
    solver: closed_form     # closed_form | osqp
