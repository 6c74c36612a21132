"""Replay of the bundled bag gives the decisions and the geometry recorded in
``test/data/bundled_replay.json``. A change that alters them must say so, in the commit that
records them anew. History:

- recorded from the flat-package code (commit 9646e79); the reorganisation into rooms, the
  settings table and the solver split left them unchanged to 1e-9 (checked through 0783c4d);
- recorded anew when dwell sigmas came to be estimated from the data (pooled AR(1)
  correlation per stream): the same three accepted decisions on the same 60 poses, held-out
  chi-squares 13.6/3.04/1.65 -> 13.7/2.99/1.62, chi2/dof 0.849 -> 0.827, standard deviations
  0.8-1.3 % larger, the geometry within 0.026 of its standard deviation of before;
- recorded anew when the inclinometers' bias and scale became parameters (47, 40 free) and
  the fit came to rescale each sensor group's noise from its residuals: the same three
  accepted decisions on the same 60 poses (held-out 25.8/3.25/1.57 against 13.7/2.99/1.62),
  chi2/dof 1.00, the 43 old parameters moved by up to 3.4 of their old sd (they share
  directions with the bias and scale), against the truth RMS error/sd 0.94, worst 1.76
  (before: 1.01 and 1.98); implied noise 9.1 um, 20 and 12 urad;
- recorded anew when the trial fit, too, came to be weighed by the noise scales and the
  implied noise to be read off the dwells' own sigmas: the same decisions (held-out 25.7 /
  3.25 / 1.57), the geometry within 0.003 sd, implied noise 9.4 um, 20 and 12 urad;
- recorded anew when acceptance came to validate what it installs: at most half the poses
  the current geometry was not fitted on are held out (the rest go into the trial), the
  trial is refitted on every pose only when the refit stays within the trial's uncertainty,
  held-out poses score the fit's robust cost uncapped, and a worse score counts only when
  the held-out poses move by more than 0.05 mm or 5e-5 rad: the same three accepted
  decisions on the same 60 poses (held-out scores 22.1 / 3.26 / 1.99 against capped
  chi-squares 25.7 / 3.25 / 1.57; the third 2.3 standard errors worse but its poses move
  0.009 mm and 0.0016 deg, not felt), chi2/dof 1.00, against the truth RMS error/sd 0.94,
  worst 1.72 (before: 0.94 and 1.76); no change found (a robot that does not change).
"""
import json
from pathlib import Path

import numpy as np

from cable_calibration.io.replay import replay
from cable_calibration.io.settings import Settings

ROOT = Path(__file__).resolve().parents[1]


def test_bundled_bag_replays_as_before():
    before = json.loads((ROOT / "test" / "data" / "bundled_replay.json").read_text())
    out = replay(ROOT / "bags" / "paper_robot", Settings.from_file(ROOT / "config" / "paper_robot.yaml"))
    state = out.calibrator.state
    assert out.messages == before["messages"]
    assert [d.summary for d in out.decisions] == before["decisions"]
    assert (state.status, state.updates, state.poses_used) == (before["status"], before["updates"], before["poses_used"])
    assert len(out.calibrator.window) == before["window_size"]
    assert dict(out.calibrator.report.window) == before["window"]
    assert out.calibrator.extractor.summary() == before["rest"]
    np.testing.assert_allclose(state.geometry.to_vector(), before["geometry"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(state.std, before["std"], rtol=1e-6, atol=1e-12)
    assert abs(state.chi2_dof - before["chi2_dof"]) < 1e-6
