"""The ROS 2 edge: the calibration node, the bag player, the client of the node's services
and the live demo. The only room that imports rclpy."""
