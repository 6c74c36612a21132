from dataclasses import replace

import numpy as np

from cable_calibration.online.acceptance import AcceptanceRules, HoldoutScore, judge
from cable_calibration.estimation.identification import identify


def _result(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 60, 21)
    return identify(obs, nominal, home=home)


def test_a_good_estimate_is_accepted(truth, nominal, home, simulate):
    result = _result(truth, nominal, home, simulate)
    decision = judge(result, nominal, AcceptanceRules(), HoldoutScore.of(np.full(5, 2.0), np.full(5, 50.0)))
    assert decision.accepted and decision.reasons == ("all checks passed",)


def test_each_rule_can_reject(truth, nominal, home, simulate):
    result = _result(truth, nominal, home, simulate)
    good = HoldoutScore.of(np.full(5, 2.0), np.full(5, 50.0))
    worse = HoldoutScore.of(np.array([3.0, 3.1, 2.9, 3.2, 3.0]), np.array([2.0, 2.1, 1.9, 2.0, 2.1]))
    cases = [
        (AcceptanceRules(max_condition=10.0), good, "ill-conditioned"),
        (AcceptanceRules(max_std=1e-6), good, "standard deviation"),
        (AcceptanceRules(max_deviation=0.01), good, "out of bounds"),
        (AcceptanceRules(max_gamma_deviation=1e-4), good, "gamma"),
        (AcceptanceRules(), worse, "held-out poses worse"),
        (AcceptanceRules(), HoldoutScore.none(), "nothing to validate"),
    ]
    for rules, holdout, text in cases:
        decision = judge(result, nominal, rules, holdout)
        assert not decision.accepted and any(text in r for r in decision.reasons), (text, decision.reasons)
    failed = replace(result, status=type(result.status).MAX_ITERATIONS, message="ran out")
    assert "max_iterations" in judge(failed, nominal, AcceptanceRules(), good).summary


def test_noise_level_differences_pass():
    # Two geometries at the noise level differ by chance: that is no reason to refuse.
    rng = np.random.default_rng(3)
    current = rng.chisquare(2, 12)
    new = current + rng.normal(0, 0.3, 12)
    h = HoldoutScore.of(new, current)
    assert abs(h.new - h.current) < 2 * h.stderr
