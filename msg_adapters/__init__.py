"""ROS messages to and from numpy, and nothing else.

Functions read message fields by name, so they take rclpy messages and the light objects
decoded from bags (:mod:`msg_adapters.cdr`) alike. A message that cannot be used raises
:class:`Rejected` with a short ``reason`` code (for counting) and a sentence (for logs).
"""

from .adapters import (
    Rejected,
    imu_tilt,
    joint_state_angles,
    joint_state_efforts,
    joint_state_lengths,
    lengths_to_joint_state,
    point_position,
    point_stamped,
    pose_position,
    pose_rotation_vector,
    pose_stamped,
    stamp_seconds,
    tilt_state_to_imu,
)

__all__ = [
    "Rejected",
    "imu_tilt",
    "joint_state_angles",
    "joint_state_efforts",
    "joint_state_lengths",
    "lengths_to_joint_state",
    "point_position",
    "point_stamped",
    "pose_position",
    "pose_rotation_vector",
    "pose_stamped",
    "stamp_seconds",
    "tilt_state_to_imu",
]
