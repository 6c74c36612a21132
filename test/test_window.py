import numpy as np
from helpers import tilts_of, window_entry
import pytest

from cable_calibration.online.window import PoseWindow

P = 4  # parameters in these tests' information factors


def _entry(rng, end, factor=None, start=None):
    default = lambda: rng.normal(size=(2, P))  # noqa: E731 (drawn after the pose, as before)
    return window_entry(rng, end - 0.5 if start is None else start, end, default if factor is None else factor)


def _logdet(factors):
    f = np.array(factors)
    sign, value = np.linalg.slogdet(np.einsum("nki,nkj->ij", f, f))
    assert sign > 0
    return value


def _same_members(window, members):
    return len(window.entries) == len(members) and all(a is b for a, b in zip(window.entries, members))


def _full(rng, size=6, max_age=1e9):
    window = PoseWindow(size=size, max_age=max_age)
    for i in range(size):
        assert window.offer(_entry(rng, 10.0 * (i + 1))) == (True, "added")
    return window


def test_log_det_rises_as_informative_poses_enter(rng):
    window = PoseWindow(size=10, max_age=1e9)
    assert window.indices() is None
    entries = [_entry(rng, 10.0 * (i + 1)) for i in range(6)]
    window.offer(entries[0])
    assert window.indices().log_det == -np.inf  # one pose: 2 rows for 4 parameters
    previous = None
    for k, e in enumerate(entries[1:], start=2):
        assert window.offer(e) == (True, "added")
        idx = window.indices()
        assert idx.n_poses == k
        assert idx.log_det == pytest.approx(_logdet([x.factor for x in entries[:k]]), abs=1e-9)
        if previous is not None:
            assert idx.log_det > previous
            assert idx.min_singular > 0 and np.isfinite(idx.condition) and np.isfinite(idx.max_std)
        previous = idx.log_det


def test_a_rank_deficient_window_says_so():
    rng = np.random.default_rng(2)
    window = PoseWindow(size=10, max_age=1e9)
    for i in range(5):
        f = rng.normal(size=(2, P))
        f[:, 3] = 0.0  # parameter 4 is seen by no pose
        window.offer(_entry(rng, 10.0 * (i + 1), factor=f))
    idx = window.indices()
    assert idx.log_det == -np.inf and idx.condition == np.inf and idx.max_std == np.inf and idx.min_singular == 0.0


def test_a_full_window_evicts_its_least_informative_member(rng):
    window = _full(rng)
    # Member 5 becomes a weak near-copy of member 2: what it adds, member 2 mostly has.
    weak_copy = 0.3 * window.entries[2].factor + 1e-4 * rng.normal(size=(2, P))
    window.entries[5] = _entry(rng, 60.0, factor=weak_copy)
    members = list(window.entries)
    before = _logdet([e.factor for e in members])
    candidate = _entry(rng, 70.0, factor=3.0 * rng.normal(size=(2, P)))
    # Brute force: the window after each possible exchange.
    after = [_logdet([candidate.factor if i == j else e.factor for i, e in enumerate(members)]) for j in range(6)]
    assert int(np.argmax(after)) == 5 and max(after) > before
    assert window.offer(candidate) == (True, "exchanged")
    assert window.entries[5] is candidate
    assert all(window.entries[i] is members[i] for i in range(5))  # the others stay, in place
    assert window.indices().log_det == pytest.approx(max(after), abs=1e-9)


def test_the_exchange_is_the_best_one(rng):
    # Without a planted weak member: whichever the window evicts, no other exchange is better.
    window = _full(rng)
    seen = set()
    for t in range(20):
        members = list(window.entries)
        candidate = _entry(rng, 100.0 + 10.0 * t)
        after = [_logdet([candidate.factor if i == j else e.factor for i, e in enumerate(members)]) for j in range(6)]
        before = _logdet([e.factor for e in members])
        entered, why = window.offer(candidate)
        seen.add(why)
        if max(after) > before + 1e-9:
            assert (entered, why) == (True, "exchanged")
            assert window.entries[int(np.argmax(after))] is candidate
        elif max(after) < before - 1e-9:
            assert (entered, why) == (False, "no_gain") and _same_members(window, members)
    assert seen == {"exchanged", "no_gain"}  # both cases were met


