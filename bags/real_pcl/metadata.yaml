rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    loadshare_ros.pcd_sources: '[{"file": "frame_20121214T142256.332395.pcd", "stamp_ns":
      1700000000000000000, "fields": ["x", "y", "z", "rgba"], "height": 480, "width":
      640, "viewpoint": [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0], "intrinsics": {"fx":
      525.0, "fy": 525.0, "cx": 320.0, "cy": 240.0, "rms": 0.0, "points": 271328}},
      {"file": "milk_cartoon_all_small_clorox.pcd", "stamp_ns": 1700000000033333333,
      "fields": ["x", "y", "z", "rgba"], "height": 480, "width": 640, "viewpoint":
      [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], "intrinsics": {"fx": 525.0, "fy": 525.0,
      "cx": 319.5, "cy": 239.5, "rms": 0.0, "points": 241407}}, {"file": "mosd_test35.pcd",
      "stamp_ns": 1700000000066666667, "fields": ["label", "x", "y", "z", "rgba"],
      "height": 480, "width": 640, "viewpoint": [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
      "intrinsics": {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5, "rms": 0.0,
      "points": 173116}}, {"file": "mosd_test5.pcd", "stamp_ns": 1700000000100000000,
      "fields": ["label", "x", "y", "z", "rgba"], "height": 480, "width": 640, "viewpoint":
      [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], "intrinsics": {"fx": 525.0, "fy": 525.0,
      "cx": 319.5, "cy": 239.5, "rms": 0.0, "points": 196454}}, {"file": "office1.pcd",
      "stamp_ns": 1700000000133333333, "fields": ["x", "y", "z", "rgb"], "height":
      480, "width": 640, "viewpoint": [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0], "intrinsics":
      {"fx": 525.0, "fy": 525.0, "cx": 320.0, "cy": 240.0, "rms": 0.0, "points": 254456}},
      {"file": "table_scene_mug_stereo_textured.pcd", "stamp_ns": 1700000000166666667,
      "fields": ["x", "y", "z", "rgba"], "height": 480, "width": 640, "viewpoint":
      [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0], "intrinsics": {"fx": 964.3587, "fy": 964.3586,
      "cx": 319.8071, "cy": 223.3641, "rms": 0.0026, "points": 209280}}]'
  duration:
    nanoseconds: 166666667
  files:
  - duration:
      nanoseconds: 166666667
    message_count: 12
    path: real_pcl.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 12
  relative_file_paths:
  - real_pcl.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 6
    topic_metadata:
      name: /camera/depth/points
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/PointCloud2
      type_description_hash: 
        RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5
  - message_count: 6
    topic_metadata:
      name: /camera/depth/camera_info
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/CameraInfo
      type_description_hash: 
        RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275
  version: 9
