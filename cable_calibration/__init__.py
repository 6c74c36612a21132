"""cable_calibration: on-line kinematic calibration of a cable robot from cable lengths and two
inclinometers.

The package is built in layers, each importing only the ones below it (CI checks the
contract in ``.importlinter``):

- :mod:`cable_calibration.cli` -- the command line and its text reports;
- :mod:`cable_calibration.ros` -- the node, player and client (rclpy lives here only);
- :mod:`cable_calibration.report` -- the calibration report (a page with figures);
- :mod:`cable_calibration.intake` -- messages into the loop: the router, offline replay;
- :mod:`cable_calibration.io` -- settings, params files, the state file, bags;
- :mod:`cable_calibration.online` -- rest poses, window, acceptance, the calibrator loop;
  :mod:`cable_calibration.sim` -- simulated robots and sensor streams;
- :mod:`cable_calibration.estimation` -- identification, identifiability, observability;
- :mod:`cable_calibration.model` -- geometry, frame convention, kinematics, sensor models;
- :mod:`cable_calibration.errors` -- the exceptions every layer raises.

The engine's public API is importable from here: the names below keep their signatures
whichever room they live in.
"""

from .estimation.identification import IdentificationOptions, IdentificationResult, identify
from .model import paper_robot
from .model.geometry import FrameConvention, Geometry
from .model.kinematics import direct_kinematics
from .model.robot import Workspace
from .sim.simulation import simulate_calibration

__version__ = "0.1.0"

__all__ = [
    "FrameConvention",
    "Geometry",
    "IdentificationOptions",
    "IdentificationResult",
    "Workspace",
    "direct_kinematics",
    "identify",
    "paper_robot",
    "simulate_calibration",
]
