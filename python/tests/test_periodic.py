"""A pendulum whose angle wraps, declared with ``rbms.Task(periodic=...)``,
end to end through the public API: collect, fit, plan, MFMC, evaluate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import rbms

DT = 0.05
MAX_SPEED = 8.0
HORIZON = 100


def wrap(theta):
    """The angle in [-pi, pi)."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi


class PendulumModel(rbms.ModelClass):
    """Gym's pendulum with unknown gravity and torque gain; the angle it
    predicts is left unwrapped (the planner wraps it)."""

    name = "pendulum"
    params = [rbms.Param("gravity", 5.0, 25.0), rbms.Param("gain", 1.0, 5.0)]

    def predict(self, theta, states, actions):
        omega = np.clip(
            states[:, 1] + DT * (theta[0] * np.sin(states[:, 0]) + theta[1] * actions),
            -MAX_SPEED,
            MAX_SPEED,
        )
        return np.stack([states[:, 0] + DT * omega, omega], axis=1)


def true_step(state, action_value, rng):
    """The same form at gravity 15, gain 3, with a little speed noise; it
    logs the angle wrapped, as Gymnasium does."""
    omega = state[1] + DT * (15.0 * np.sin(state[0]) + 3.0 * action_value) + rng.normal(0.0, 0.01)
    omega = np.clip(omega, -MAX_SPEED, MAX_SPEED)
    return np.array([wrap(state[0] + DT * omega), omega])


def reward(states):
    return -(wrap(states[:, 0]) ** 2 + 0.1 * states[:, 1] ** 2)


def task(periodic=("theta",)) -> rbms.Task:
    return rbms.Task(
        state_names=["theta", "omega"],
        low=[-np.pi, -MAX_SPEED],
        high=[np.pi, MAX_SPEED],
        action_values=[-2.0, 0.0, 2.0],
        horizon=HORIZON,
        reward=reward,
        is_terminal=lambda s: np.zeros(len(s), dtype=bool),
        # Hanging down, nearly at rest: the swing-up must cross the cut at
        # theta = -pi = pi.
        start_states=np.array([[-np.pi, 0.0], [np.pi - 0.1, 0.3], [-np.pi + 0.2, -0.2]]),
        reward_range=(-(np.pi**2) - 0.1 * MAX_SPEED**2, 0.0),
        periodic=list(periodic),
    )


def domain(t=None) -> rbms.Domain:
    return rbms.Domain.custom(
        t if t is not None else task(), PendulumModel(), grid=[61, 41], true_step=true_step, name="pendulum"
    )


@pytest.fixture(scope="module")
def pendulum():
    return domain()


@pytest.fixture(scope="module")
def pendulum_data(pendulum):
    return pendulum.collect(40, seed=0)


def test_the_domain_reports_its_periodic_dimensions(pendulum):
    assert pendulum.periodic == ["theta"]
    assert domain(task(periodic=())).periodic == []


def test_a_periodic_pendulum_swings_up_end_to_end(pendulum, pendulum_data):
    """ML recovers the class's constants from random-torque data, and its
    plan, made on a circle cut at the bottom, swings the pendulum up and
    holds it: the true return beats hanging (about -pi^2 a step) by far,
    and beats by far the same task with the angle on a line, whose planner
    clamps every swing through the bottom (-293 against -747 on these
    seeds). MFMC rates the plan from the same data, and a short RBMS search
    runs on the same domain."""
    ml = rbms.fit(pendulum, pendulum_data, method="ml")
    assert ml.theta["gravity"] == pytest.approx(15.0, rel=0.02)
    assert ml.theta["gain"] == pytest.approx(3.0, rel=0.05)
    planned = pendulum.evaluate(ml, rollouts=6, seed=2)
    assert planned.mean > -0.35 * np.pi**2 * HORIZON
    on_a_line = domain(task(periodic=()))
    clamped = on_a_line.evaluate(rbms.fit(on_a_line, pendulum_data, method="ml"), rollouts=6, seed=2)
    assert planned.mean > clamped.mean + 200.0
    estimate = rbms.mfmc(pendulum, pendulum_data, ml, episodes_p=5, seed=3, on_exhausted="pessimistic")
    assert np.isfinite(estimate.mean)
    fit = rbms.fit(pendulum, pendulum_data, method="rbms", budget=4, restarts=0, accept="always")
    assert set(fit.theta) == {"gravity", "gain"}


def test_logged_angles_need_not_be_wrapped(pendulum, pendulum_data):
    """The same transitions logged with the angle whole turns away give the
    same fit and the same MFMC estimate, bit for bit: every comparison
    wraps the angle first (the kd-trees, the planner, the lookahead)."""
    a = pendulum_data.to_arrays()
    turns = np.random.default_rng(5).integers(-3, 4, size=len(a["observations"]))
    unwrapped = dict(a)
    for key in ("observations", "next_observations"):
        shifted = a[key].copy()
        shifted[:, 0] += 2.0 * np.pi * turns
        unwrapped[key] = shifted
    moved = rbms.Dataset.from_arrays(
        unwrapped["observations"],
        unwrapped["actions"],
        unwrapped["rewards"],
        unwrapped["next_observations"],
        unwrapped["terminated"],
        unwrapped["truncated"],
        episode_ids=unwrapped["episode_ids"],
    )
    ml = rbms.fit(pendulum, pendulum_data, method="ml")
    args = dict(episodes_p=5, seed=3, on_exhausted="pessimistic")
    on_wrapped = rbms.mfmc(pendulum, pendulum_data, ml, **args)
    on_unwrapped = rbms.mfmc(pendulum, moved, ml, **args)
    np.testing.assert_array_equal(on_unwrapped.returns, on_wrapped.returns)


@pytest.mark.parametrize(
    "periodic, message",
    [
        (["phi"], "task.periodic: `phi` is not a state name"),
        (["theta", "theta"], "task.periodic: `theta` appears twice"),
        ("theta", "task.periodic must be a sequence of state names, not one string"),
        ([0], "task.periodic must be a sequence of state names"),
    ],
)
def test_a_bad_periodic_declaration_names_the_field(periodic, message):
    t = dataclasses.replace(task(), periodic=periodic)
    with pytest.raises(ValueError, match=message):
        domain(t)
