"""CPU time of named stages, measured by wrapping the functions and methods that make them.

A stage is a list of (owner, attribute name): a class and its method, or a module and the
function it calls by that name. While :func:`timed_stages` is active each call adds its CPU
time (``time.process_time``) to its stage, less the time of the inner stages it called, so
the stages' times add up to the time spent in any of them. The wrapping costs about a
microsecond per call; compare the sum with an untimed run of the same work.
"""

from __future__ import annotations

import time
from contextlib import contextmanager


@contextmanager
def timed_stages(stages: dict[str, list[tuple[object, str]]], spent: dict[str, float]):
    """While inside, the ``stages``' functions add their own CPU time (s) to ``spent``."""
    saved, stack = [], []

    def timer(stage, function):
        def wrapped(*args, **kwargs):
            stack.append(0.0)
            t0 = time.process_time()
            try:
                return function(*args, **kwargs)
            finally:
                total = time.process_time() - t0
                inner = stack.pop()
                spent[stage] = spent.get(stage, 0.0) + total - inner
                if stack:
                    stack[-1] += total

        return wrapped

    for stage, functions in stages.items():
        for owner, name in functions:
            saved.append((owner, name, getattr(owner, name)))
            setattr(owner, name, timer(stage, getattr(owner, name)))
    try:
        yield
    finally:
        for owner, name, function in reversed(saved):
            setattr(owner, name, function)


def cpu_of(work) -> tuple[float, object]:
    """The CPU time (s) of calling ``work()`` and what it returned."""
    t0 = time.process_time()
    out = work()
    return time.process_time() - t0, out
