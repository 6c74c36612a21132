"""Helpers shared by the tests (importable as ``helpers``: pytest puts test/ on sys.path)."""
from __future__ import annotations

import time


def wait_until(predicate, timeout: float, step: float = 0.1) -> bool:
    """Poll ``predicate()`` every ``step`` seconds until it is true (True) or ``timeout``
    seconds have passed (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return False
