"""A custom domain written in numpy (`rbms.Domain.custom`): the point mass
of conftest.py, with and without a true system."""

from __future__ import annotations

import numpy as np
import pytest

import rbms
from conftest import COLUMNS, POINT_HORIZON, TRUE_GAIN, PointMass, assert_arrays_equal, point_domain, point_task


class Boom(Exception):
    """A user's own exception type."""


@pytest.fixture(scope="module")
def point():
    return point_domain()


@pytest.fixture(scope="module")
def point_data(point):
    return point.collect(30, seed=0)


def test_custom_domain_properties(point):
    """A custom domain reports the task's names, box, actions and horizon,
    the model class's name and parameters, and that it has a true system."""
    assert point.name == "point-mass"
    assert point.state_names == ["x", "v"]
    np.testing.assert_array_equal(point.low, [-1.0, -1.0])
    np.testing.assert_array_equal(point.high, [1.0, 1.0])
    assert point.action_values == [-1.0, 1.0]
    assert point.horizon == POINT_HORIZON
    assert point.model_class == "point-mass"
    assert point.params == [rbms.Param("gain", 0.1, 3.0)]
    assert point.has_true_system


def test_collect_uses_the_true_step(point, point_data):
    """collect runs the Python true_step: transitions follow its dynamics
    (x' = x + v' dt, v' ~ v + 0.8 a dt), rewards come from task.reward,
    episodes end by termination at |x| >= 1 or truncation at the horizon;
    the same seed gives the same data."""
    a = point_data.to_arrays()
    assert point_data.episodes == 30 and point_data.dim == 2
    values = np.array(point.action_values)[a["actions"]]
    dv = a["next_observations"][:, 1] - a["observations"][:, 1]
    inside = np.abs(a["next_observations"][:, 1]) < 1.0  # not clipped
    # Noise is N(0, 0.01) per step: the gain seen in the data is 0.8 +- 0.01.
    assert np.mean(dv[inside] * values[inside]) / 0.1 == pytest.approx(TRUE_GAIN, abs=0.01)
    assert np.abs(dv[inside] - TRUE_GAIN * values[inside] * 0.1).max() < 0.06
    np.testing.assert_allclose(
        a["next_observations"][:, 0], a["observations"][:, 0] + 0.1 * a["next_observations"][:, 1], atol=1e-12
    )
    np.testing.assert_array_equal(a["rewards"], -1.0)
    np.testing.assert_array_equal(a["terminated"], np.abs(a["next_observations"][:, 0]) >= 1.0)
    assert a["terminated"].any() and a["truncated"].any()
    assert_arrays_equal(point.collect(30, seed=0).to_arrays(), a)
    assert not np.array_equal(point.collect(30, seed=1).to_arrays()["observations"][:20], a["observations"][:20])


def test_fit_ml_and_rbms_on_a_custom_domain(point, point_data):
    """ML recovers the true gain (0.8) of the well-specified class from the
    noisy data; RBMS fits too, inside the box; both policies reach |x| >= 1
    on the true system well before the horizon; the task's callbacks are
    called in batches."""
    ml = rbms.fit(point, point_data, method="ml")
    assert ml.theta["gain"] == pytest.approx(TRUE_GAIN, abs=0.02)
    fit = rbms.fit(point, point_data, method="rbms", budget=6, restarts=1)
    assert 0.1 <= fit.theta["gain"] <= 3.0
    assert np.isfinite(fit.report["J"])
    for f in (ml, fit):
        e = point.evaluate(f, rollouts=10)
        assert e.mean > -POINT_HORIZON / 2, (f, e)
    stats = point.callback_stats()
    assert stats["predict_calls"] > 0 and stats["task_calls"] > 0
    assert stats["task_rows"] > stats["task_calls"]


def test_mfmc_on_a_custom_domain(point, point_data):
    """MFMC estimates a custom domain's policy from the data alone: a
    finite estimate between the worst and best returns, from transitions of
    the dataset, reproducible for a seed."""
    ml = rbms.fit(point, point_data)
    m = rbms.mfmc(point, point_data, ml, episodes_p=5, seed=3, on_exhausted="pessimistic")
    assert -POINT_HORIZON <= m.mean <= 0
    assert len(m.returns) == 5
    assert 0 < m.transitions_used <= len(point_data)
    again = rbms.mfmc(point, point_data, ml, episodes_p=5, seed=3, on_exhausted="pessimistic")
    np.testing.assert_array_equal(again.returns, m.returns)


