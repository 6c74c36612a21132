"""The calibration report a person reviews: a page with the geometry drawn, nominal against
calibrated with the uncertainty, residuals per sensor and per pose before and after, the pose
coverage, the held-out validation and the decisions of the run.

It sits between ``io`` and ``ros``: the command line (``cable-calibration report``) and the
node's ``~/save`` both call :func:`write_report`. Imports no rclpy.
"""

from .page import write_report
from .result import CalibrationResult, read_result
from .run import RunRecord, run_of_bag, run_of_calibrator, run_of_replay

__all__ = [
    "CalibrationResult",
    "RunRecord",
    "read_result",
    "run_of_bag",
    "run_of_calibrator",
    "run_of_replay",
    "write_report",
]
