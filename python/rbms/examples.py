"""Model classes written in numpy, as a user would: the documentation's
and the tests' worked examples."""

from __future__ import annotations

import math

import numpy as np

from . import ModelClass, Param, PolicyClass

#: The two-valley mountain car's left wall (one period of sin(3x) left of
#: the standard car's).
X_MIN = -1.2 - 2 * math.pi / 3


class MountainCarModel(ModelClass):
    """The standard mountain car with an unknown gravity term
    ``theta1 * cos(theta2 * x)``: the built-in ``standard-mountain-car``
    class, in numpy."""

    name = "numpy-mountain-car"
    params = [Param("theta1", -0.03, 0.0), Param("theta2", 1.0, 5.0)]

    def __init__(self, max_speed: float = 0.07, x_min: float = X_MIN, x_max: float = 0.6):
        self.max_speed, self.x_min, self.x_max = max_speed, x_min, x_max

    def predict(self, theta, states, actions):
        x, v = states[:, 0], states[:, 1]
        v2 = np.clip(v + actions + theta[0] * np.cos(theta[1] * x), -self.max_speed, self.max_speed)
        x2 = x + v2
        wall = x2 <= self.x_min
        v2 = np.where(wall, np.maximum(v2, 0.0), v2)
        x2 = np.where(wall, self.x_min, np.where(x2 > self.x_max, self.x_max, x2))
        return np.stack([x2, v2], axis=1)


class SwitchingLinePolicy(PolicyClass):
    """Mountain car's energy-pumping rule: push right when
    ``v > slope * (x - offset)`` (the line clipped to the speed limit),
    else left; a state on the line pushes left. The built-in
    ``switching-line`` policy class, in numpy, with the same boxes."""

    name = "numpy-switching-line"

    def __init__(self, max_speed: float = 0.07, x_min: float = X_MIN, x_max: float = 0.6):
        slope = 8.0 * max_speed / (x_max - x_min)
        self.params = [Param("offset", x_min, x_max), Param("slope", -slope, slope)]
        self.max_speed = max_speed

    def act(self, theta, states):
        line = np.clip(theta[1] * (states[:, 0] - theta[0]), -self.max_speed, self.max_speed)
        return (states[:, 1] > line).astype(np.int64)
