"""The window's exchange by matrix products and its duplicate test on kept spans decide as the
former einsum and member-by-member versions did: the same entries in the same places after a
long stream of offers (duplicates, ageing and exchanges among them), 40 parameters as the
paper's robot has."""

import numpy as np
from helpers import window_entry

from cable_calibration.online.window import PoseWindow

P = 40


def _entry(rng, start, end):
    return window_entry(rng, start, end, lambda: rng.normal(size=(2, P)) * rng.uniform(0.2, 3.0))


def _former_offer(entries, entry, size, ridge):
    """The former algorithm: (entered, why, index of the member that left or None)."""
    if any(max(e.pose.start, entry.pose.start) < min(e.pose.end, entry.pose.end) for e in entries):
        return False, "duplicate", None
    if len(entries) < size:
        return True, "added", None
    f = np.array([e.factor for e in entries])
    info = np.einsum("nki,nkj->ij", f, f)
    info = info + np.eye(P) * ridge * max(np.trace(info) / P, 1e-300)
    with_new = info + entry.factor.T @ entry.factor
    inv = np.linalg.inv(with_new)
    m = np.eye(f.shape[1]) - np.einsum("nki,ij,nlj->nkl", f, inv, f)
    sign, drop = np.linalg.slogdet(m)
    drop = np.where(sign > 0, drop, -np.inf)
    best = int(np.argmax(drop))
    gain = np.linalg.slogdet(with_new)[1] + drop[best] - np.linalg.slogdet(info)[1]
    return (True, "exchanged", best) if gain > 0 else (False, "no_gain", None)


def test_the_window_decides_as_before():
    rng = np.random.default_rng(5)
    window = PoseWindow(size=60, max_age=400.0)
    former: list = []
    whys = set()
    for k in range(400):
        start = 2.0 * k if rng.uniform() > 0.05 else 2.0 * (k - 3)  # now and then one overlapping a member
        entry = _entry(rng, start, start + 1.5)
        now = start + 1.5
        former = [e for e in former if now - e.pose.end <= window.max_age]
        window.age_out(now)
        entered, why, left = _former_offer(former, entry, window.size, window.ridge)
        assert window.offer(entry) == (entered, why)
        if why == "added":
            former.append(entry)
        elif why == "exchanged":
            former[left] = entry
        assert len(window.entries) == len(former) and all(a is b for a, b in zip(window.entries, former))
        whys.add(why)
    assert whys == {"added", "exchanged", "no_gain", "duplicate"}  # every path taken, or this test proves little


def test_a_refit_members_new_factors_are_the_ones_the_exchange_weighs():
    """The window keeps its members' information between offers while the members and their
    factors stay; a refit gives members new factors (objects replaced): the next offer weighs
    those, as the former algorithm on the entries as they are."""
    rng = np.random.default_rng(11)
    window = PoseWindow(size=20, max_age=1e9)
    for k in range(20):
        window.offer(_entry(rng, 2.0 * k, 2.0 * k + 1.5))
    whys = []
    for k in range(20, 140):
        if k % 10 == 0:  # a refit: every member's factor made anew
            for e in window.entries:
                e.factor = e.factor * rng.uniform(0.2, 3.0)
        entry = _entry(rng, 2.0 * k, 2.0 * k + 1.5)
        entered, why, left = _former_offer(list(window.entries), entry, window.size, window.ridge)
        before = list(window.entries)
        assert window.offer(entry) == (entered, why)
        if why == "exchanged":
            assert window.entries[left] is entry and sum(a is not b for a, b in zip(before, window.entries)) == 1
        whys.append(why)
    assert {"exchanged", "no_gain"} <= set(whys)  # both paths after refits, or this test proves little
