"""ML vs RBMS with a model class written in numpy, on data held in arrays.

The true car has a rock that slows it at x = 0.25 (rock=0.005); the model
class below is the standard mountain car, which has none. ML fits the
gravity term to all the logged data and its policy never reaches the goal;
RBMS picks the parameters whose planned policy MFMC scores best.
"""

import numpy as np

import rbms

#: The left wall of the two-valley track.
X_MIN = -1.2 - 2 * np.pi / 3


class MountainCar(rbms.ModelClass):
    """x'' = a + theta1 * cos(theta2 * x), with the speed clipped."""

    name = "my-mountain-car"
    params = [rbms.Param("theta1", -0.03, 0.0), rbms.Param("theta2", 1.0, 5.0)]

    def predict(self, theta, states, actions):
        x, v = states[:, 0], states[:, 1]
        v = np.clip(v + actions + theta[0] * np.cos(theta[1] * x), -0.07, 0.07)
        x = x + v
        wall = x <= X_MIN
        v = np.where(wall, np.maximum(v, 0.0), v)
        x = np.clip(x, X_MIN, 0.6)
        return np.stack([x, v], axis=1)


# Logged data as plain arrays (here from the simulator; on a rig, your logs).
simulator = rbms.Domain("mountain-car", rock=0.005)
arrays = simulator.collect(episodes=2500, seed=1).to_arrays()
data = rbms.Dataset.from_arrays(
    arrays["observations"],
    arrays["actions"],
    arrays["rewards"],
    arrays["next_observations"],
    arrays["terminated"],
    arrays["truncated"],
)

domain = rbms.Domain("mountain-car", model_class=MountainCar(), rock=0.005)
# ML and RBMS over one ML fit (RBMS starts from it and compares with it).
for method, fit in rbms.fit_methods(domain, data, ["ml", "rbms"], seed=1).items():
    estimate = rbms.mfmc(domain, data, fit)
    true = domain.evaluate(fit)  # possible here: the simulator is the true system
    print(
        f"{method:4}  theta1 = {fit.theta['theta1']:+.5f}  theta2 = {fit.theta['theta2']:.3f}  "
        f"MFMC {estimate.mean:7.1f}  true return {true.mean:7.1f} ± {true.stderr:.1f}"
    )
