"""Files and bags, reading and writing only: the settings table and params files, the
published parameter layout, the state file, rosbag2 MCAP bags. Imports the on-line loop,
estimation, the model and :mod:`msg_adapters`; never rclpy."""
