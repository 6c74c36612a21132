"""The architecture as a contract: the import rules of ``.importlinter`` hold, and the numeric
core, imported alone, pulls in no ROS, message or bag package."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = [
    "cable_calibration.model.geometry",
    "cable_calibration.model.kinematics",
    "cable_calibration.model.measurement",
    "cable_calibration.model.robot",
    "cable_calibration.estimation.identification",
    "cable_calibration.estimation.identifiability",
    "cable_calibration.estimation.observability",
    "cable_calibration.sim.simulation",
    "cable_calibration.sim.recording",
    "cable_calibration.online.calibrator",
    "cable_calibration",
]


def test_import_contracts_hold():
    exe = shutil.which("lint-imports", path=os.path.dirname(sys.executable)) or shutil.which("lint-imports")
    if exe is None:
        pytest.fail("lint-imports (import-linter) is not installed: it is in the test extras")
    run = subprocess.run([exe, str(ROOT / ".importlinter")], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "0 broken" in run.stdout, run.stdout


def test_the_numeric_core_imports_no_ros():
    code = "import sys\n" + "".join(f"import {m}\n" for m in CORE)
    forbidden = ("rclpy", "sensor_msgs", "mcap", "msg_adapters", "yaml")
    code += f"bad = [m for m in sys.modules if m.split('.')[0] in {forbidden!r}]\nprint(bad)\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]", f"the core pulled in {out}"


def test_public_api_imports_from_the_package():
    import cable_calibration as cc

    for name in (
        "Geometry",
        "FrameConvention",
        "identify",
        "IdentificationOptions",
        "direct_kinematics",
        "simulate_calibration",
        "Workspace",
        "paper_robot",
    ):
        assert hasattr(cc, name), name
    geometry = cc.paper_robot.nominal_geometry()
    assert isinstance(geometry, cc.Geometry)


def _modules_by_room() -> list[tuple[str | None, Path]]:
    """Every module of the package with its room (None for a module at the package's top)."""
    found = []
    for path in sorted((ROOT / "cable_calibration").rglob("*.py")):
        rel = path.relative_to(ROOT / "cable_calibration")
        if rel.name != "__init__.py":
            found.append((rel.parts[0] if len(rel.parts) > 1 else None, rel))
    return found


def test_readme_layout_names_every_room():
    readme = (ROOT / "README.md").read_text()
    layout = readme.split("\n## Layout\n", 1)[1].split("\n## ", 1)[0]  # the section alone
    modules = _modules_by_room()
    missing = sorted({f"room {room}" for room, _ in modules if room and f"`cable_calibration/{room}/`" not in layout})
    missing += [str(rel) for room, rel in modules if room is None and f"{rel.name}`" not in layout]
    assert not missing, f"README's Layout section does not name: {missing}"


def test_docs_layout_names_every_module():
    layout = (ROOT / "docs" / "layout.md").read_text()
    missing = []
    for room, rel in _modules_by_room():
        if room is not None and f"`cable_calibration/{room}/`" not in layout:
            missing.append(f"room {room}")
        if f"`{rel.stem}`" not in layout and f"`cable_calibration/{rel}`" not in layout:
            missing.append(str(rel))
    assert not missing, f"docs/layout.md does not name: {missing}"
