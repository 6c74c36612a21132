rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 206323430144
  starting_time:
    nanoseconds_since_epoch: 1700000000000626432
  message_count: 20634
  topics_with_message_count:
  - topic_metadata:
      name: /joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: &id002
      - history: keep_last
        depth: 10
        reliability: reliable
        durability: volatile
        deadline: &id001
          sec: 9223372036
          nsec: 854775807
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 10317
  - topic_metadata:
      name: /mocap/pose
      type: geometry_msgs/msg/PoseStamped
      serialization_format: cdr
      offered_qos_profiles: *id002
      type_description_hash: RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
    message_count: 10317
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - eight_cable_mocap_0.mcap
  files:
  - path: eight_cable_mocap_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000626432
    duration:
      nanoseconds: 206323430144
    message_count: 20634
  custom_data: {}
  ros_distro: jazzy
