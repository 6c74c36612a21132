"""Where the package's shared files are: the source tree when run from a checkout, else the
install's ``share/cable_calibration`` (pip: under ``sys.prefix``; colcon: on AMENT_PREFIX_PATH)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from ..errors import CalibrationError


def share_path(relative: str) -> Path:
    candidates = [Path(__file__).resolve().parents[1] / relative]
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    candidates += [Path(p) / "share" / "cable_calibration" / relative for p in prefixes]
    for path in candidates:
        if path.exists():
            return path
    raise CalibrationError(f"cannot find {relative} in the source tree or under share/cable_calibration")
