"""Running a bench in another checkout (the previous main, with its own ``.venv``) to compare with it.

The child runs with that checkout's interpreter, in its directory, and with ``PYTHONPATH`` that
checkout alone, so it imports that checkout's package, never this one's (an inherited
``PYTHONPATH`` could point here). A script given by path has its own directory on ``sys.path``
too, so this checkout's bench script still finds the bench modules beside it.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path


def interpreter(base: Path) -> str:
    """The Python of ``base``'s ``.venv``."""
    return str(base / ".venv" / "bin" / "python")


def run_in(base: Path, command: list[str]) -> str:
    """What ``command`` prints, run in ``base`` with ``PYTHONPATH`` set to ``base``."""
    env = dict(os.environ, PYTHONPATH=str(base))
    return subprocess.run(command, cwd=base, env=env, check=True, capture_output=True, text=True).stdout


def run_json(base: Path, command: list[str]) -> dict:
    """:func:`run_in`'s output read as JSON (a bench's ``--json`` figures)."""
    return json.loads(run_in(base, command))
