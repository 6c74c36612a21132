rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 396726320896
  starting_time:
    nanoseconds_since_epoch: 1700000000008119808
  message_count: 59360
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
    message_count: 19686
  - topic_metadata:
      name: /inclinometer_1/imu
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: *id002
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 19837
  - topic_metadata:
      name: /inclinometer_2/imu
      type: sensor_msgs/msg/Imu
      serialization_format: cdr
      offered_qos_profiles: *id002
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
    message_count: 19837
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - eight_cable_robot_0.mcap
  files:
  - path: eight_cable_robot_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000008119808
    duration:
      nanoseconds: 396726320896
    message_count: 59360
  custom_data: {}
  ros_distro: jazzy