def test_custom_domain_without_true_system(point_data):
    """Without true_step, a custom domain still fits (ML, RBMS) and
    estimates by MFMC from a Dataset built from arrays; collect, evaluate
    and simulation raise MethodError saying there is no true system."""
    rig = point_domain(true_step=None)
    assert not rig.has_true_system
    a = point_data.to_arrays()
    data = rbms.Dataset.from_arrays(**{k: a[k] for k in COLUMNS})
    ml = rbms.fit(rig, data)
    assert ml.theta["gain"] == pytest.approx(TRUE_GAIN, abs=0.02)
    fit = rbms.fit(rig, data, method="rbms", budget=4, restarts=0)
    m = rbms.mfmc(rig, data, fit, episodes_p=5, on_exhausted="pessimistic")
    assert np.isfinite(m.mean)
    with pytest.raises(rbms.MethodError, match="no true system"):
        rig.collect(3)
    with pytest.raises(rbms.MethodError, match="no (simulator )?\\(?true system"):
        rig.evaluate(ml, rollouts=2)
    with pytest.raises(rbms.MethodError, match="no true system"):
        rig.simulation()


def test_custom_reward_range_and_distance_weights(point_data):
    """Explicit reward_range and distance_weights are accepted; bad ones
    (inverted range, wrong number or negative weights) are ValueErrors."""
    task = point_task()
    task.reward_range = (-1.0, 0.0)
    d = rbms.Domain.custom(task, PointMass(), grid=[21, 21], distance_weights=[1.0, 0.5])
    assert rbms.fit(d, point_data).theta is not None
    task.reward_range = (0.0, -1.0)
    with pytest.raises(ValueError, match="reward_range"):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21])
    task.reward_range = None
    for weights in ([1.0], [1.0, -1.0]):
        with pytest.raises(ValueError, match="distance_weights"):
            rbms.Domain.custom(task, PointMass(), grid=[21, 21], distance_weights=weights)


def test_bad_custom_task_is_rejected():
    """Inconsistent tasks are ValueErrors at Domain.custom: a grid with the
    wrong number of axes, low >= high, one action, no start states."""
    with pytest.raises(ValueError, match="grid"):
        rbms.Domain.custom(point_task(), PointMass(), grid=[21])
    task = point_task()
    task.high = [1.0, -1.0]
    with pytest.raises(ValueError, match=r"lo(w\[\d\])? .*(<|below)"):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21])
    task = point_task()
    task.action_values = [1.0]
    with pytest.raises(ValueError, match="action"):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21])
    task = point_task()
    task.start_states = np.zeros((0, 2))
    with pytest.raises(ValueError, match="start_states"):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21])


def test_a_low_or_high_of_the_wrong_length_is_blamed():
    """low or high with another length than state_names is a ValueError
    naming that field, not the grid (whose length is right)."""
    for field in ("low", "high"):
        task = point_task()
        setattr(task, field, [-1.0])
        with pytest.raises(rbms.CallbackError, match=rf"task\.{field} has 1 entries, one per state name \(2\)"):
            rbms.Domain.custom(task, PointMass(), grid=[21, 21])


@pytest.mark.parametrize("values", [[1.0, 1.0], [1.0, -1.0], [-1.0, 0.0, 0.0]])
def test_action_values_must_be_strictly_increasing(values):
    """Repeated or unordered action values are a CallbackError naming
    task.action_values: two actions of one value would be one action to
    data given by value."""
    task = point_task()
    task.action_values = values
    with pytest.raises(rbms.CallbackError, match=r"task\.action_values must be strictly increasing"):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21])


def test_a_non_finite_action_value_names_the_field():
    """A NaN action value is a CallbackError naming task.action_values."""
    task = point_task()
    task.action_values = [float("nan"), 1.0]
    with pytest.raises(rbms.CallbackError, match=r"task\.action_values holds a non-finite value NaN"):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21])


@pytest.mark.parametrize(
    "names, needle",
    [
        (["", "v"], r"state_names\[0\] = \"\" is empty"),
        (["x", "x"], r"`x` names both dimension 0 and dimension 1"),
        (["x,y", "v"], r"state_names\[0\] = \"x,y\" holds ','"),
        (["x", 'v"'], r"state_names\[1\] = .* holds '\"'"),
        (["x\nz", "v"], r"state_names\[0\] = .* holds '\\n'"),
        (["x", "v\r"], r"state_names\[1\] = .* holds '\\r'"),
        ([" x", "v"], r"state_names\[0\] = .* whitespace"),
        ([], r"state_names is empty"),
    ],
)
def test_a_state_name_the_dataset_file_cannot_hold_is_rejected(names, needle):
    """State names are the dataset file's column names: an empty, repeated
    or untrimmed name, or one holding a comma, a double quote or a line
    break, is a CallbackError naming it when the task is built, not a
    file that to_csv writes and from_csv cannot read."""
    task = point_task()
    task.state_names = names
    with pytest.raises(rbms.CallbackError, match=needle):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21])


