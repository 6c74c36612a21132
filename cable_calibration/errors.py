"""Domain exceptions of cable_calibration, one family per area.

Every message says what was expected and what came, so that it can be logged as is.
"""

from __future__ import annotations


class CalibrationError(Exception):
    """Base class of every error raised by cable_calibration."""


class GeometryError(CalibrationError, ValueError):
    """A geometry, a frame convention or a parameter vector is malformed."""


class InputError(CalibrationError, ValueError):
    """Measurements or poses handed to the engine have the wrong shape or bad values."""


class InsufficientDataError(CalibrationError):
    """Too few measurements to identify the requested parameters."""


class ConfigError(CalibrationError, ValueError):
    """A params file or a setting is missing, of the wrong type or out of range."""


class BagError(CalibrationError):
    """A bag cannot be read or written: missing, truncated, corrupt, or of the wrong type."""


class StateError(CalibrationError):
    """A saved state file is corrupt or belongs to another robot configuration."""


class ReportError(CalibrationError):
    """A calibration report cannot be made: its result file, bag or output folder is unusable,
    or the bag is not a recording of the robot the result is of."""
