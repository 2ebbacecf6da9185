rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    loadshare_ros.ground_truth: table_pose1.ground_truth.json
    loadshare_ros.scene: table_pose1
    loadshare_ros.seed: '0'
  duration:
    nanoseconds: 966666667
  files:
  - duration:
      nanoseconds: 966666667
    message_count: 30
    path: table_pose1.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 30
  relative_file_paths:
  - table_pose1.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 30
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
  version: 9
