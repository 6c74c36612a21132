"""The identification and the job run with BLAS on one thread (estimation.blas_threads): the
limit is in force inside and lifted after, and a job run so gives what the plain job gives
with BLAS on two threads (the replay's default on this machine before issue 19)."""

import contextlib
from pathlib import Path

import numpy as np
import pytest

from cable_calibration.estimation import blas_threads as limiting
from cable_calibration.estimation.blas_threads import _controller, on_one_thread
from cable_calibration.io.settings import Settings
from cable_calibration.model import paper_robot
from cable_calibration.model.workspace_poses import sample_poses
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.rest_poses import RestPose
from cable_calibration.online.trial import run_job
from cable_calibration.sim.simulation import measure

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = 100  # sensor samples averaged per rest pose
N_POSES = 40


def two_threads():
    """BLAS on two threads while inside (the tests otherwise run it on one: conftest)."""
    return _controller().limit(limits=2, user_api="blas")


def blas_threads() -> set[int]:
    """The thread counts of the BLAS libraries loaded (numpy's and scipy's OpenBLAS)."""
    return {library["num_threads"] for library in _controller().info() if library["user_api"] == "blas"}


def test_a_limited_function_runs_on_one_thread_and_gives_the_threads_back():
    with two_threads():
        assert blas_threads() == {2}
        assert on_one_thread(blas_threads)() == {1}
        assert blas_threads() == {2}


@pytest.fixture(scope="module")
def job():
    """The paper robot's calibrator with ``N_POSES`` simulated rest poses: its first job."""
    settings = Settings.from_file(ROOT / "config" / "paper_robot.yaml")
    truth = paper_robot.true_geometry(settings.convention())
    rng = np.random.default_rng(3)
    position, rotation = sample_poses(truth, N_POSES, rng, settings.workspace(), settings.physics())
    obs = measure(truth, position, rotation, rng, settings.noise(), SAMPLES)
    cal = Calibrator(settings.calibrator_config())
    counts = np.full(obs.sensors.rows, SAMPLES)
    cal.add_rest_poses(
        [
            RestPose(10.0 * i, 10.0 * i + 2.0, obs.values[i], obs.sigmas[i], counts, truth.n_cables)
            for i in range(N_POSES)
        ]
    )
    return cal.prepare()


def test_the_job_on_one_thread_gives_the_plain_jobs_result_on_two(job, monkeypatch):
    with two_threads():
        with monkeypatch.context() as unlimited:  # every limited call inside (identify's too) left alone
            unlimited.setattr(limiting, "_one_thread", contextlib.nullcontext)
            assert on_one_thread(blas_threads)() == {2}
            plain = run_job(job)
        limited = run_job(job)
    assert plain.decision == limited.decision and plain.decision.accepted
    np.testing.assert_allclose(limited.result.geometry.to_vector(), plain.result.geometry.to_vector(), rtol=1e-12)
    np.testing.assert_allclose(limited.covariance, plain.covariance, rtol=1e-9, atol=1e-300)
    np.testing.assert_allclose(limited.scales.factors, plain.scales.factors, rtol=1e-12)
    np.testing.assert_allclose(limited.position, plain.position, rtol=0, atol=1e-12)


def test_without_threadpoolctl_a_limited_function_runs_and_says_so(monkeypatch):
    """threadpoolctl missing (a colcon install without the pip step): the function runs on
    BLAS's own threads and one RuntimeWarning names the fix."""
    monkeypatch.setitem(__import__("sys").modules, "threadpoolctl", None)  # import fails
    _controller.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="threadpoolctl is not installed"):
            assert on_one_thread(lambda x: 2 * x)(21) == 42
    finally:
        _controller.cache_clear()
