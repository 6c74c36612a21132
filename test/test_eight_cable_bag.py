"""The bundled recording of the eight-cable pulley robot (``bags/eight_cable_robot``, made by
``cable-calibration simulate --robot eight_cable --poses 60 --length-rate 50 --tilt-rate 50
--outliers 0.002 --dropouts 1 --seed 7``; its truth beside it) calibrates in replay from its
params file, recovering the truth, and the model without its pulleys and stretch is refused."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from cable_calibration.cli.simulate_bag import read_truth
from cable_calibration.io.params_files import read_params_file
from cable_calibration.io.published import published_values
from cable_calibration.intake.replay import replay
from cable_calibration.io.settings import Settings
from cable_calibration.model import eight_cable_robot

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "eight_cable_robot"
CONFIG = ROOT / "config" / "eight_cable_robot.yaml"


@pytest.fixture(scope="module")
def replayed():
    settings = Settings.from_file(CONFIG)
    return settings, replay(BAG, settings)


def test_the_truth_file_is_the_modules_robot():
    truth = read_truth(BAG.with_name("eight_cable_robot_truth.yaml"))
    assert np.allclose(truth.to_vector(), eight_cable_robot.true_geometry().to_vector(), atol=1e-12)
    sensors = yaml.safe_load(BAG.with_name("eight_cable_robot_truth.yaml").read_text())["sensors"]
    assert sensors["tension_noise"] == 0.5


def test_the_params_file_is_the_modules_nominal_and_sets_every_setting():
    settings = Settings(read_params_file(CONFIG), strict=True)
    assert np.allclose(settings.nominal().to_vector(), eight_cable_robot.nominal_geometry().to_vector(), atol=1e-9)
    assert np.allclose(settings.stiffness(), eight_cable_robot.STIFFNESS) and settings.nominal().n_cables == 8
    assert set(read_params_file(CONFIG)) == set(read_params_file(ROOT / "config" / "paper_robot.yaml"))


def test_replay_calibrates_the_eight_cable_robot_from_its_bag(replayed):
    settings, out = replayed
    cal = out.calibrator
    state = cal.state
    assert (
        state.status == "calibrated" and state.poses_used == 57
    )  # the validated trial refitted on the window (57 of the 60 dwells kept)
    assert (
        cal.stretch.counts == {"stretch_from_effort": 60} and not cal.stretch.warning
    )  # tensions from the bag's efforts
    assert 0.7 < state.chi2_dof < 1.4
    truth = read_truth(BAG.with_name("eight_cable_robot_truth.yaml"))
    free = state.std > 0
    assert free.sum() == 62  # 69 parameters less the 7 of the gauge: the pulley radii identified
    ratio = (state.geometry.to_vector() - truth.to_vector())[free] / state.std[free]
    assert 0.6 < np.sqrt(np.mean(ratio**2)) < 1.4 and np.max(np.abs(ratio)) < 4.5
    values = published_values(state)
    assert len(values["geometry.base_attachments"]) == 24 and len(values["calibration.std.cable_offsets"]) == 8
    assert np.allclose(values["geometry.pulley_radii"], state.geometry.pulley_radii)
    assert values["geometry.pulley_axes"] == [0.0, 0.0, 1.0] * 8  # held at the nominal
    assert all(0 < s < 1e-4 for s in values["calibration.std.pulley_radii"])


def test_without_pulleys_and_stretch_the_model_is_a_misfit_refused(tmp_path):
    text = CONFIG.read_text()
    rigid = text.replace("cable_stiffness: [200000.0", "cable_stiffness: [0.0").replace(
        "pulley_radii: [0.04", "pulley_radii: [0.0"
    )
    rigid = rigid.replace(", 200000.0", ", 0.0").replace(", 0.04", ", 0.0")
    path = tmp_path / "rigid.yaml"
    path.write_text(rigid)
    settings = Settings.from_file(path)
    assert settings.stiffness() is None and not settings.nominal().has_pulleys
    out = replay(BAG, settings)
    assert out.calibrator.state.status == "nominal" and out.decisions
    assert all(not d.accepted and "residuals above the noise" in d.summary for d in out.decisions)
