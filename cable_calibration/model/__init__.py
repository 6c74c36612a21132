"""The robot model: geometry and frame convention, kinematics, the inclinometer model, the
robot's physics and the paper's reference robot. Imports nothing of ours but
:mod:`cable_calibration.errors`; numpy and scipy only."""
