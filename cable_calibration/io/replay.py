"""The old import path of :mod:`cable_calibration.intake.replay` (replay moved out of ``io``,
which holds reading and writing only). Kept for one reader: the golden-master test
(``test/test_replay_unchanged.py``), which must run unmodified; ``.importlinter`` allows this
one import upward. Import from :mod:`cable_calibration.intake.replay` everywhere else."""
from ..intake.replay import ReplayResult, replay

__all__ = ["ReplayResult", "replay"]
