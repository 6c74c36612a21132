import os
import sys
from pathlib import Path

import pytest

from cable_calibration.errors import CalibrationError
from cable_calibration.io import resources
from cable_calibration.io.resources import share_dirs, share_path

ROOT = Path(__file__).resolve().parents[1]


def _colcon_prefix(prefix: Path, package: str, relative: str) -> Path:
    """A colcon-style install prefix holding ``package`` (ament index marker and one file)."""
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    (index / package).write_text("")
    path = prefix / "share" / package / relative
    path.parent.mkdir(parents=True)
    path.write_text("x: 1\n")
    return path


def test_checkout_files_come_from_the_source_tree():
    assert share_path("config/paper_robot.yaml") == ROOT / "config" / "paper_robot.yaml"
    assert share_path("bags/paper_robot") == ROOT / "bags" / "paper_robot"


def test_colcon_install_found_through_the_ament_index(tmp_path, monkeypatch):
    pytest.importorskip("ament_index_python")
    installed = _colcon_prefix(tmp_path / "install", "cable_calibration", "config/paper_robot.yaml")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    monkeypatch.setattr(resources, "_SOURCE_ROOT", tmp_path / "not_a_checkout")
    assert share_path("config/paper_robot.yaml") == installed
    other = _colcon_prefix(tmp_path / "ws", "demo_msgs", "msg/Thing.msg")
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join([str(tmp_path / "ws"), str(tmp_path / "install")]))
    assert share_path("msg/Thing.msg", "demo_msgs") == other


def test_pip_install_share_folder_without_ament_prefix_path(monkeypatch):
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    assert share_dirs("sensor_msgs") == [Path(sys.prefix) / "share" / "sensor_msgs"]
    if (Path(sys.prefix) / "share" / "sensor_msgs").is_dir():  # the ROS wheels are installed
        assert share_path("msg/Imu.msg", "sensor_msgs").read_text().startswith("#")


def test_missing_file_names_what_was_searched(monkeypatch):
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    with pytest.raises(
        CalibrationError, match=r"cannot find msg/Nope.msg of package sensor_msgs in .*share/sensor_msgs"
    ):
        share_path("msg/Nope.msg", "sensor_msgs")
