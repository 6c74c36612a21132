"""Start the calibration node with the paper robot's params file (or another one).

ros2 launch cable_calibration calibration.launch.py
ros2 launch cable_calibration calibration.launch.py params_file:=/path/to/robot.yaml
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory("cable_calibration"), "config", "paper_robot.yaml")
    params_file = LaunchConfiguration("params_file")
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "params_file", default_value=default_params, description="ROS params file of the robot"
            ),
            Node(
                package="cable_calibration",
                executable="calibration_node",
                name="cable_calibration",
                parameters=[params_file],
                output="screen",
                emulate_tty=True,
            ),
        ]
    )
