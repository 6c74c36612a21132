"""The calibration report: made from the bundled bag by the command line, its figures real
images, its numbers those of the result and its decisions those of the replay; the node's way
in (published values and a calibrator's snapshot); and bad input as clear errors."""

import html
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from cable_calibration.cli.main import main
from cable_calibration.cli.simulate_bag import write_bag
from cable_calibration.errors import ReportError
from cable_calibration.io.params_files import write_params_file
from cable_calibration.io.published import published_values
from cable_calibration.intake.replay import replay
from cable_calibration.io.settings import Settings
from cable_calibration.model import paper_robot
from cable_calibration.report import read_result, run_of_calibrator, run_of_replay, write_report
from cable_calibration.report.page import GEOMETRY_FIGURES, PAGE, RUN_FIGURES
from cable_calibration.sim.recording import RecordingPlan, record

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "paper_robot"
PARAMS = ROOT / "config" / "paper_robot.yaml"


@pytest.fixture(scope="module")
def bundled():
    return replay(BAG, Settings.from_file(PARAMS))


@pytest.fixture(scope="module")
def result_file(bundled, tmp_path_factory):
    """What ``replay --output`` writes for the bundled bag."""
    path = tmp_path_factory.mktemp("result") / "result.yaml"
    values = published_values(bundled.calibrator.state, bundled.calibrator.counters.last_summary)
    values["robot.name"] = "paper_robot"
    write_params_file(path, values)
    return path


def _keyed(page: Path) -> dict[str, str]:
    """The page's values by their data-key."""
    text = page.read_text()
    return {
        html.unescape(k): html.unescape(v) for k, v in re.findall(r'<span data-key="([^"]*)">(.*?)</span>', text, re.S)
    }


def _check_images(folder: Path, names) -> None:
    import matplotlib.image

    page = (folder / PAGE).read_text()
    for name in names:
        path = folder / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        image = matplotlib.image.imread(path)
        assert image.shape[0] >= 300 and image.shape[1] >= 500, (name, image.shape)
        assert np.std(image[..., :3]) > 0.05, f"{name} is blank"
        assert f'src="{name}"' in page


def test_report_of_the_bundled_bag(tmp_path, bundled, result_file, capsys):
    out = tmp_path / "report"
    assert main(["report", str(result_file), "--bag", str(BAG), "--out", str(out)]) == 0
    assert str(out / PAGE) in capsys.readouterr().out
    _check_images(out, GEOMETRY_FIGURES + RUN_FIGURES)
    keyed = _keyed(out / PAGE)
    state, result = bundled.calibrator.state, read_result(result_file)
    # The numbers on the page are the result's.
    assert keyed["status"] == "calibrated" == state.status
    assert keyed["poses_used"] == str(state.poses_used)
    assert keyed["chi2_dof"] == format(state.chi2_dof, ".4g")
    assert keyed["residual_rms_cable"] == format(state.residual_rms["cable"] * 1e6, ".4g")
    assert keyed["noise.inclinometer_2"] == format(state.noise[2] * 1e6, ".4g")
    for name, value, std in zip(state.geometry.as_dict(), state.geometry.to_vector(), state.std):
        factor = np.rad2deg(1.0) if name == "gamma" or name.startswith("bias") else 1e3  # deg; mm and scale x 1000
        assert float(keyed[f"param.{name}"]) == pytest.approx(value * factor, abs=1e-4), name
        assert keyed[f"std.{name}"] == ("fixed" if std == 0 else f"{std * factor:.4f}"), name
    assert result.geometry.to_vector() == pytest.approx(state.geometry.to_vector(), abs=1e-15)
    # The calibrated geometry explains the poses at the noise level, the nominal does not.
    assert float(keyed["median_chi2_after"]) < 3 < 1e6 < float(keyed["median_chi2_before"])
    assert float(keyed["rms_after.cable 3"]) < 2.0 < 1000 < float(keyed["rms_before.cable 3"])  # micrometres
    assert keyed["poses"] == str(len(bundled.calibrator.window))
    # The decisions listed are the replay's, in order.
    assert len(bundled.decisions) >= 2
    listed = [k for k in keyed if k.startswith("decision.")]
    assert len(listed) == len(bundled.decisions)
    for k, d in enumerate(bundled.decisions, 1):
        assert keyed[f"decision.{k}"] == ("accepted" if d.accepted else "rejected")
        assert keyed[f"reasons.{k}"] == "; ".join(d.reasons)
    counts = bundled.calibrator.extractor.summary()
    assert keyed["dwells.dwells_kept"] == str(counts["dwells_kept"])
    assert keyed["messages used./joint_states"] == str(bundled.router.accepted["/joint_states"])
    assert "The run ends at the result" in (out / PAGE).read_text()


