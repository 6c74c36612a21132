"""The closed loop: the simulated robot, the calibration node and the reference controller
(docs/closed_loop.md), for machines with ros2 launch. Without it:
cable-calibration closed-loop (which also prints the platform's true error at the targets).

ros2 launch cable_calibration closed_loop.launch.py
ros2 launch cable_calibration closed_loop.launch.py robot:=eight_cable_robot rate:=5.0
ros2 launch cable_calibration closed_loop.launch.py params_file:=ROBOT.yaml truth_file:=TRUTH.yaml task_file:=TASK.yaml
"""

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory("cable_calibration")
    robot = LaunchConfiguration("robot")
    params_file = LaunchConfiguration("params_file")
    truth_file = LaunchConfiguration("truth_file")
    task_file = LaunchConfiguration("task_file")
    rate = LaunchConfiguration("rate")

    def bundled(folder, suffix):  # a file of the bundled robot named by the robot argument
        return PathJoinSubstitution([share, folder, [robot, suffix]])

    return LaunchDescription(
        [
            DeclareLaunchArgument("robot", default_value="paper_robot", description="paper_robot or eight_cable_robot"),
            DeclareLaunchArgument(
                "params_file", default_value=bundled("config", ".yaml"), description="robot params file"
            ),
            DeclareLaunchArgument(
                "truth_file", default_value=bundled("bags", "_truth.yaml"), description="true geometry"
            ),
            DeclareLaunchArgument("task_file", default_value=bundled("config/tasks", ".yaml"), description="the task"),
            DeclareLaunchArgument("rate", default_value="1.0", description="simulated time, times real time"),
            Node(
                package="cable_calibration",
                executable="cable_robot_sim",
                name="cable_robot_sim",
                parameters=[{"robot_params_file": params_file, "truth_file": truth_file, "rate": rate}],
                output="screen",
            ),
            Node(
                package="cable_calibration",
                executable="calibration_node",
                name="cable_calibration",
                parameters=[params_file, {"use_sim_time": True}],
                output="screen",
            ),
            Node(
                package="cable_calibration",
                executable="cable_ik_controller",
                name="cable_ik_controller",
                parameters=[{"use_sim_time": True, "task_file": task_file}],
                output="screen",
            ),
        ]
    )
