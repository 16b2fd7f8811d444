"""Safe selection from Python: bootstrap intervals, paired comparisons and
the `confident` rule's record of why it answered what it did."""

import numpy as np
import pytest

import rbms


def test_mfmc_bootstrap_interval_brackets_the_estimate(car, car_data):
    """With resamples, the estimate comes with an interval around it; the
    same seed gives the same interval."""
    ml = rbms.fit(car, car_data, method="ml")
    e = rbms.mfmc(car, car_data, ml, on_exhausted="pessimistic", bootstrap=40, seed=3)
    lo, hi = e.interval
    assert lo <= e.mean <= hi and lo < hi
    again = rbms.mfmc(car, car_data, ml, on_exhausted="pessimistic", bootstrap=40, seed=3)
    assert again.interval == e.interval
    assert rbms.mfmc(car, car_data, ml, on_exhausted="pessimistic").interval is None


def test_mfmc_says_whether_the_data_can_hold_full_horizon_episodes(car, car_data):
    """Every estimate reports the smallest pool of matchable transitions
    and the p T that p full-horizon episodes need (what `confident` checks
    before it trusts a gain); more start episodes need more data."""
    ml = rbms.fit(car, car_data, method="ml")
    e = rbms.mfmc(car, car_data, ml, on_exhausted="pessimistic")
    assert 0 < e.smallest_pool <= len(car_data)
    assert e.full_horizon_need == 10 * car.horizon
    wide = rbms.mfmc(car, car_data, ml, on_exhausted="pessimistic", episodes_p=20)
    assert wide.full_horizon_need == 2 * e.full_horizon_need
    assert wide.smallest_pool == e.smallest_pool


def test_compare_of_a_policy_with_itself_is_exactly_zero(car, car_data):
    """Paired replicates share resamples and start states: a policy against
    itself differs by nothing, in every replicate."""
    ml = rbms.fit(car, car_data, method="ml")
    c = rbms.compare(car, car_data, ml, ml, bootstrap=40, on_exhausted="pessimistic")
    assert c.difference == 0.0
    assert c.difference_interval == (0.0, 0.0)
    assert c.first.mean == c.second.mean


def test_compare_sees_the_true_model_beat_ml_with_the_rock(car):
    """On the rock car with 300 episodes ML's plan never reaches the goal:
    its paired difference from the true-model planner is confidently
    positive (with 30 episodes the data cannot tell)."""
    data = car.collect(300, seed=1)
    ml = rbms.fit(car, data, method="ml")
    c = rbms.compare(car, data, "true", ml, bootstrap=40, on_exhausted="pessimistic")
    assert c.difference_interval[0] > 0, c


def test_rbms_reports_its_selection_and_safe_forces_the_default_rule(car, car_data):
    """Every RBMS fit records the rule and why, and how well the class fits;
    `rbms-safe` applies the default (guarded) rule even when `accept` says
    otherwise."""
    for method, accept, rule in [("rbms", "always", "always"), ("rbms", "confident", "confident"),
                                 ("rbms", "guarded", "guarded"), ("rbms-safe", "always", "guarded")]:
        f = rbms.fit(car, car_data, method=method, budget=6, restarts=1, bootstrap=30, accept=accept)
        selection = f.report["selection"]
        assert selection["rule"] == rule
        assert selection["reason"]
        # The rock car's class misses the rock: the test says so.
        assert f.report["lack_of_fit"]["verdict"] == "misspecified", f.report["lack_of_fit"]
        assert np.isfinite(f.report["J_ml_corrected"])
        if not selection["accepted"]:
            assert f.theta == f.report["ml_parameters"]


@pytest.mark.parametrize(
    "settings, key",
    [({"bootstrap": 0}, "bootstrap"), ({"confidence": 1.5}, "confidence"),
     ({"lipschitz": -1.0}, "lipschitz"), ({"accept": "margin"}, "lipschitz"), ({"accept": "sometimes"}, "accept")],
)
def test_bad_safe_selection_settings_raise_value_error_naming_them(car, car_data, settings, key):
    """Out-of-range safe-selection settings are ValueErrors naming the key."""
    with pytest.raises(ValueError, match=key):
        rbms.fit(car, car_data, method="rbms", **settings)


def test_bad_mfmc_bootstrap_settings_raise(car, car_data):
    """An interval's confidence must be in (0, 1)."""
    with pytest.raises(ValueError, match="confidence"):
        rbms.mfmc(car, car_data, "true", bootstrap=10, confidence=0.0)


def test_a_lipschitz_constant_brings_alpha_and_the_bias_bound(car, car_data):
    """Asking for the bias bound C alpha_pT probes the data's sparsity by
    default, and the bound scales with C."""
    plain = rbms.mfmc(car, car_data, "true", on_exhausted="pessimistic")
    assert plain.alpha_pt is None and plain.bias_bound is None
    one = rbms.mfmc(car, car_data, "true", on_exhausted="pessimistic", lipschitz=1.0)
    two = rbms.mfmc(car, car_data, "true", on_exhausted="pessimistic", lipschitz=2.0)
    assert one.alpha_pt is not None and one.alpha_pt > 0
    assert one.bias_bound == pytest.approx(one.alpha_pt)
    assert two.bias_bound == pytest.approx(2 * one.bias_bound)