def test_every_accepted_state_name_survives_the_dataset_file(tmp_path):
    """Names with spaces inside, dots and non-ASCII letters are accepted,
    and a dataset written with them reads back the same."""
    task = point_task()
    task.state_names = ["position x", "vélocité.v"]
    d = rbms.Domain.custom(task, PointMass(), grid=[21, 21], true_step=point_true_step_ok)
    data = d.collect(2, seed=0)
    data.to_csv(tmp_path / "names.csv", d)
    assert_arrays_equal(rbms.Dataset.from_csv(tmp_path / "names.csv", d).to_arrays(), data.to_arrays())


def point_true_step_ok(state, action_value, rng):
    """The point mass's true step without noise."""
    v = np.clip(state[1] + TRUE_GAIN * action_value * 0.1, -1.0, 1.0)
    return np.array([state[0] + v * 0.1, v])


@pytest.mark.parametrize("horizon", [0, -5, 2**70])
def test_a_horizon_out_of_range_names_task_horizon(horizon):
    """A horizon below 1 or beyond every count is a CallbackError naming
    task.horizon and its range, not an OverflowError."""
    task = point_task()
    task.horizon = horizon
    with pytest.raises(rbms.CallbackError, match=r"`task\.horizon` must be an integer from 1 to"):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21])


def test_a_negative_grid_count_names_its_entry():
    """A negative grid point count is a SettingsError naming grid[i]."""
    with pytest.raises(rbms.SettingsError, match=r"`grid\[1\]` must be an integer from 0 to"):
        rbms.Domain.custom(point_task(), PointMass(), grid=[21, -3])


class TwoGains(PointMass):
    """The point mass with its gain listed twice."""

    name = "two-gains"
    params = [rbms.Param("gain", 0.1, 3.0), rbms.Param("gain", 0.1, 3.0)]


def test_a_parameter_name_given_twice_is_rejected():
    """Two parameters of one name are a CallbackError naming it when the
    domain is built: fits and model files hold parameters by name, so one
    would be lost and a saved fit reload as another model."""
    with pytest.raises(rbms.CallbackError, match=r"`gain` names both params\[0\] and params\[1\]"):
        rbms.Domain.custom(point_task(), TwoGains(), grid=[21, 21])
    with pytest.raises(rbms.CallbackError, match="two-gains"):
        rbms.Domain("mountain-car", model_class=TwoGains())


def test_start_states_of_the_wrong_width_are_rejected():
    """start_states must have shape (M, d): a (2, 3) array for a 2-D task
    is a ValueError naming start_states, not three 2-D start states read
    from its flattened values."""
    task = point_task()
    task.start_states = np.zeros((2, 3))
    with pytest.raises(ValueError, match="start_states"):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21])


def test_exceptions_in_task_and_true_step_propagate():
    """An exception raised in the task's reward or is_terminal, or in
    true_step, comes back as itself; a true_step returning the wrong shape
    is a ValueError naming true_step."""

    def raising(states):
        raise Boom("from the task")

    def raising_step(state, action_value, rng):
        raise Boom("from true_step")

    task = point_task()
    task.reward_range = (-1.0, 0.0)  # so reward is not called at construction
    task.reward = raising
    with pytest.raises(Boom, match="from the task"):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21], true_step=rbms_step_ok).collect(2)
    task = point_task()
    task.is_terminal = raising
    with pytest.raises(Boom, match="from the task"):
        rbms.Domain.custom(task, PointMass(), grid=[21, 21], true_step=rbms_step_ok).collect(2)
    with pytest.raises(Boom, match="from true_step"):
        point_domain(true_step=raising_step).collect(2)
    with pytest.raises(ValueError, match="true_step"):
        point_domain(true_step=lambda s, a, rng: np.zeros(3)).collect(2)


def rbms_step_ok(state, action_value, rng):
    """A deterministic true step with the model's dynamics at gain 1."""
    v = np.clip(state[1] + action_value * 0.1, -1.0, 1.0)
    return np.array([state[0] + v * 0.1, v])
