"""The open dwell finished when every sensor falls quiet (the node's rule, asked on its
timer), on a real calibrator fed the samples of two dwells of the paper's real robot."""

import numpy as np

from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.io.settings import Settings
from cable_calibration.model.kinematics import encoder_readings
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.model.robot import Noise
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.quiet_flush import QuietFlush
from cable_calibration.sim.simulation import sample_poses

QUIET_S = 2.0


def _dwell(cal, readings, angles, start, rng):
    """2 s at rest, 20 Hz, from stamp ``start``; no sample closes it."""
    noise = Noise()
    for j in range(41):
        t = start + j / 20.0
        cal.add_lengths(t, readings + rng.normal(0.0, noise.cable, 6))
        for s in range(2):
            cal.add_sample(s, t + 0.01 * (s + 1), angles[s] + rng.normal(0.0, noise.tilt))


def test_the_open_dwell_is_finished_once_per_quiet_spell(truth):
    position, rotation = sample_poses(truth, 2, np.random.default_rng(3))
    readings, angles = encoder_readings(truth, position, rotation), tilts(rotation, errors_of(truth).gamma)
    rng = np.random.default_rng(1)
    cal = Calibrator(Settings().calibrator_config())
    quiet = QuietFlush(cal, QUIET_S)
    _dwell(cal, readings[0], angles[0], 1000.0, rng)
    arrivals = [10.0, 10.1, 10.2]  # when each topic's last message came (the caller's clock, s)
    assert quiet.check(arrivals, 11.5) == []  # the newest arrival only 1.3 s ago: not quiet
    assert quiet.check([10.0, None, 10.2], 30.0) == []  # a sensor never heard from: not quiet
    assert len(quiet.check(arrivals, 12.5)) == 1  # every sensor quiet for more than 2 s: finished
    assert quiet.check(arrivals, 40.0) == []  # once per quiet spell
    # Data again, then quiet again: the next open dwell is finished too.
    _dwell(cal, readings[1], angles[1], 1004.0, rng)
    later = [50.0, 50.1, 50.2]
    assert quiet.check(later, 51.0) == []
    assert len(quiet.check(later, 53.0)) == 1
