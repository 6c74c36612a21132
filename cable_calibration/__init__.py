"""cable_calibration: on-line kinematic calibration of a 6-cable parallel robot.

The numeric core (no rclpy): :mod:`geometry`, :mod:`kinematics`, :mod:`measurement`,
:mod:`identification`, :mod:`identifiability`, :mod:`observability`, :mod:`simulation`,
:mod:`recording`, :mod:`rest_poses`, :mod:`window`, :mod:`acceptance`, :mod:`calibrator`.
The edges: :mod:`bag`, :mod:`ingest`, :mod:`replay`, :mod:`node`, :mod:`cli` and friends.
"""

__version__ = "0.1.0"
