"""Where a package's shared files are (its ``share/<package>`` folder): the one lookup for our
config, launch files and bundled bag and for the ``.msg`` files of ROS interface packages.

Searched in this order: for this package, the source tree when run from a checkout (marked by
``resource/cable_calibration``); the ament index (``ament_index_python``, which reads
``AMENT_PREFIX_PATH``: a colcon install or a sourced ROS); the pip install's
``sys.prefix/share/<package>`` (the ROS wheels put the interface packages' files there too).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import CalibrationError

PACKAGE = "cable_calibration"
_SOURCE_ROOT = Path(__file__).resolve().parents[2]  # cable_calibration/io/resources.py -> the checkout


def share_dirs(package: str = PACKAGE) -> list[Path]:
    """The folders that may hold ``package``'s shared files, in the order searched."""
    dirs = []
    if package == PACKAGE and (_SOURCE_ROOT / "resource" / PACKAGE).is_file():
        dirs.append(_SOURCE_ROOT)
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # a pip install without the ROS wheels
        pass
    else:
        try:
            dirs.append(Path(get_package_share_directory(package, print_warning=False)))
        except (PackageNotFoundError, OSError):  # not in the index, or AMENT_PREFIX_PATH unset
            pass
    dirs.append(Path(sys.prefix) / "share" / package)
    return list(dict.fromkeys(dirs))  # a colcon install into sys.prefix is found twice


def share_path(relative: str, package: str = PACKAGE) -> Path:
    """The file or folder ``relative`` (e.g. ``config/paper_robot.yaml``, ``msg/Imu.msg``)
    under ``package``'s share folder; CalibrationError naming the folders tried if absent."""
    dirs = share_dirs(package)
    for folder in dirs:
        path = folder / relative
        if path.exists():
            return path
    raise CalibrationError(f"cannot find {relative} of package {package} in {', '.join(str(d) for d in dirs)}")
