"""The simulated robot's sensors as streams: samples at a sensor's own rate, read off a
:class:`~.robot_run.RobotRun` as simulated time goes on, with the errors of real sensors
(as :mod:`.recording` gives a whole recording at once).

Each stream keeps its clock (rate, phase, the stamps' jitter) and what its noise carries
from one call to the next, and :meth:`sample` returns the samples stamped up to a time.
Encoders read the motors' readings with white noise and their count (every reading a
multiple of ``resolution``), force sensors the tensions with white noise. Inclinometer k
sits on the inclinometer block (mounted on the platform's body by the run's mount); its
sensitive axis is the block's x axis, turned by 90 deg + gamma about z for the second one
(gamma, zero bias and scale factor of the true geometry); the tilt of that axis is reported
as ``scale * alpha + bias`` (:func:`~.recording.apply_tilt_error`) and the sensor frame
then turned by its noise about horizontal axes of A, white or AR(1) with correlation time
``tau`` (:func:`~.recording.ar1_noise`). The platform is quasi-static: no acceleration
reaches the inclinometers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.rotations import exp_so3, rot_z
from ..model.sensors.inclinometers import errors_of
from .recording import apply_tilt_error, ar1_noise
from .robot_run import RobotRun


@dataclass
class SampleClock:
    """A sensor's sample stamps (s): every ``1 / rate`` from ``start + phase`` on, each shifted
    by normal ``jitter`` clipped to 0.4 of the spacing (so a stream's stamps stay in order)."""

    rate: float
    start: float
    phase: float = 0.0
    jitter: float = 0.0
    taken: int = 0  # samples handed out so far

    def until(self, stop: float, rng: np.random.Generator) -> np.ndarray:
        """The stamps of the samples due by ``stop`` (s) that were not handed out yet."""
        last = int(np.floor((stop - self.start - self.phase) * self.rate))
        index = np.arange(self.taken, last + 1)
        self.taken = max(self.taken, last + 1)
        spacing = 1.0 / self.rate
        shift = rng.normal(0.0, self.jitter, len(index)).clip(-0.4 * spacing, 0.4 * spacing) if self.jitter else 0.0
        return self.start + self.phase + index * spacing + shift


@dataclass
class EncoderStream:
    """The cables' encoders and force sensors: readings (m) with ``noise`` m of white noise
    and a count of ``resolution`` m (0: none), tensions (N) with ``tension_noise`` N."""

    clock: SampleClock
    noise: float
    resolution: float = 0.0
    tension_noise: float = 0.0

    def sample(self, run: RobotRun, stop: float, rng: np.random.Generator):
        """Stamps (N,), readings (N, m) and efforts (N, m) of the samples due by ``stop``."""
        times = self.clock.until(stop, rng)
        state = run.at(times)
        readings = state.readings + rng.normal(0.0, self.noise, state.readings.shape)
        if self.resolution > 0:
            readings = self.resolution * np.round(readings / self.resolution)
        efforts = state.tensions + rng.normal(0.0, self.tension_noise, state.tensions.shape)
        return times, readings, efforts


@dataclass
class InclinometerStream:
    """Inclinometer ``k`` (0 or 1): sensor frames (sensor to A) with ``noise`` rad of noise,
    correlated over ``tau`` s (0: white). See the module docstring."""

    k: int
    clock: SampleClock
    noise: float
    tau: float = 0.0
    _last: tuple[float, np.ndarray] | None = field(default=None, repr=False)  # AR(1): the last stamp and noise

    def _noise(self, times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Rotation vectors (N, 3; frame A) of the noise at ``times``, about A's horizontal axes."""
        white = np.zeros((len(times), 3))
        white[:, :2] = rng.normal(0.0, self.noise, (len(times), 2))
        if self.tau > 0 and len(times):
            if self._last is not None:  # carry the process on from the last sample
                t0, w0 = self._last
                white[:, :2] = ar1_noise(np.vstack([w0, white[:, :2]]), np.concatenate([[t0], times]), self.tau)[1:]
            else:
                white[:, :2] = ar1_noise(white[:, :2], times, self.tau)
            self._last = (float(times[-1]), white[-1, :2].copy())
        return white

    def sample(self, run: RobotRun, stop: float, rng: np.random.Generator):
        """Stamps (N,) and apparent sensor frames (N, 3, 3; sensor to A) due by ``stop``."""
        times = self.clock.until(stop, rng)
        state = run.at(times)
        truth = errors_of(run.robot.truth)
        own = np.eye(3) if self.k == 0 else rot_z(np.pi / 2 + truth.gamma)
        frames = state.rotation @ state.mount @ own
        frames = apply_tilt_error(frames, truth.bias[self.k], truth.scale[self.k] - 1.0)
        return times, exp_so3(self._noise(times, rng)) @ frames
