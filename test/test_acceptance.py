from dataclasses import replace

import numpy as np
from helpers import with_sensor_settings
import pytest

from cable_calibration.model.sensors.inclinometers import with_errors
from cable_calibration.online.acceptance import AcceptanceRules, HoldoutScore, judge
from cable_calibration.estimation.identification import identify

WORSE = "explains held-out poses worse"


@pytest.fixture(scope="module")
def result(truth, nominal, home, simulate):
    """A good identification: converged, well conditioned, within bounds."""
    obs, _, _ = simulate(truth, 60, 21)
    out = identify(obs, nominal, home=home)
    assert out.success
    return out


def _paired(mean, half_spread, n=12):
    """Held-out chi-squares whose paired differences (new - current) have exactly this mean
    and standard error ``half_spread / sqrt(n - 1)`` (n even): the differences are mean -/+
    half_spread, alternately."""
    current = np.linspace(1.0, 3.0, n)
    diff = mean + half_spread * np.tile([-1.0, 1.0], n // 2)
    return current + diff, current


def test_a_good_estimate_is_accepted(result, nominal):
    decision = judge(result, nominal, AcceptanceRules(), HoldoutScore.of(np.full(5, 2.0), np.full(5, 50.0)))
    assert decision.accepted and decision.reasons == ("all checks passed",)
    assert decision.summary.startswith("accepted: all checks passed (held-out mean score 2 vs current 50, 5 poses)")


def test_each_rule_can_reject(result, nominal):
    good = HoldoutScore.of(np.full(5, 2.0), np.full(5, 50.0))
    worse = HoldoutScore.of(np.array([3.0, 3.1, 2.9, 3.2, 3.0]), np.array([2.0, 2.1, 1.9, 2.0, 2.1]))
    gamma_bound = with_sensor_settings(nominal, max_gamma_deviation=1e-4)  # (a bound of the inclinometers')
    cases = [
        (AcceptanceRules(max_condition=10.0), good, "ill-conditioned"),
        (AcceptanceRules(max_std=1e-6), good, "standard deviation"),
        (AcceptanceRules(max_deviation=0.01), good, "out of bounds"),
        ((AcceptanceRules(), gamma_bound), good, "gamma"),
        (AcceptanceRules(), worse, WORSE),
        (AcceptanceRules(), HoldoutScore.none(), "nothing to validate"),
        (AcceptanceRules(), HoldoutScore.of(np.array([np.nan, 1.0, 1.0]), np.ones(3)), "could not be evaluated"),
        (AcceptanceRules(), HoldoutScore.of(np.full(2, 2.0), np.full(2, 50.0)), "only 2 held-out poses"),
        (AcceptanceRules(), HoldoutScore.of(np.full(5, 40.0), np.full(5, 50.0), expected=3.0), "not explained"),
    ]
    for rules, holdout, text in cases:
        rules, bounded = rules if isinstance(rules, tuple) else (rules, nominal)
        decision = judge(result, bounded, rules, holdout)
        assert not decision.accepted and any(text in r for r in decision.reasons), (text, decision.reasons)
        assert decision.summary.startswith("rejected: ")
    failed = replace(result, status=type(result.status).MAX_ITERATIONS, message="ran out")
    decision = judge(failed, nominal, AcceptanceRules(), good)
    assert not decision.accepted and "identification max_iterations: ran out" in decision.reasons


def test_no_holdout_needed_when_the_fraction_is_zero(result, nominal):
    decision = judge(result, nominal, AcceptanceRules(holdout_fraction=0.0), HoldoutScore.none())
    assert decision.accepted and decision.summary == "accepted: all checks passed"


def test_holdout_score_of_paired_chi_squares():
    new, current = np.array([1.0, 2.0, 4.0, 5.0]), np.array([2.0, 2.0, 2.0, 2.0])
    h = HoldoutScore.of(new, current)
    assert (h.new, h.current, h.count) == (3.0, 2.0, 4)
    assert h.stderr == pytest.approx(np.std(new - current, ddof=1) / 2.0)
    none = HoldoutScore.none()
    assert none.count == 0 and np.isnan(none.new) and np.isnan(none.stderr)


def test_noise_level_differences_pass_and_a_worse_geometry_fails(result, nominal):
    # Two geometries at the noise level differ by chance, pose by pose: no reason to refuse.
    rng = np.random.default_rng(3)
    current = rng.chisquare(2, 12)
    scores = [HoldoutScore.of(current + rng.normal(0.0, 0.3, 12), current) for _ in range(40)]
    accepted = [judge(result, nominal, AcceptanceRules(), h).accepted for h in scores]
    assert sum(accepted) >= 38  # a one-sided 2-standard-error test refuses about 2 % by chance
    # The new geometry explains every held-out pose worse by one unit of chi-square.
    h = HoldoutScore.of(current + 1.0 + rng.normal(0.0, 0.3, 12), current)
    decision = judge(result, nominal, AcceptanceRules(), h)
    assert not decision.accepted and decision.reasons[0].startswith(WORSE)
    assert f"{(h.new - h.current) / h.stderr:.1f} standard errors" in decision.reasons[0]
    # ... but a better one is accepted however sure the difference is.
    assert judge(
        result, nominal, AcceptanceRules(holdout_tolerance=0.0), HoldoutScore.of(current - 1.0, current)
    ).accepted


@pytest.mark.parametrize("tolerance", [0.5, 2.0, 3.0])
def test_the_tolerance_is_the_boundary(result, nominal, tolerance):
    stderr = 0.2 / np.sqrt(11)  # of _paired(mean, 0.2)
    for factor, accepted in [(0.999, True), (1.001, False), (0.0, True), (-5.0, True), (3.0, False)]:
        new, current = _paired(factor * tolerance * stderr, 0.2)
        h = HoldoutScore.of(new, current)
        assert h.stderr == pytest.approx(stderr, rel=1e-9)
        decision = judge(result, nominal, AcceptanceRules(holdout_tolerance=tolerance), h)
        assert decision.accepted is accepted, (factor, decision.reasons)
        if not accepted:
            assert decision.reasons == (decision.reasons[0],) and decision.reasons[0].startswith(WORSE)
    # Tolerance 0: no worse on average.
    new, current = _paired(0.01 * stderr, 0.2)
    assert not judge(result, nominal, AcceptanceRules(holdout_tolerance=0.0), HoldoutScore.of(new, current)).accepted


def test_equal_positive_differences_are_rejected_not_raised(result, nominal):
    decision = judge(result, nominal, AcceptanceRules(), HoldoutScore.of(np.full(3, 2.0), np.ones(3)))
    assert not decision.accepted and decision.reasons[0].startswith(WORSE)


@pytest.mark.parametrize("tolerance", [0.0, 2.0, 1e6])
def test_one_held_out_pose_validates_nothing(result, nominal, tolerance):
    # Its standard error is infinite: at any tolerance above 0 a margin of "tolerance times
    # inf" would pass anything. Too few held-out poses are refused before it comes to that.
    decision = judge(
        result,
        nominal,
        AcceptanceRules(holdout_tolerance=tolerance),
        HoldoutScore.of(np.array([1.0]), np.array([10.0])),
    )
    assert not decision.accepted and "only 1 held-out poses" in decision.reasons[0]


def test_a_grossly_wrong_estimate_is_not_scored_like_a_slightly_wrong_one(result, nominal):
    # Uncapped scores: where both geometries are bad, the grossly wrong one scores worse
    # (a cap at 50 made every pose 50 under both, a difference of 0 with standard error 0).
    gross = HoldoutScore.of(np.array([900.0, 1200.0, 800.0, 1500.0]), np.array([60.0, 80.0, 55.0, 70.0]))
    assert gross.new > gross.current and gross.stderr > 0
    assert not judge(result, nominal, AcceptanceRules(), gross).accepted


def test_a_worse_score_that_moves_the_poses_by_micrometres_is_not_felt(result, nominal):
    # Significant (3 standard errors) but tiny: the held-out poses move by 2 um and 1e-6 rad.
    new, current = np.full(8, 2.0) + np.linspace(0, 1e-6, 8) + 1e-6, np.full(8, 2.0) + np.linspace(0, 1e-6, 8)
    tiny = HoldoutScore.of(new + np.array([0, 1, 0, 1, 0, 1, 0, 1]) * 1e-7, current, 2e-6, 1e-6)
    assert (tiny.new - tiny.current) > 3 * tiny.stderr
    assert judge(result, nominal, AcceptanceRules(), tiny).accepted
    # The same statistics with poses that move by 0.1 mm: felt, refused.
    felt = replace(tiny, position_shift=1e-4)
    decision = judge(result, nominal, AcceptanceRules(), felt)
    assert not decision.accepted and decision.reasons[0].startswith(WORSE)


def test_the_inclinometer_errors_are_judged_by_their_own_bounds(result, nominal):
    """The length rules (max_std, max_deviation, in metres) see only the coordinates and
    offsets; gamma, the biases (rad) and the scales (dimensionless) have bounds of their own."""
    good = HoldoutScore.of(np.full(5, 2.0), np.full(5, 50.0))
    from cable_calibration.model.geometry import BIAS_SLICE, LENGTH_SLICE, SCALE_SLICE

    # A scale's sd of 0.01 (dimensionless) is not a length's 10 mm: the length rule ignores it.
    std = result.std.copy()
    std[SCALE_SLICE] = 0.01
    std[BIAS_SLICE] = 0.01
    assert np.max(std[LENGTH_SLICE]) < AcceptanceRules().max_std
    assert judge(replace(result, std=std), nominal, AcceptanceRules(), good).accepted
    # A scale 1 % off the nominal is not a 10 mm move either; it has its own bound.
    off = with_errors(result.geometry, scale=[1.01, 1.0], bias=[0.0, 0.005])
    assert judge(replace(result, geometry=off), nominal, AcceptanceRules(), good).accepted
    cases = [  # (the bounds of the inclinometers' own)
        (with_sensor_settings(nominal, max_scale_deviation=0.005), "inclinometer scale 0.01 from the nominal"),
        (with_sensor_settings(nominal, max_bias_deviation=0.001), "inclinometer bias 0.005 rad from the nominal"),
    ]
    for bounded, text in cases:
        decision = judge(replace(result, geometry=off), bounded, AcceptanceRules(), good)
        assert not decision.accepted and any(text in r for r in decision.reasons), decision.reasons


MISFIT = "residuals above the noise, most on cable 3 (5 x the noise its dwells show): model error or noise set too low"


def test_a_misfit_is_installed_with_a_warning_only_for_a_practical_gain(result, nominal):
    rules = AcceptanceRules(misfit_gain=0.1)
    clearly_better = HoldoutScore.of(np.full(6, 20.0) + np.arange(6), np.full(6, 40.0) + np.arange(6))
    decision = judge(result, nominal, rules, clearly_better, MISFIT)
    assert decision.accepted and decision.warnings == (MISFIT,)
    assert decision.summary.endswith("; warning: " + MISFIT)
    # Not worse, but no practical gain: a coin toss between two wrong models is refused.
    barely = HoldoutScore.of(np.full(6, 38.0) + np.arange(6), np.full(6, 40.0) + np.arange(6))
    decision = judge(result, nominal, rules, barely, MISFIT)
    assert (
        not decision.accepted and decision.reasons[0].startswith(MISFIT) and "10% better needed" in decision.reasons[0]
    )
    assert decision.warnings == ()
    # The same scores without a misfit pass the ordinary rule.
    assert judge(result, nominal, rules, barely).accepted


def test_the_misfit_gain_boundary(result, nominal):
    current = np.full(5, 40.0) + np.arange(5)
    at = HoldoutScore.of(0.9 * current, current)
    above = HoldoutScore.of(0.9 * current + 0.01, current)
    assert judge(result, nominal, AcceptanceRules(misfit_gain=0.1), at, MISFIT).accepted
    assert not judge(result, nominal, AcceptanceRules(misfit_gain=0.1), above, MISFIT).accepted


def test_a_misfit_without_held_out_poses_is_not_installed(result, nominal):
    decision = judge(result, nominal, AcceptanceRules(holdout_fraction=0.0), HoldoutScore.none(), MISFIT)
    assert not decision.accepted and decision.reasons == (f"{MISFIT}; and no held-out poses to show a practical gain",)


def test_a_misfit_rejected_for_another_reason_still_names_its_cause(result, nominal):
    clearly_better = HoldoutScore.of(np.full(6, 20.0) + np.arange(6), np.full(6, 40.0) + np.arange(6))
    decision = judge(result, nominal, AcceptanceRules(max_std=1e-9), clearly_better, MISFIT)
    assert not decision.accepted and any(r.startswith("standard deviation") for r in decision.reasons)
    assert MISFIT in decision.reasons and decision.warnings == ()
