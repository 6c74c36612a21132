"""Shared fixtures. DDS stays on this machine: tests that start ROS nodes run with LOCALHOST
discovery and a domain id of this test session's own, so that no other node on the machine
(another test run, a demo) answers in their place. The node and player processes the tests
start inherit both."""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)
# One BLAS thread per process: the tests' matrices are small, and OpenBLAS's threads only
# fight each other (and the node processes the tests start) on a 2-core machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cable_calibration.model import paper_robot  # noqa: E402
from cable_calibration.model.robot import Workspace  # noqa: E402
from cable_calibration.sim.simulation import measure, sample_poses  # noqa: E402


@pytest.fixture(scope="session")
def nominal():
    return paper_robot.nominal_geometry()


@pytest.fixture(scope="session")
def truth():
    return paper_robot.true_geometry()


@pytest.fixture(scope="session")
def home(nominal):
    return Workspace().home(nominal)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def poses(truth):
    return sample_poses(truth, 60, np.random.default_rng(7))


def _simulate(truth, n, seed, **kwargs):
    rng = np.random.default_rng(seed)
    position, rotation = sample_poses(truth, n, rng)
    return measure(truth, position, rotation, rng, **kwargs), position, rotation


@pytest.fixture(scope="session")
def simulate():
    """``simulate(truth, n, seed)``: observations of n random feasible poses, and the poses."""
    return _simulate


@pytest.fixture(scope="module")
def ros():
    """A ROS context of this module's own, with a /diagnostics listener and the nodes'
    clients (``ros_helpers.Ros``)."""
    from ros_helpers import Ros

    r = Ros()
    yield r
    r.close()
