"""The Gymnasium environments over the built-in domains' true systems, and
the basic properties of a built-in `rbms.Domain`."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import rbms  # noqa: E402
from rbms.envs import ENVS  # noqa: E402

IDS = ["rbms/MountainCar-v0", "rbms/CartPoleWind-v0", "rbms/HydroCartPole-v0"]


def _rollout(env, seed, steps, action_seed=None):
    """Observations, rewards and flags of a seeded random-action rollout
    of at most `steps` steps (stops at the end of the episode); the actions
    are drawn from `action_seed` (default: `seed`)."""
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed if action_seed is None else action_seed)
    observations, rewards, flags = [np.array(obs, copy=True)], [], []
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        observations.append(np.array(obs, copy=True))
        rewards.append(reward)
        flags.append((terminated, truncated))
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), flags


def test_registered_ids():
    """Importing rbms registers exactly the three documented ids, each
    mapped to its built-in domain."""
    assert sorted(ENVS) == sorted(IDS)
    assert set(ENVS.values()) == set(rbms.domains())
    for env_id in IDS:
        assert env_id in gym.registry


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_passes(env_id):
    """Gymnasium's own environment checker accepts every registered
    environment (spaces, reset/step signatures, seeding determinism)."""
    env = gym.make(env_id)
    with warnings.catch_warnings():
        # The observation Box is unbounded on purpose (a falling pole
        # leaves the planner's box); the checker only warns about that.
        warnings.simplefilter("ignore", UserWarning)
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_spaces_match_domain(env_id):
    """The action space has one action per domain action value and the
    observation space has the domain's state dimension; observations lie in
    the observation space."""
    env = gym.make(env_id)
    domain = rbms.Domain(ENVS[env_id])
    assert env.action_space.n == len(domain.action_values)
    assert env.observation_space.shape == (len(domain.state_names),)
    obs, info = env.reset(seed=0)
    assert isinstance(info, dict)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float64
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_trajectory(env_id):
    """reset(seed=s) plus the same actions reproduces the trajectory
    exactly, on a fresh environment too; another environment seed with the
    same actions gives another trajectory (start state or noise differ)."""
    a = _rollout(gym.make(env_id), seed=7, steps=60)
    b = _rollout(gym.make(env_id), seed=7, steps=60)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2] == b[2]
    env = gym.make(env_id)
    again = _rollout(env, seed=7, steps=60)
    np.testing.assert_array_equal(again[0], a[0])
    other = _rollout(env, seed=8, steps=60, action_seed=7)
    n = min(len(other[0]), len(a[0]))
    assert not np.array_equal(other[0][:n], a[0][:n]), "the seed does not change the trajectory"


@pytest.mark.parametrize("env_id", IDS)
def test_random_episode_ends_by_termination_or_horizon(env_id):
    """A random-action episode ends with exactly one of terminated /
    truncated; truncation happens exactly at the domain's horizon and never
    before, termination no later than the horizon."""
    env = gym.make(env_id)
    horizon = rbms.Domain(ENVS[env_id]).horizon
    _, rewards, flags = _rollout(env, seed=3, steps=horizon + 10)
    steps = len(flags)
    assert steps <= horizon
    assert all(not t and not u for t, u in flags[:-1])
    terminated, truncated = flags[-1]
    assert terminated != truncated
    if truncated:
        assert steps == horizon
    assert np.all(np.isfinite(rewards))


def test_short_horizon_setting_truncates_there():
    """A domain setting passed through gym.make reaches the environment: a
    mountain car with horizon=25 is truncated after exactly 25 random steps
    (the car cannot reach the goal that fast), with reward -1 per step."""
    env = gym.make("rbms/MountainCar-v0", horizon=25)
    _, rewards, flags = _rollout(env, seed=0, steps=100)
    assert len(flags) == 25
    assert flags[-1] == (False, True)
    np.testing.assert_array_equal(rewards, -1.0)


def test_random_cart_pole_falls():
    """Random pushes make the pole fall: the episode is terminated, not
    truncated, well before the 500-step horizon."""
    env = rbms.make_env("cart-pole")
    _, _, flags = _rollout(env, seed=3, steps=500)
    assert flags[-1] == (True, False)
    assert len(flags) < 500


def test_make_env_matches_gym_make():
    """rbms.make_env(name, **settings) is the same system as
    gym.make(id, **settings): the same seeded trajectory."""
    a = _rollout(rbms.make_env("hydro-cart-pole", horizon=40), seed=5, steps=40)
    b = _rollout(gym.make("rbms/HydroCartPole-v0", horizon=40), seed=5, steps=40)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_step_rejects_bad_action():
    """An action index outside the action space is a ValueError, not a
    silent clamp."""
    env = rbms.make_env("mountain-car")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(2)
    # Not silently truncated or coerced either: a float, a string, an array.
    for bad in (1.7, "1", np.array([1]), -1):
        with pytest.raises(ValueError, match="not in the action space"):
            env.step(bad)
    env.step(np.int64(1))  # a numpy integer is an action


def test_a_step_after_the_episode_ended_is_an_error():
    """After `terminated` or `truncated` the episode is over: another step
    says to reset, and a reset starts a fresh episode."""
    env = gym.make("rbms/MountainCar-v0", horizon=5)
    env.reset(seed=0)
    flags = [env.step(0)[2:4] for _ in range(5)]
    assert flags[-1] == (False, True)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)
    env.reset(seed=1)
    env.step(0)


def test_domain_properties():
    """A built-in domain reports its documented shape: the three domains,
    the mountain car's state names, box, action values, horizon, model
    class and parameter boxes, and settings that echo what was passed."""
    assert rbms.domains() == ["mountain-car", "cart-pole", "hydro-cart-pole"]
    d = rbms.Domain("mountain-car", rock=0.005, grid_x=150, grid_v=75, horizon=321)
    assert d.name == "mountain-car"
    assert d.state_names == ["x", "v"]
    assert d.settings["rock"] == 0.005
    assert (d.settings["grid_x"], d.settings["grid_v"]) == (150, 75)
    assert d.horizon == 321
    assert d.action_values == [-0.001, 0.001]
    assert d.model_class == "standard-mountain-car"
    assert [p.name for p in d.params] == ["theta1", "theta2"]
    for p in d.params:
        assert isinstance(p, rbms.Param) and p.lo < p.hi and p.log is False
    np.testing.assert_allclose(d.high, [0.6, 0.07])
    assert np.all(d.low < d.high)
    assert d.has_true_system
    # Settings round-trip: a domain rebuilt from another's settings is the same.
    e = rbms.Domain("mountain-car", **d.settings)
    assert e.settings == d.settings
    assert rbms.Domain("mountain-car").settings["rock"] == 0.0
