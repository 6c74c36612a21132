"""Files and bags: the settings table and params files, the published parameter layout, the
state file, rosbag2 MCAP bags, the message router and offline replay. Imports the on-line
loop, estimation, the model and :mod:`msg_adapters`; never rclpy at import time."""
