"""The calibration report of robots without inclinometers: the bundled eight-cable recordings
replayed for real, from the cables alone (``config/eight_cable_cables_only.yaml``) and with
motion capture (``config/eight_cable_mocap.yaml``). The page's rows are the configured
sensors': each kind's parameter blocks, residual rows and noise groups."""

import html
import re
from pathlib import Path

import numpy as np
import pytest

from cable_calibration.cli.main import main
from cable_calibration.intake.replay import replay
from cable_calibration.io.params_files import write_params_file
from cable_calibration.io.published import published_values
from cable_calibration.io.settings import Settings
from cable_calibration.report import read_result, run_of_replay, write_report
from cable_calibration.report.page import PAGE

ROOT = Path(__file__).resolve().parents[1]
CASES = {
    "cables alone": (ROOT / "bags" / "eight_cable_robot", ROOT / "config" / "eight_cable_cables_only.yaml"),
    "mocap": (ROOT / "bags" / "eight_cable_mocap", ROOT / "config" / "eight_cable_mocap.yaml"),
}


def _keyed(page: Path) -> dict[str, str]:
    text = page.read_text()
    return {
        html.unescape(k): html.unescape(v) for k, v in re.findall(r'<span data-key="([^"]*)">(.*?)</span>', text, re.S)
    }


@pytest.fixture(scope="module", params=list(CASES))
def replayed(request, tmp_path_factory):
    """The case's settings, its replay and the result file ``replay --output`` writes."""
    bag, params = CASES[request.param]
    settings = Settings.from_file(params)
    out = replay(bag, settings)
    path = tmp_path_factory.mktemp("result") / "result.yaml"
    values = published_values(out.calibrator.state, out.calibrator.counters.last_summary)
    write_params_file(path, {**values, "robot.name": settings["robot.name"]})
    return request.param, settings, out, path


def test_the_report_rows_are_the_configured_sensors(replayed, tmp_path):
    case, settings, out, path = replayed
    page = write_report(read_result(path), tmp_path / "report", settings, run=run_of_replay(out))
    keyed = _keyed(page)
    sensors, state = settings.sensors(), out.calibrator.state
    assert keyed["status"] == "calibrated" == state.status
    assert float(keyed["median_chi2_after"]) < float(keyed["median_chi2_before"])
    # Every parameter of the configured sensors' blocks, and no other.
    params = [k.removeprefix("param.") for k in keyed if k.startswith("param.")]
    assert params == list(state.geometry.as_dict()) == list(settings.nominal().as_dict())
    assert ("mocap_frame.rz" in params) == (case == "mocap")
    assert not any("gamma" in p or "bias" in p for p in params)
    # Each sensor's rows of the residual table, its summary RMS and its noise groups.
    rows = [k.removeprefix("rms_after.") for k in keyed if k.startswith("rms_after.")]
    assert rows == list(sensors.row_labels)
    assert all(np.isfinite(float(keyed[f"rms_after.{row}"])) for row in rows)
    assert [k for k in keyed if k.startswith("residual_rms_")] == [f"residual_rms_{s.rms_name}" for s in sensors.all]
    noise = [k.removeprefix("noise.") for k in keyed if k.startswith("noise.")]
    assert noise == [group.name for group, _ in sensors.noise_groups]
    assert keyed["noise.cable"] == format(state.noise[0] * 1e6, ".4g")
    assert "inclinometer" not in page.read_text().lower()


def test_the_command_line_reports_a_mocap_replay(tmp_path, capsys):
    """``cable-calibration replay BAG --output`` then ``cable-calibration report`` of what it
    wrote, as docs/commands.md has them."""
    bag, params = CASES["mocap"]
    result, out = tmp_path / "result.yaml", tmp_path / "report"
    assert main(["replay", str(bag), "--params-file", str(params), "--output", str(result), "--quiet"]) == 0
    assert main(["report", str(result), "--bag", str(bag), "--params-file", str(params), "--out", str(out)]) == 0
    assert str(out / PAGE) in capsys.readouterr().out
    keyed = _keyed(out / PAGE)
    assert keyed["status"] == "calibrated" and keyed["rms_after.mocap rz"] != "n/a"
