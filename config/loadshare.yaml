# loadshare_ros parameters, one section per node (ros2 run ... --ros-args --params-file).
# The values mirror the defaults of the core's config dataclasses (test/unit/test_config.py
# checks they agree); each parameter's description and range: `ros2 param describe`, docs/parameters.md.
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

/**/human_grasp_detector:
  ros__parameters:
    reference_frames: 10    # frames of the object alone, still, before it is latched
    stable_distance: 0.01   # [m] most centroid motion over those frames (a fitted line) that is still
    change_distance: 0.02   # [m] target points farther than this from the reference are new (hand)
    k_nearest: 100          # new points closest to the reference averaged into the grasp
    min_new_points: 30      # fewest new points that make a hand
    grasp_frames: 3         # consecutive hand frames before the grasp is reported (and averaged)
    grasp.on_surface: true  # move the grasp onto the object's surface (nearest reference point)
    cog.method: mirrored    # mirrored | support_box | aabb (the paper's camera-axis box)
    cog.depth_step: 0.0032  # [m] the camera's depth step at 1 m, as cluster.depth_step
    state_file: ""          # saved latched object + grasp: a respawned node resumes mid-lift

/**/arm_executor:
  ros__parameters:
    # arm base (panda_link0) in the cloud frame, x y z qx qy qz qw: on the floor in front of the
    # simulated scenes' objects (world (0.50, -0.55, 0), see core/arm.py); set it for your cell
    base_pose: [0.5, 0.4687, 1.383, 0.82059, -0.317246, 0.171421, 0.443398]
    base_frame: ""                  # e.g. panda_link0: the base's pose from /tf_static instead
    lift_height: 0.05               # [m] up the support normal
    pregrasp_distance: 0.15         # [m] back along the approach (fingers reach 0.126 m)
    pregrasp_min_distance: 0.06     # [m] shorter and longer stand-offs are tried where 0.15 fails:
    pregrasp_max_distance: 0.24     # [m] 0.12, 0.18, 0.09, 0.21, 0.06, 0.24
    ik.max_iterations: 60           # per seed
    ik.tolerance: 0.001             # [m] position error of the grasp frame
    ik.angular_tolerance: 0.0087266 # [rad] (0.5 deg)
    ik.seeds: 12                    # home first, then the nearest of a seeded random table
    ik.damping: 0.05                # Levenberg-Marquardt damping times |error|^2
    ik.random_seed: 0
    home: [0.0, -0.85, 0.0, -1.45, 0.0, 0.85, 0.785398]   # [rad] the hand raised over the base
    continuity.path_step: 0.01      # [m] IK spacing along the approach and lift
    continuity.max_joint_step: 0.25 # [rad] larger between neighbours is a flip
    check.step: 0.05                # [rad] collision-check spacing
    velocity_scale: 0.5             # fraction of the joint velocity/acceleration limits

/**/ega_preplanner:
  ros__parameters:
    gripper.max_opening: 0.36       # [m] between the opposed fingers' inner faces (Barrett BH8-282)
    gripper.finger_width: 0.025     # [m] along the face; also the least object depth behind it
    gripper.clearance: 0.015        # [m] gap between each open finger and the face's edge
    gripper.max_clearance: 0.06     # [m] where the clearance collides, it is doubled up to this
    gripper.finger_depth: 0.04      # [m] fingertips' reach behind the face
    gripper.finger_thickness: 0.02  # [m] along the closing direction
    gripper.finger_spread: 0.05     # [m] between the two fingers on one side
    gripper.palm_width: 0.09        # [m]
    gripper.palm_depth: 0.08        # [m] palm and wrist behind the contact
    face.plane_distance: 0.01       # [m] RANSAC inlier distance
    face.min_points: 50
    face.min_fill: 0.6              # fraction of a face's rectangle covered by points
    face.max_planes: 16
    face.iterations: 128            # plane hypotheses per RANSAC round
    face.mirror_hidden: true        # the hidden side mirrored: candidates on a hidden edge, hidden legs as obstacles
    face.hidden_edges: true         # edges guessed on a top's borders seen only from above (docs/method.md)
    candidate_spacing: 0.03         # [m] between candidates along a face
    approach_clearance: 0.1         # [m] sweep of the hand before the grasp pose
    support_margin: 0.005           # [m] least height of the hand above the support
    human_radius: 0.1               # [m] sphere around the human grasp kept clear

/**/cloud_filter:
  ros__parameters:
    crop.min: [-1.5, -1.5, 0.3]     # [m] crop box in crop.frame (cloud, optical: x right, y down, z ahead)
    crop.max: [1.5, 1.5, 3.0]       # [m] an object on a floor or table 1-3 m away
    crop.frame: cloud               # cloud | base: crop.* and plane.up in the arm base's frame (base_pose)
    base_pose: [0.5, 0.4687, 1.383, 0.82059, -0.317246, 0.171421, 0.443398]  # as arm_executor's
    base_frame: ""                  # as arm_executor's
    voxel_size: 0.01                # [m]
    plane.distance: 0.015           # [m] RANSAC inlier distance to the support
    plane.iterations: 200           # RANSAC hypotheses
    plane.up: [0.0, -0.866, -0.5]   # expected up in the cloud frame: a camera pitched 30 deg down
    plane.max_angle: 45.0           # [deg] support normal within this of plane.up (walls are not)
    outlier.neighbors: 10           # statistical outlier filter: neighbours (the point included)
    outlier.std_ratio: 1.0          # outlier beyond mean + ratio x std of the mean distances
    cluster.tolerance: 0.02         # [m] Euclidean clustering distance (> voxel_size)
    cluster.min_points: 50          # smallest target [voxels]
    cluster.unstack: false          # true: the largest of objects standing on each other (a can on a tin)
    cluster.depth_step: 0.0032      # [m] the camera's depth step at 1 m (Kinect v1); grows as range^2
    cluster.join_distance: 0.05     # [m] a cluster this close joins the target (a hand seen from above)
    cluster.beneath: true           # the target takes the clusters beneath it (legs under a top)

/**/bag_player:
  ros__parameters:
    bag: ""                 # rosbag2 directory or .mcap / .db3 file (required: -p bag:=...)
    rate: 1.0               # playback speed relative to the recording
    loop: false             # play again from the start at the end
    start_offset: 0.0       # [s] skip the start of the recording
    clock: false            # publish the recording's time on /clock
    clock_rate: 100.0       # [Hz] /clock messages per second of playback
    wait_subscribers: 0     # wait for this many subscribers on every cloud topic before playing
    wait_timeout: 10.0      # [s] longest wait for them
    progress: true          # progress line when stdout is a terminal
    reliable: false         # publish reliable + keep all instead of the recorded QoS (lossless)
    restamp: false          # stamp each header with the publish time, as a live driver does
