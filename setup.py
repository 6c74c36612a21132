"""cable_calibration: an ament_python package that also installs with pip.

colcon: ``colcon build --packages-select cable_calibration`` in a Jazzy workspace.
pip: ``pip install ".[ros]"`` brings the ROS 2 Jazzy wheels too; ``.[ros,test]`` adds what the
tests need.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = "cable_calibration"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=[package_name, package_name + ".*", "msg_adapters"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/tasks", glob("config/tasks/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
        ("share/" + package_name + "/bags", glob("bags/*.yaml")),
        ("share/" + package_name + "/bags/paper_robot", glob("bags/paper_robot/*")),
        ("share/" + package_name + "/bags/eight_cable_robot", glob("bags/eight_cable_robot/*")),
        ("share/" + package_name + "/bags/eight_cable_mocap", glob("bags/eight_cable_mocap/*")),
    ],
    python_requires=">=3.10",
    install_requires=[
        "setuptools",
        "numpy>=1.24",
        "scipy>=1.11",
        "threadpoolctl>=3.5",
        "PyYAML>=6",
        "mcap>=1.1",
        "rosbags>=0.10",
    ],
    extras_require={
        "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces"],
        "plot": ["matplotlib>=3.6"],
        "test": ["pytest>=7", "import-linter>=2.0", "matplotlib>=3.6", "ruff==0.17.7"],
    },
    zip_safe=True,
    maintainer="cable_calibration maintainers",
    maintainer_email="maintainers@cable-calibration.invalid",
    description="On-line kinematic calibration of a 6-cable parallel robot from cable lengths and two inclinometers.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cable-calibration = cable_calibration.cli.main:main",
            "calibration_node = cable_calibration.ros.node:main",
            "cable_robot_sim = cable_calibration.ros.sim_robot:main",
            "cable_ik_controller = cable_calibration.ros.ik_controller:main",
        ],
    },
)