def test_the_exchange_of_poses_with_more_rows(rng):
    # Eight cables with stretch: 4 rows per pose, not 2; the same best exchange.
    window = PoseWindow(size=P, max_age=1e9)
    for i in range(P):
        window.offer(_entry(rng, 10.0 * (i + 1), factor=rng.normal(size=(4, P))))
    members = list(window.entries)
    candidate = _entry(rng, 100.0, factor=3.0 * rng.normal(size=(4, P)))
    after = [_logdet([candidate.factor if i == j else e.factor for i, e in enumerate(members)]) for j in range(P)]
    assert window.offer(candidate) == (True, "exchanged")
    assert window.entries[int(np.argmax(after))] is candidate


def test_a_pose_that_adds_nothing_is_refused(rng):
    window = _full(rng)
    members = list(window.entries)
    before = window.indices().log_det
    assert window.offer(_entry(rng, 100.0, factor=1e-6 * rng.normal(size=(2, P)))) == (False, "no_gain")
    assert _same_members(window, members) and window.indices().log_det == before


def test_old_poses_age_out_exactly():
    rng = np.random.default_rng(4)
    window = PoseWindow(size=10, max_age=100.0)
    for t in (0.0, 50.0, 100.0, 120.0):
        window.offer(_entry(rng, t))
    assert window.age_out(150.0) == 1  # 150 - 50 is not more than 100: that one stays
    assert [e.pose.end for e in window.entries] == [50.0, 100.0, 120.0]
    assert window.age_out(150.0) == 0
    assert window.age_out(150.5) == 1
    assert [e.pose.end for e in window.entries] == [100.0, 120.0]
    assert window.age_out(1000.0) == 2 and len(window) == 0


@pytest.mark.parametrize(
    "span, duplicate",
    [
        ((1.0, 2.0), True),  # the same dwell again
        ((1.2, 1.8), True),  # inside it
        ((0.0, 5.0), True),  # around it
        ((1.9, 3.0), True),  # overlapping its end (a lost sample)
        ((0.0, 1.1), True),  # overlapping its start
        ((2.0, 3.0), False),  # touching it: another dwell
        ((-1.0, 1.0), False),
        ((2.5, 4.0), False),
    ],
)
def test_overlapping_spans_are_refused(span, duplicate):
    rng = np.random.default_rng(5)
    window = PoseWindow(size=2, max_age=1e9)
    window.offer(_entry(rng, 2.0, start=1.0))
    candidate = _entry(rng, span[1], start=span[0])
    assert window.is_duplicate(candidate.pose) is duplicate
    assert window.offer(candidate) == ((False, "duplicate") if duplicate else (True, "added"))
    assert len(window) == (1 if duplicate else 2)


def test_a_repeat_is_refused_even_when_it_would_gain(rng):
    window = _full(rng)
    members = list(window.entries)
    strong = _entry(rng, members[2].pose.end, factor=100.0 * rng.normal(size=(2, P)), start=members[2].pose.start)
    assert window.offer(strong) == (False, "duplicate") and _same_members(window, members)


def test_observations_follow_the_members(rng):
    window = _full(rng, size=3)
    obs = window.observations()
    np.testing.assert_array_equal(obs.readings, [e.pose.readings for e in window.entries])
    np.testing.assert_array_equal(tilts_of(obs), [tilts_of(e.pose) for e in window.entries])
    window.clear()
    assert len(window) == 0 and window.indices() is None


def test_bad_size():
    with pytest.raises(ValueError, match="window size must be >= 1, got 0"):
        PoseWindow(size=0, max_age=1.0)
