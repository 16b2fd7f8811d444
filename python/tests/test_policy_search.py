"""Policy search from Python (`method="rbms-ps"`): a numpy policy class
behaves exactly as the built-in one, policy fits save, load and evaluate,
and a bad policy class is a clear error."""

import numpy as np
import pytest

import rbms
from conftest import CAR, PointMass, point_domain, point_task, point_true_step
from rbms.examples import SwitchingLinePolicy

#: A small, unguarded policy search (the rule is tested in the core).
QUICK = {"budget": 16, "restarts": 1, "accept": "always"}


def test_numpy_policy_class_finds_exactly_what_the_builtin_finds(car, car_data):
    """The numpy switching line is the built-in one: the same search
    visits the same points with the same estimates and answers the same
    parameters, to the last bit."""
    numpy_car = rbms.Domain("mountain-car", policy_class=SwitchingLinePolicy(), **CAR)
    builtin = rbms.fit(car, car_data, method="rbms-ps", seed=2, **QUICK)
    ours = rbms.fit(numpy_car, car_data, method="rbms-ps", seed=2, **QUICK)
    assert builtin.is_policy and ours.is_policy
    assert ours.theta == builtin.theta
    assert [p["J"] for p in ours.trace] == [p["J"] for p in builtin.trace]
    assert numpy_car.policy_class == "numpy-switching-line"
    assert numpy_car.callback_stats()["act_calls"] > 0


@pytest.mark.slow
def test_policy_search_reaches_the_goal_where_ml_does_not(car):
    """With the rock and 500 episodes, ML's planned policy never reaches
    the goal; the switching line found from the same data does. (At 300
    episodes the search's own best line does too, -132, but the default
    finalists' second judgement picks a worse one, -189: see the README.)"""
    data = car.collect(500, seed=1)
    ml = rbms.fit(car, data, method="ml")
    ps = rbms.fit(car, data, method="rbms-ps", seed=1)
    assert ps.is_policy, ps.report["selection"]["reason"]
    assert car.evaluate(ml, rollouts=50).mean <= -400
    assert car.evaluate(ps, rollouts=50).mean >= -150


def test_a_policy_fit_saves_loads_and_evaluates_the_same(car, car_data, tmp_path):
    ps = rbms.fit(car, car_data, method="rbms-ps", seed=1, **QUICK)
    path = tmp_path / "policy.json"
    ps.save(path)
    assert '"rbms-policy/2"' in path.read_text()
    back = rbms.load_fit(path, car)
    assert back.is_policy and back.theta == ps.theta and back.method == "rbms-ps"
    np.testing.assert_array_equal(car.evaluate(back, rollouts=5).returns, car.evaluate(ps, rollouts=5).returns)


def test_a_policy_fit_on_a_domain_of_another_policy_class_names_the_policy_classes(car, car_data):
    """A policy search's answer holds a policy class's parameters: another
    domain's policy class refuses it, and the error names the two policy
    classes (not the model classes, which are the same)."""
    ps = rbms.fit(car, car_data, method="rbms-ps", seed=1, **QUICK)
    other = rbms.Domain("mountain-car", policy_class=SwitchingLinePolicy(), **CAR)
    with pytest.raises(rbms.MethodError, match=r"\(policy class `[^`]+`\), not `mountain-car` \(policy class `numpy-switching-line`\)"):
        other.evaluate(ps, rollouts=1)


class Broken(rbms.PolicyClass):
    """A threshold policy for the point mass whose `act` misbehaves as told."""

    name = "broken"
    params = [rbms.Param("threshold", -1.0, 1.0)]

    def __init__(self, returns):
        self.returns = returns

    def act(self, theta, states):
        return self.returns(theta, states)


class Oops(Exception):
    pass


def raise_oops(theta, states):
    raise Oops("from the user's act")


@pytest.mark.parametrize(
    "returns, error, needle",
    [
        (lambda t, s: np.full(len(s), 0.5), rbms.CallbackError, "integer array"),
        # One action too many for the states asked about.
        (lambda t, s: np.zeros(len(s) + 1, dtype=int), rbms.CallbackError, "integer array of shape ("),
        (lambda t, s: np.full(len(s), 7), rbms.CallbackError, "returned 7, not an action index 0 to 1"),
        (lambda t, s: np.full(len(s), -1), rbms.CallbackError, "returned -1, not an action index 0 to 1"),
        # A uint64 beyond int64 is shown as returned, not wrapped negative.
        (lambda t, s: np.full(len(s), 2**63, dtype=np.uint64), rbms.CallbackError,
         "returned 9223372036854775808, not an action index 0 to 1"),
        (raise_oops, Oops, "from the user's act"),
    ],
)
def test_a_misbehaving_policy_class_raises_from_fit(returns, error, needle):
    d = rbms.Domain.custom(
        point_task(),
        PointMass(),
        grid=[21, 21],
        true_step=point_true_step,
        policy_class=Broken(returns),
    )
    data = d.collect(20, seed=1)
    with pytest.raises(error, match=needle.replace("(", r"\(").replace(")", r"\)")):
        rbms.fit(d, data, method="rbms-ps", **QUICK)


def test_policy_search_needs_a_policy_class():
    d = point_domain()
    assert d.policy_class is None and d.policy_params == []
    data = d.collect(10, seed=1)
    with pytest.raises(rbms.MethodError, match="no policy class"):
        rbms.fit(d, data, method="rbms-ps", **QUICK)
    with pytest.raises(rbms.CallbackError, match="no `act` method"):
        rbms.Domain("mountain-car", policy_class=object())