def test_node_way_in_published_values_and_a_calibrator_snapshot(tmp_path, bundled):
    cal = bundled.calibrator
    values = published_values(cal.state, cal.counters.last_summary)
    page = write_report(values, tmp_path / "node", Settings.from_file(PARAMS), run=run_of_calibrator(cal))
    keyed = _keyed(page)
    assert keyed["status"] == "calibrated" and keyed["poses"] == str(len(cal.window))
    # The calibrator keeps only its last decision.
    assert [k for k in keyed if k.startswith("decision.")] == ["decision.1"]
    assert keyed["reasons.1"] == "; ".join(cal.counters.last_decision.reasons)
    _check_images(tmp_path / "node", GEOMETRY_FIGURES + RUN_FIGURES)


def test_report_without_a_bag_shows_the_geometry(tmp_path, result_file):
    out = tmp_path / "alone"
    assert main(["report", str(result_file), "--out", str(out)]) == 0
    _check_images(out, GEOMETRY_FIGURES)
    assert not any((out / name).exists() for name in RUN_FIGURES)
    assert "--bag BAG" in (out / PAGE).read_text()


def test_nominal_result_is_reported_as_such(tmp_path, bundled):
    cal = bundled.calibrator
    page = write_report(published_values(cal.nominal_state()), tmp_path / "nominal", run=run_of_replay(bundled))
    keyed = _keyed(page)
    assert keyed["status"] == "nominal" and keyed["chi2_dof"] == "n/a"
    assert "the nominal geometry stands" in page.read_text()


def _other_robots_bag(tmp_path) -> Path:
    """A short recording of a robot whose cables are other joints."""
    other = tmp_path / "other.yaml"
    joints = [f"winch_{i}" for i in range(1, 7)]
    other.write_text(
        yaml.safe_dump(
            {"cable_calibration": {"ros__parameters": {"robot": {"name": "winches", "cable_joints": joints}}}}
        )
    )
    settings = Settings.from_file(other)
    plan = RecordingPlan(n_poses=3, candidates=8, length_rate=20.0, tilt_rate=20.0)
    rec = record(paper_robot.true_geometry(settings.convention()), settings.nominal(), np.random.default_rng(2), plan)
    path = tmp_path / "winches"
    write_bag(rec, path, settings)
    return path


def _error(capsys, *args) -> str:
    assert main(["report", *map(str, args)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def test_bad_input_is_a_clear_error(tmp_path, result_file, capsys):
    out = tmp_path / "out"
    assert "cannot read the result file" in _error(capsys, tmp_path / "missing.yaml", "--out", out)
    broken = tmp_path / "broken.yaml"
    broken.write_text("/cable_calibration: {ros__parameters: [1, 2\n")
    assert "not valid YAML" in _error(capsys, broken, "--out", out)
    assert "not a calibration result" in _error(capsys, PARAMS, "--out", out)
    # A result of another robot: by its name, or by its geometry (no name).
    values = yaml.safe_load(result_file.read_text())
    params = values["/cable_calibration"]["ros__parameters"]
    params["robot"]["name"] = "winches"
    renamed = tmp_path / "renamed.yaml"
    renamed.write_text(yaml.safe_dump(values))
    assert "a result of robot 'winches'" in _error(capsys, renamed, "--out", out)
    del params["robot"]
    params["geometry"]["base_attachments"][9] += 0.4  # a4.x
    moved = tmp_path / "moved.yaml"
    moved.write_text(yaml.safe_dump(values))
    assert "a4.x lies 380 mm from its nominal" in _error(capsys, moved, "--out", out)
    # A bag of another robot.
    err = _error(capsys, result_file, "--bag", _other_robots_bag(tmp_path), "--out", out)
    assert "no message on /joint_states carries the joints" in err and "missing_joint" in err
    assert "no bag at" in _error(capsys, result_file, "--bag", tmp_path / "nothing", "--out", out)
    # An output folder that cannot be made.
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert "cannot create the report folder" in _error(capsys, result_file, "--out", blocker / "report")
    with pytest.raises(ReportError, match="cannot create the report folder"):
        write_report(result_file, blocker)


def test_docs_report_is_complete():
    """docs/report/ (``make report-docs``) holds the page and every figure it shows."""
    docs = ROOT / "docs" / "report"
    page = (docs / PAGE).read_text()
    for name in GEOMETRY_FIGURES + RUN_FIGURES:
        assert f'src="{name}"' in page and (docs / name).stat().st_size > 10_000, name
