"""The sensitivity diagnostic from Python: a user's numpy model class gives
exactly the built-in class's answer, the arrays line up with the draws,
and bad arguments are clear errors."""

import numpy as np
import pytest

import rbms
from conftest import CAR
from rbms.examples import MountainCarModel


def test_numpy_model_class_scores_the_draws_exactly_as_the_builtin(car, car_data):
    """Same seed, same draws, same plans: the MFMC and true scores of a
    numpy class are the built-in's to the last bit."""
    numpy_car = rbms.Domain("mountain-car", model_class=MountainCarModel(), **CAR)
    builtin = rbms.sensitivity(car, car_data, draws=6, rollouts=3, seed=4)
    ours = rbms.sensitivity(numpy_car, car_data, draws=6, rollouts=3, seed=4)
    np.testing.assert_array_equal(ours.thetas, builtin.thetas)
    for judge in ("true", "mfmc"):
        np.testing.assert_array_equal(ours.returns(judge), builtin.returns(judge))
    assert ours.ml["parameters"] == builtin.ml["parameters"]
    assert numpy_car.callback_stats()["predict_calls"] > 0


def test_arrays_and_summaries_describe_the_same_draws(car, car_data):
    s = rbms.sensitivity(car, car_data, draws=8, rollouts=3, seed=2)
    assert len(s) == 8 and s.params == ["theta1", "theta2"]
    assert s.thetas.shape == (8, 2)
    lo = np.array([-0.03, 1.0])
    hi = np.array([0.0, 5.0])
    assert ((s.thetas >= lo) & (s.thetas <= hi)).all(), "draws inside the box"
    true = s.returns("true")
    column = s.column("true", threshold=-200.0)
    assert column["scored"] == 8
    assert column["quantiles"][0] == true.min() and column["quantiles"][-1] == true.max()
    assert column["at_least"][1] == pytest.approx(np.mean(true >= -200.0))
    assert column["ml"] == s.ml["true_return"]["mean"]
    assert column["above_ml"] == int(np.sum(true > s.ml["true_return"]["mean"]))
    assert s.return_range == (-500.0, 0.0)
    assert s.errors == [None] * 8
    # A threshold no score can be compared with is refused, by name.
    with pytest.raises(rbms.SettingsError, match="threshold"):
        s.column("true", threshold=float("nan"))


def test_policy_draws_without_data_score_on_the_true_system_only(car):
    s = rbms.sensitivity(car, None, draws=5, rollouts=2, policies=True, seed=3)
    assert s.class_name == "switching-line" and s.params == ["offset", "slope"]
    assert s.ml is None and s.rank_correlation is None
    assert np.isnan(s.returns("mfmc")).all() and np.isfinite(s.returns("true")).all()
    assert s.column("mfmc") is None


def test_bad_arguments_are_value_errors(car, car_data):
    with pytest.raises(ValueError, match="draws"):
        rbms.sensitivity(car, car_data, draws=0)
    with pytest.raises(ValueError, match="rollouts"):
        rbms.sensitivity(car, None, rollouts=0)
    with pytest.raises(ValueError, match="episodes_p"):
        rbms.sensitivity(car, car_data, episodes_p=0)
    s = rbms.sensitivity(car, None, draws=2, rollouts=1)
    with pytest.raises(ValueError, match="judge"):
        s.returns("oracle")
