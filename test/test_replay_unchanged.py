"""Replay of the bundled bag gives the decisions and the geometry it gave before the engine
was reorganised (recorded in ``test/data/bundled_replay_before.json`` from the flat-package
code, commit 9646e79). A change that alters them must say so and record them anew."""
import json
from pathlib import Path

import numpy as np

from cable_calibration.io.replay import replay
from cable_calibration.io.settings import Settings

ROOT = Path(__file__).resolve().parents[1]


def test_bundled_bag_replays_as_before():
    before = json.loads((ROOT / "test" / "data" / "bundled_replay_before.json").read_text())
    out = replay(ROOT / "bags" / "paper_robot", Settings.from_file(ROOT / "config" / "paper_robot.yaml"))
    state = out.calibrator.state
    assert out.messages == before["messages"]
    assert out.decisions == before["decisions"]
    assert (state.status, state.updates, state.poses_used) == (before["status"], before["updates"], before["poses_used"])
    assert len(out.calibrator.window) == before["window_size"]
    assert dict(out.calibrator.report.window) == before["window"]
    assert out.calibrator.extractor.summary() == before["rest"]
    np.testing.assert_allclose(state.geometry.to_vector(), before["geometry"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(state.std, before["std"], rtol=1e-6, atol=1e-12)
    assert abs(state.chi2_dof - before["chi2_dof"]) < 1e-6
