"""Checks on a calibrator the tests share (importable as ``calibrator_checks``)."""

import copy


def assert_schedule_as_afresh(cal) -> None:
    """``due()`` keeps the window's readiness until a method changes it: it must answer as a
    calibrator with the same window and state that asks everything again."""
    other = copy.copy(cal)  # the same window and state, nothing kept
    other._ready = None
    assert (cal.due(), cal.due(ignore_period=True)) == (other.due(), other.due(ignore_period=True))
