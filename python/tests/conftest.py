"""Shared small fixtures for the rbms Python tests.

Everything here is deliberately small (tens of episodes, the coarse
150 x 75 mountain-car planner grid) so the whole suite stays fast on two
cores; the one test that needs more data builds it itself.
"""

from __future__ import annotations

import numpy as np
import pytest

import rbms
from rbms.examples import MountainCarModel

#: A coarse mountain-car planner grid: 150 x 75 nodes instead of 500 x 250.
COARSE = {"grid_x": 150, "grid_v": 75}

#: The rocky mountain car of the paper's example, on the coarse grid.
CAR = {"rock": 0.005, **COARSE}

#: The columns `Dataset.from_arrays` takes, in `to_arrays` names.
COLUMNS = ("observations", "actions", "rewards", "next_observations", "terminated", "truncated")

#: Every column `Dataset.to_arrays` returns.
ALL_COLUMNS = COLUMNS + ("episode_ids", "steps")


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: a test allowed tens of seconds (still run by default)")


def assert_arrays_equal(got: dict, want: dict, keys=ALL_COLUMNS) -> None:
    """Every column in ``keys`` equal, exactly, with the same dtype kind."""
    for k in keys:
        a, b = np.asarray(got[k]), np.asarray(want[k])
        assert a.shape == b.shape, f"{k}: shape {a.shape} != {b.shape}"
        assert a.dtype.kind == b.dtype.kind, f"{k}: dtype {a.dtype} != {b.dtype}"
        np.testing.assert_array_equal(a, b, err_msg=k)


@pytest.fixture(scope="session")
def car() -> rbms.Domain:
    """The built-in rocky mountain car on the coarse grid."""
    return rbms.Domain("mountain-car", **CAR)


@pytest.fixture(scope="session")
def car_data(car) -> rbms.Dataset:
    """30 behaviour-policy episodes of the rocky mountain car."""
    return car.collect(30, seed=1)


@pytest.fixture
def numpy_car() -> rbms.Domain:
    """A fresh mountain car with the numpy model class (fresh, so its
    callback counters start at zero)."""
    return rbms.Domain("mountain-car", model_class=MountainCarModel(), **CAR)


# A 2-D toy task written in numpy: a point mass on a line pushed by +-1,
# reward -1 per step until it leaves |x| < 1. The model class knows the
# structure and has one unknown gain; the true system's gain is 0.8 with a
# little velocity noise.

DT = 0.1
TRUE_GAIN = 0.8
POINT_HORIZON = 40


class PointMass(rbms.ModelClass):
    """x' = x + v' dt, v' = clip(v + gain * a * dt, -1, 1)."""

    name = "point-mass"
    params = [rbms.Param("gain", 0.1, 3.0)]

    def predict(self, theta, states, actions):
        v = np.clip(states[:, 1] + theta[0] * actions * DT, -1.0, 1.0)
        return np.stack([states[:, 0] + v * DT, v], axis=1)


def point_reward(states):
    return np.full(len(states), -1.0)


def point_is_terminal(states):
    return np.abs(states[:, 0]) >= 1.0


def point_true_step(state, action_value, rng):
    v = np.clip(state[1] + TRUE_GAIN * action_value * DT + rng.normal(0.0, 0.01), -1.0, 1.0)
    return np.array([state[0] + v * DT, v])


def point_task() -> rbms.Task:
    return rbms.Task(
        state_names=["x", "v"],
        low=[-1.0, -1.0],
        high=[1.0, 1.0],
        action_values=[-1.0, 1.0],
        horizon=POINT_HORIZON,
        reward=point_reward,
        is_terminal=point_is_terminal,
        start_states=np.array([[0.0, 0.0], [0.2, 0.0], [-0.2, 0.0]]),
    )


def point_domain(true_step=point_true_step, model_class=None) -> rbms.Domain:
    return rbms.Domain.custom(
        point_task(),
        model_class if model_class is not None else PointMass(),
        grid=[41, 41],
        true_step=true_step,
        name="point-mass",
    )
