"""The window's count of poses the geometry in use was not fitted on (``PoseWindow.unseen``,
what ``Calibrator.due`` asks on every cable sample) is kept up to date incrementally: after
every kind of window event it equals the sum over the members. Checked after every message of
a real replay (entries, exchanges, drops by age, fitted sets installed) and after every pose
of a robot that changes (recovery, the change point moved, a false alarm, a restart)."""

from collections import Counter
from pathlib import Path

import numpy as np

from cable_calibration.intake.replay import replay
from cable_calibration.io.settings import Settings
from cable_calibration.model.paper_robot import true_geometry
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.rest_poses import RestPose
from cable_calibration.sim.changes import RobotChange, World
from cable_calibration.sim.rest_stream import rest_stream

ROOT = Path(__file__).resolve().parents[1]


def _counted(cal: Calibrator) -> int:
    return sum(e.pose.key not in cal.fitted for e in cal.window.entries)


def test_the_count_equals_the_sum_after_every_message_of_a_replay():
    # A small window that ages its poses out: poses enter, are exchanged and dropped.
    values = Settings.from_file(ROOT / "config" / "paper_robot.yaml").values
    settings = Settings({**values, "window.size": 36, "window.min_poses": 30, "window.max_age_s": 200.0})
    seen: Counter = Counter()
    fitted_sets = set()

    def check(_done, _total, out):
        cal = out.calibrator
        assert cal.window.unseen == _counted(cal)
        fitted_sets.add(cal.fitted)
        seen.update(k for k, n in cal.counters.window.items() if n)

    out = replay(ROOT / "bags" / "paper_robot", settings, progress=check, progress_every=1)
    check(0, 0, out)
    assert {"added", "exchanged", "aged_out"} <= set(seen)
    assert out.calibrator.counters.accepted >= 2 and len(fitted_sets) >= 3


def test_the_count_equals_the_sum_through_a_change_a_false_alarm_and_a_restart():
    world = World(true_geometry(), (RobotChange(40, offset_jump=((1, 0.003),)),))
    poses = [RestPose(**d) for d in rest_stream(world, 75, np.random.default_rng(3), spacing=6.0).dwells]
    kinds = Counter()
    for values in ({}, {"change.false_alarm_poses": 10.0, "change.min_poses": 1}):
        cal = Calibrator(Settings({"identification.period_s": 12.0, **values}).calibrator_config())
        for pose in poses:
            cal.add_rest_poses([pose])
            assert cal.window.unseen == _counted(cal)
            if cal.due():
                cal.identify_now()
                assert cal.window.unseen == _counted(cal)
            kinds.update(e.kind for e in cal.take_events())
        cal.restore(cal.state, [e.pose for e in cal.window.entries], cal.recovery)
        assert cal.window.unseen == _counted(cal)
        cal.reset()
        assert cal.window.unseen == _counted(cal) == 0
    assert kinds["change_found"] >= 1
