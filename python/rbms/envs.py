"""Gymnasium environments over the built-in domains' true systems.

Registered on import of :mod:`rbms` (when Gymnasium is installed) as
``rbms/MountainCar-v0``, ``rbms/CartPoleWind-v0`` and
``rbms/HydroCartPole-v0``. Observations are the observed state (hidden
fluid state stays hidden), actions are indices into the domain's action
values, the reward of a step is ``R(s)`` of the state it leaves, and an
episode is truncated at the domain's horizon.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional, Union

import gymnasium as gym
import numpy as np

from ._native import Domain

if TYPE_CHECKING:
    from typing_extensions import Unpack

    from ._native import DomainName, DomainSettings

#: Environment id -> built-in domain name.
ENVS = {
    "rbms/MountainCar-v0": "mountain-car",
    "rbms/CartPoleWind-v0": "cart-pole",
    "rbms/HydroCartPole-v0": "hydro-cart-pole",
}


class RbmsEnv(gym.Env):
    """A built-in domain's true system as a Gymnasium environment."""

    metadata = {"render_modes": []}

    def __init__(self, domain: Union[DomainName, Domain] = "mountain-car", **settings: Unpack[DomainSettings]):
        self.domain = domain if isinstance(domain, Domain) else Domain(domain, **settings)
        self._simulation = self.domain.simulation()
        # The observed state can leave the planner's box (a falling pole),
        # so the space is unbounded; the box is on `state_low/high`.
        d = len(self.domain.state_names)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(d,), dtype=np.float64)
        self.action_space = gym.spaces.Discrete(len(self.domain.action_values))
        self.state_low = self.domain.low
        self.state_high = self.domain.high

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        stream = int(self.np_random.integers(0, 2**63 - 1))
        return self._simulation.reset(stream), {}

    def step(self, action):
        # Strict, as Gymnasium's `Discrete` is: 1.7 or "1" is a bug in the
        # agent, not action 1.
        if not self.action_space.contains(action):
            raise ValueError(
                f"action {action!r} is not in the action space: an integer from 0 to {self.action_space.n - 1}"
            )
        observation, reward, terminated, truncated = self._simulation.step(int(action))
        return observation, float(reward), bool(terminated), bool(truncated), {}


def register_envs() -> None:
    """Register the built-in environments with Gymnasium (idempotent)."""
    for env_id, name in ENVS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="rbms.envs:RbmsEnv", kwargs={"domain": name})
