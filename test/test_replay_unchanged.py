"""Replay of the bundled bag gives the decisions and the geometry recorded in
``test/data/bundled_replay.json``. A change that alters them must say so, in the commit that
records them anew (the history of those recordings is in the commit messages: `git log
-- test/data/bundled_replay.json`).
"""

import json
from pathlib import Path

import numpy as np

from cable_calibration.intake.replay import replay
from cable_calibration.io.settings import Settings

ROOT = Path(__file__).resolve().parents[1]


def test_bundled_bag_replays_as_before():
    before = json.loads((ROOT / "test" / "data" / "bundled_replay.json").read_text())
    out = replay(ROOT / "bags" / "paper_robot", Settings.from_file(ROOT / "config" / "paper_robot.yaml"))
    state = out.calibrator.state
    assert out.messages == before["messages"]
    assert [d.summary for d in out.decisions] == before["decisions"]
    assert (state.status, state.updates, state.poses_used) == (
        before["status"],
        before["updates"],
        before["poses_used"],
    )
    assert len(out.calibrator.window) == before["window_size"]
    assert dict(out.calibrator.counters.window) == before["window"]
    assert out.calibrator.extractor.summary() == before["rest"]
    np.testing.assert_allclose(state.geometry.to_vector(), before["geometry"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(state.std, before["std"], rtol=1e-6, atol=1e-12)
    assert abs(state.chi2_dof - before["chi2_dof"]) < 1e-6
