"""The battery's systems: a Gymnasium or MuJoCo environment as the truth,
the task rbms plans for, and the model classes fitted to its logs.

One table (:data:`SYSTEMS`), one :class:`System` per environment. Every
model class is numpy, written the way an engineer would write it from the
environment's documentation: one class holds the environment's own
equations with a few constants unknown (it contains the truth, and
:attr:`ModelSpec.truth` reads the true constants off the environment), the
others make a mistake engineers really make (a small-angle linearisation,
a point-mass pole, a missing term, no damping).

Nothing here imports Gymnasium or MuJoCo at import time: environments are
made by :func:`make_env` when a battery runs.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Optional, Sequence, Tuple

import numpy as np

import rbms

Truth = Callable[[Any], Dict[str, float]]


def wrap(angle):
    """An angle in [-pi, pi)."""
    return (np.asarray(angle) + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class ModelSpec:
    """A model class of a system: ``truth(env)`` gives the true constants
    when the class contains the truth (None when it does not); ``mistake``
    says what is wrong with it (empty when nothing is)."""

    model: rbms.ModelClass
    truth: Optional[Truth] = None
    mistake: str = ""


@dataclass(frozen=True)
class System:
    """A third-party system as the truth, and the task rbms plans for.

    ``set_state(env, s)`` puts the unwrapped environment in model state
    ``s``; ``get_state(env)`` reads it back in the model's coordinates.
    Discrete environments take the action's index, continuous ones its
    value as a one-element array. Logged episodes start at
    ``data_start(rng)`` and last ``data_steps`` steps unless they end in a
    terminal state; evaluation and MFMC episodes start at the
    ``task_starts`` rows and last ``horizon`` steps.
    """

    name: str
    env_id: str
    needs: Tuple[str, ...]
    state_names: Sequence[str]
    low: Sequence[float]
    high: Sequence[float]
    action_values: Sequence[float]
    discrete: bool
    set_state: Callable[[Any, np.ndarray], None]
    get_state: Callable[[Any], np.ndarray]
    reward: Callable[[np.ndarray], np.ndarray]
    is_terminal: Callable[[np.ndarray], np.ndarray]
    horizon: int
    return_range: Tuple[float, float]
    task_starts: Callable[[], np.ndarray]
    data_start: Callable[[np.random.Generator], np.ndarray]
    data_steps: int
    grids: Dict[str, Sequence[int]]
    classes: Dict[str, ModelSpec]
    rollouts: int = 64
    env_kwargs: Dict[str, Any] = field(default_factory=dict)
    #: State dimensions that are angles (a circle to MFMC and the planner).
    periodic: Tuple[str, ...] = ()
    #: The logging controller: the index of the action it takes in state
    #: ``s``, drawing what it needs from ``rng``; None logs uniformly random
    #: actions.
    data_policy: Optional[Callable[[np.ndarray, np.random.Generator], int]] = None

    def gym_action(self, index: int):
        if self.discrete:
            return int(index)
        return np.array([self.action_values[index]], dtype=np.float64)


def make_env(system: System):
    """A fresh unwrapped environment of ``system`` (imports Gymnasium)."""
    import gymnasium as gym

    env = gym.make(system.env_id, **system.env_kwargs).unwrapped
    env.reset(seed=0)
    return env


def _uniform_starts(lo, hi, count=64, seed=20130506):
    """``count`` start states uniform in the box [lo, hi], the same every run."""
    return lambda: np.random.default_rng(seed).uniform(lo, hi, size=(count, len(lo)))


def _uniform(lo, hi):
    return lambda rng: rng.uniform(lo, hi)


def _sloppy(controller: Callable[[np.ndarray], int], actions: int, random_share: float = 0.3):
    """A poor hand controller, as a rig's logs come from: ``controller``'s
    action, but a uniformly random one in ``random_share`` of the steps."""
    def policy(s: np.ndarray, rng: np.random.Generator) -> int:
        if rng.random() < random_share:
            return int(rng.integers(actions))
        return controller(s)
    return policy


def _nearest(values: Sequence[float], u: float) -> int:
    """The index of the action value nearest to ``u``."""
    return int(np.argmin(np.abs(np.asarray(values) - u)))


# ---------------------------------------------------------------- Pendulum-v1


class PendulumGymForm(rbms.ModelClass):
    """Gym's own equations with the gravity and torque gains unknown:
    thetadot' = clip(thetadot + a sin(theta) + b u, -8, 8),
    theta' = wrap(theta + 0.05 thetadot')."""

    name = "pendulum-gym-form"
    params = [rbms.Param("a", 0.0, 2.0), rbms.Param("b", 0.0, 0.5)]

    def predict(self, theta, states, actions):
        th, thd = states[:, 0], states[:, 1]
        thd2 = np.clip(thd + theta[0] * np.sin(th) + theta[1] * actions, -8.0, 8.0)
        return np.stack([wrap(th + 0.05 * thd2), thd2], axis=1)


class PendulumSmallAngle(rbms.ModelClass):
    """The small-angle linearisation with a damping term and no speed
    limit: thetadot' = thetadot + a theta + b u - c thetadot."""

    name = "pendulum-small-angle"
    params = [rbms.Param("a", 0.0, 2.0), rbms.Param("b", 0.0, 0.5), rbms.Param("c", 0.0, 0.5)]

    def predict(self, theta, states, actions):
        th, thd = states[:, 0], states[:, 1]
        thd2 = thd + theta[0] * th + theta[1] * actions - theta[2] * thd
        return np.stack([wrap(th + 0.05 * thd2), thd2], axis=1)


def _pendulum_truth(env):
    # thetadot' = thetadot + (3 g / (2 l) sin(theta) + 3 / (m l^2) u) dt
    return {"a": 3 * env.g / (2 * env.l) * env.dt, "b": 3 / (env.m * env.l**2) * env.dt}


def _pendulum_set(env, s):
    env.state = np.array([s[0], s[1]], dtype=np.float64)


def _pendulum_get(env):
    return np.array([wrap(env.state[0]), env.state[1]], dtype=np.float64)


PENDULUM = System(
    name="pendulum",
    env_id="Pendulum-v1",
    needs=("gymnasium",),
    state_names=["theta", "thetadot"],
    low=[-math.pi, -8.0],
    high=[math.pi, 8.0],
    action_values=[-2.0, -1.0, 0.0, 1.0, 2.0],
    discrete=False,
    set_state=_pendulum_set,
    get_state=_pendulum_get,
    reward=lambda s: -(s[:, 0] ** 2 + 0.1 * s[:, 1] ** 2),
    is_terminal=lambda s: np.zeros(len(s), dtype=bool),
    horizon=200,
    return_range=(-200 * (math.pi**2 + 6.4), 0.0),
    task_starts=_uniform_starts([-math.pi, -1.0], [math.pi, 1.0]),
    data_start=_uniform([-math.pi, -1.0], [math.pi, 1.0]),
    data_steps=200,
    grids={"quick": [81, 81], "full": [81, 81]},
    classes={
        "gym-form": ModelSpec(PendulumGymForm(), truth=_pendulum_truth),
        "small-angle": ModelSpec(PendulumSmallAngle(), mistake="sin(theta) ~ theta, no speed limit, a damping term"),
    },
    periodic=("theta",),
)


def _pendulum_swing_up(s: np.ndarray) -> int:
    """A hand-tuned swing-up: full torque along the swing until near the
    top, then a PD hold (theta = 0 is upright)."""
    theta, thetadot = s
    u = -(8.0 * theta + 1.5 * thetadot) if abs(theta) < 0.6 else math.copysign(2.0, thetadot)
    return _nearest(PENDULUM.action_values, float(np.clip(u, -2.0, 2.0)))


#: The pendulum logged by that swing-up, sloppily: the logs visit the
#: upright, which random torques rarely do.
PENDULUM_CONTROLLER_LOGS = dataclasses.replace(
    PENDULUM, name="pendulum-controller-logs",
    data_policy=_sloppy(_pendulum_swing_up, len(PENDULUM.action_values)))


# ---------------------------------------------------------------- CartPole-v1

CARTPOLE_THETA_LIMIT = 12 * 2 * math.pi / 360


class CartPoleTextbook(rbms.ModelClass):
    """Gym's cart-pole (Florian's equations, Euler steps of 0.02 s) with
    the pole's mass, half-length and the push force unknown; the cart's
    mass (1 kg) is known. ``inertia_factor`` is the 4/3 of a uniform rod
    about its end; 1 makes the pole a point mass at its tip's half-length
    (the textbook simplification)."""

    params = [rbms.Param("masspole", 0.01, 0.5), rbms.Param("length", 0.1, 1.5), rbms.Param("force", 2.0, 20.0)]

    def __init__(self, inertia_factor: float = 4.0 / 3.0):
        self.inertia_factor = inertia_factor
        self.name = "cartpole-rod" if inertia_factor == 4.0 / 3.0 else "cartpole-point-mass"

    def predict(self, theta, states, actions):
        masspole, length, force_mag = theta
        x, xd, th, thd = states.T
        total = 1.0 + masspole
        force = force_mag * actions
        cos, sin = np.cos(th), np.sin(th)
        temp = (force + masspole * length * thd**2 * sin) / total
        thacc = (9.8 * sin - cos * temp) / (length * (self.inertia_factor - masspole * cos**2 / total))
        xacc = temp - masspole * length * thacc * cos / total
        return np.stack([x + 0.02 * xd, xd + 0.02 * xacc, th + 0.02 * thd, thd + 0.02 * thacc], axis=1)


class CartPoleSmallAngle(rbms.ModelClass):
    """Gym's cart-pole linearised about the upright, as a controls
    engineer writes it: sin(theta) ~ theta, cos(theta) ~ 1 and no
    thetadot^2 term; the same three unknowns as :class:`CartPoleTextbook`.
    Unlike the point-mass pole (its free length absorbs the 4/3), no
    choice of constants makes it the truth."""

    params = CartPoleTextbook.params
    name = "cartpole-small-angle"

    def predict(self, theta, states, actions):
        masspole, length, force_mag = theta
        x, xd, th, thd = states.T
        total = 1.0 + masspole
        temp = force_mag * actions / total
        thacc = (9.8 * th - temp) / (length * (4.0 / 3.0 - masspole / total))
        xacc = temp - masspole * length * thacc / total
        return np.stack([x + 0.02 * xd, xd + 0.02 * xacc, th + 0.02 * thd, thd + 0.02 * thacc], axis=1)


def _cartpole_truth(env):
    return {"masspole": env.masspole, "length": env.length, "force": env.force_mag}


def _cartpole_set(env, s):
    env.state = np.array(s, dtype=np.float64)
    # Gym counts steps past a fall to warn about them; every step here is
    # from a state the battery chose, so none is past a fall.
    env.steps_beyond_terminated = None


def _cartpole_terminal(s):
    return (np.abs(s[:, 0]) > 2.4) | (np.abs(s[:, 2]) > CARTPOLE_THETA_LIMIT)


CARTPOLE = System(
    name="cartpole",
    env_id="CartPole-v1",
    needs=("gymnasium",),
    state_names=["x", "xdot", "theta", "thetadot"],
    low=[-2.4, -3.0, -CARTPOLE_THETA_LIMIT, -3.5],
    high=[2.4, 3.0, CARTPOLE_THETA_LIMIT, 3.5],
    action_values=[-1.0, 1.0],
    discrete=True,
    set_state=_cartpole_set,
    get_state=lambda env: np.array(env.state, dtype=np.float64),
    reward=lambda s: np.ones(len(s)),
    is_terminal=_cartpole_terminal,
    horizon=200,
    return_range=(0.0, 200.0),
    task_starts=_uniform_starts([-0.05] * 4, [0.05] * 4),
    data_start=_uniform([-0.05] * 4, [0.05] * 4),
    data_steps=200,
    grids={"quick": [5, 9, 13, 13], "full": [9, 15, 21, 21]},
    classes={
        "rod": ModelSpec(CartPoleTextbook(), truth=_cartpole_truth),
        # A point-mass pole (1 for 4/3) is the textbook mistake, but not a wrong class here: its free
        # mass, length and force absorb the 4/3 (ML finds length 2/3 and reproduces every step).
        "point-mass": ModelSpec(CartPoleTextbook(inertia_factor=1.0)),
        "small-angle": ModelSpec(CartPoleSmallAngle(), mistake="linearised: sin(theta) ~ theta, cos(theta) ~ 1, no thetadot^2"),
    },
)


# -------------------------------------------------------------- MountainCar-v0


class MountainCarGymForm(rbms.ModelClass):
    """Gym's car with the engine force and gravity unknown:
    v' = clip(v + force a - gravity cos(3 x), -0.07, 0.07), x' = x + v',
    stopped at the left wall."""

    name = "mountain-car-gym-form"
    params = [rbms.Param("force", 0.0002, 0.003), rbms.Param("gravity", 0.0005, 0.005)]

    def hill(self, theta, x):
        return -theta[1] * np.cos(3 * x)

    def predict(self, theta, states, actions):
        x, v = states[:, 0], states[:, 1]
        v2 = np.clip(v + theta[0] * actions + self.hill(theta, x), -0.07, 0.07)
        x2 = np.clip(x + v2, -1.2, 0.6)
        v2 = np.where((x2 <= -1.2) & (v2 < 0), 0.0, v2)
        return np.stack([x2, v2], axis=1)


class MountainCarLinearHill(MountainCarGymForm):
    """The hill's slope linearised about the valley floor (x = -pi/6):
    gravity's pull is ``-k (x + pi/6)``, a spring, not ``-g cos(3 x)``."""

    name = "mountain-car-linear-hill"
    params = [rbms.Param("force", 0.0002, 0.003), rbms.Param("k", 0.001, 0.02)]

    def hill(self, theta, x):
        return -theta[1] * (x + math.pi / 6)


def _mountain_car_truth(env):
    return {"force": env.force, "gravity": env.gravity}


def _mountain_car_set(env, s):
    env.state = np.array(s, dtype=np.float64)


#: The task's start box: at rest in the valley.
MOUNTAIN_CAR_STARTS = ([-0.6, 0.0], [-0.4, 0.0])


MOUNTAIN_CAR = System(
    name="mountain-car",
    env_id="MountainCar-v0",
    needs=("gymnasium",),
    state_names=["x", "v"],
    low=[-1.2, -0.07],
    high=[0.6, 0.07],
    action_values=[-1.0, 0.0, 1.0],
    discrete=True,
    set_state=_mountain_car_set,
    get_state=lambda env: np.array(env.state, dtype=np.float64),
    reward=lambda s: -np.ones(len(s)),
    is_terminal=lambda s: (s[:, 0] >= 0.5) & (s[:, 1] >= 0.0),
    horizon=200,
    return_range=(-200.0, 0.0),
    task_starts=_uniform_starts(*MOUNTAIN_CAR_STARTS),
    data_start=_uniform([-1.2, -0.07], [0.6, 0.07]),
    data_steps=200,
    grids={"quick": [101, 101], "full": [151, 151]},
    classes={
        "gym-form": ModelSpec(MountainCarGymForm(), truth=_mountain_car_truth),
        "linear-hill": ModelSpec(MountainCarLinearHill(), mistake="the hill a spring about its floor"),
    },
)


#: Mountain car logged from the task's starts by the textbook pump
#: (push along the velocity), sloppily.
MOUNTAIN_CAR_CONTROLLER_LOGS = dataclasses.replace(
    MOUNTAIN_CAR, name="mountain-car-controller-logs", data_start=_uniform(*MOUNTAIN_CAR_STARTS),
    data_policy=_sloppy(lambda s: 2 if s[1] >= 0.0 else 0, len(MOUNTAIN_CAR.action_values)))


# ----------------------------------------------------------------- Acrobot-v1


class AcrobotGymForm(rbms.ModelClass):
    """Gym's acrobot (one RK4 step of 0.2 s, angles wrapped, speeds
    bounded) with the second link's mass and the links' moment of inertia
    unknown. ``book=False`` is the NIPS paper's equations, which drop the
    ``m2 l1 lc2 dtheta1^2 sin(theta2)`` term of the second joint."""

    params = [rbms.Param("m2", 0.5, 2.0), rbms.Param("moi", 0.25, 2.0)]

    def __init__(self, book: bool = True):
        self.book = book
        self.name = "acrobot-book" if book else "acrobot-nips"

    def _derivs(self, theta, s, torque):
        m1, m2, l1, lc1, lc2, g = 1.0, theta[0], 1.0, 0.5, 0.5, 9.8
        i1 = i2 = theta[1]
        t1, t2, dt1, dt2 = s.T
        d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * np.cos(t2)) + i1 + i2
        d2 = m2 * (lc2**2 + l1 * lc2 * np.cos(t2)) + i2
        phi2 = m2 * lc2 * g * np.cos(t1 + t2 - math.pi / 2)
        phi1 = (-m2 * l1 * lc2 * dt2**2 * np.sin(t2) - 2 * m2 * l1 * lc2 * dt2 * dt1 * np.sin(t2)
                + (m1 * lc1 + m2 * l1) * g * np.cos(t1 - math.pi / 2) + phi2)
        coriolis = m2 * l1 * lc2 * dt1**2 * np.sin(t2) if self.book else 0.0
        ddt2 = (torque + d2 / d1 * phi1 - coriolis - phi2) / (m2 * lc2**2 + i2 - d2**2 / d1)
        ddt1 = -(d2 * ddt2 + phi1) / d1
        return np.stack([dt1, dt2, ddt1, ddt2], axis=1)

    def predict(self, theta, states, actions):
        h = 0.2
        k1 = self._derivs(theta, states, actions)
        k2 = self._derivs(theta, states + h / 2 * k1, actions)
        k3 = self._derivs(theta, states + h / 2 * k2, actions)
        k4 = self._derivs(theta, states + h * k3, actions)
        s = states + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return np.stack([wrap(s[:, 0]), wrap(s[:, 1]), np.clip(s[:, 2], -4 * math.pi, 4 * math.pi),
                         np.clip(s[:, 3], -9 * math.pi, 9 * math.pi)], axis=1)


def _acrobot_truth(env):
    return {"m2": env.LINK_MASS_2, "moi": env.LINK_MOI}


def _acrobot_set(env, s):
    env.state = np.array(s, dtype=np.float64)


def _acrobot_get(env):
    s = np.array(env.state, dtype=np.float64)
    s[:2] = wrap(s[:2])  # gym wraps into [-pi, pi]; the model into [-pi, pi)
    return s


ACROBOT = System(
    name="acrobot",
    env_id="Acrobot-v1",
    needs=("gymnasium",),
    state_names=["theta1", "theta2", "dtheta1", "dtheta2"],
    low=[-math.pi, -math.pi, -4 * math.pi, -9 * math.pi],
    high=[math.pi, math.pi, 4 * math.pi, 9 * math.pi],
    action_values=[-1.0, 0.0, 1.0],
    discrete=True,
    set_state=_acrobot_set,
    get_state=_acrobot_get,
    reward=lambda s: -np.ones(len(s)),
    is_terminal=lambda s: -np.cos(s[:, 0]) - np.cos(s[:, 1] + s[:, 0]) > 1.0,
    horizon=200,
    return_range=(-200.0, 0.0),
    task_starts=_uniform_starts([-0.1] * 4, [0.1] * 4),
    data_start=_uniform([-math.pi, -math.pi, -2.0, -4.0], [math.pi, math.pi, 2.0, 4.0]),
    data_steps=200,
    grids={"quick": [9, 9, 9, 9], "full": [15, 15, 11, 11]},
    classes={
        "book": ModelSpec(AcrobotGymForm(), truth=_acrobot_truth),
        "nips": ModelSpec(AcrobotGymForm(book=False), mistake="the NIPS paper's equations: a Coriolis term missing"),
    },
    periodic=("theta1", "theta2"),
)


# ------------------------------------------------------- InvertedPendulum-v5

#: MuJoCo's step (timestep 0.02, RK4) and gym's frame skip (2).
MJ_TIMESTEP, MJ_FRAMES = 0.02, 2
INVERTED_PENDULUM_LIMIT = 0.2


def _cart_pole_accel(q, v, force, cart_mass, pole_mass, com, inertia, damping, g=9.81):
    """Accelerations of a cart (slide joint) carrying a pole (hinge about
    y, angle 0 upright, positive tipping toward +x), from the manipulator
    equation M(q) qacc = tau - c(q, v) - damping v."""
    phi = q[:, 1]
    xd, phid = v[:, 0], v[:, 1]
    cos, sin = np.cos(phi), np.sin(phi)
    m11 = cart_mass + pole_mass
    m12 = pole_mass * com * cos
    m22 = inertia + pole_mass * com**2
    f1 = force + pole_mass * com * sin * phid**2 - damping * xd
    f2 = pole_mass * g * com * sin - damping * phid
    det = m11 * m22 - m12**2
    return np.stack([(m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det], axis=1)


class InvertedPendulumRigidBody(rbms.ModelClass):
    """MuJoCo's rigid-body equations of the cart and capsule pole: joint
    damping, the pole's inertia about its centre of mass, MuJoCo's RK4
    steps, gear 100; the cart's mass (10.47 kg, weighed) known. It leaves
    out the rail's soft end stops (the cart is clipped at |x| = 1)."""

    name = "inverted-pendulum-rigid-body"
    params = [rbms.Param("pole_mass", 1.0, 10.0), rbms.Param("com", 0.1, 0.6),
              rbms.Param("inertia", 0.0, 0.5), rbms.Param("damping", 0.0, 3.0)]
    cart_mass = 10.4719755  # 1000 kg/m^3 * the cart capsule's volume

    def predict(self, theta, states, actions):
        pole_mass, com, inertia, damping = theta
        force = 100.0 * actions
        y = states.copy()

        def deriv(y):
            a = _cart_pole_accel(y[:, :2], y[:, 2:], force, self.cart_mass, pole_mass, com, inertia, damping)
            return np.concatenate([y[:, 2:], a], axis=1)

        h = MJ_TIMESTEP
        for _ in range(MJ_FRAMES):
            k1 = deriv(y)
            k2 = deriv(y + h / 2 * k1)
            k3 = deriv(y + h / 2 * k2)
            k4 = deriv(y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return _cart_on_rail(y)


class InvertedPendulumTextbook(rbms.ModelClass):
    """The textbook cart-pole: a point-mass pole on a massless rod, no
    joint damping, one Euler step of 0.04 s; the pole's mass, its length
    and the actuator's gear unknown, the cart's mass known."""

    name = "inverted-pendulum-textbook"
    params = [rbms.Param("pole_mass", 1.0, 10.0), rbms.Param("length", 0.1, 1.0), rbms.Param("gear", 50.0, 150.0)]

    def predict(self, theta, states, actions):
        pole_mass, length, gear = theta
        dt = MJ_TIMESTEP * MJ_FRAMES
        a = _cart_pole_accel(states[:, :2], states[:, 2:], gear * actions, InvertedPendulumRigidBody.cart_mass,
                             pole_mass, length, 0.0, 0.0)
        v = states[:, 2:] + dt * a
        return _cart_on_rail(np.concatenate([states[:, :2] + dt * v, v], axis=1))


def _cart_on_rail(y):
    """The cart stopped at the rail's ends (|x| = 1)."""
    x = np.clip(y[:, 0], -1.0, 1.0)
    stopped = (np.abs(y[:, 0]) >= 1.0) & (y[:, 0] * y[:, 2] > 0)
    return np.stack([x, y[:, 1], np.where(stopped, 0.0, y[:, 2]), y[:, 3]], axis=1)


def _inverted_pendulum_truth(env):
    m = env.model
    pole = m.body("pole")
    assert np.allclose(m.dof_damping, m.dof_damping[0]), "the class has one damping for both joints"
    assert abs(m.body("cart").mass[0] - InvertedPendulumRigidBody.cart_mass) < 1e-6
    # The capsule's two transverse principal moments are equal and larger
    # than its axial one; the hinge turns it about a transverse axis.
    return {"pole_mass": float(pole.mass[0]), "com": float(np.linalg.norm(pole.ipos)),
            "inertia": float(np.max(pole.inertia)), "damping": float(m.dof_damping[0])}


def _inverted_pendulum_set(env, s):
    env.set_state(np.array(s[:2], dtype=np.float64), np.array(s[2:], dtype=np.float64))
    # MuJoCo warm-starts its constraint solver from the last step's
    # accelerations; clear them so a step depends on the state alone.
    env.data.qacc_warmstart[:] = 0.0


def _inverted_pendulum_get(env):
    return np.concatenate([env.data.qpos, env.data.qvel]).astype(np.float64)


INVERTED_PENDULUM = System(
    name="inverted-pendulum",
    env_id="InvertedPendulum-v5",
    needs=("gymnasium", "mujoco"),
    state_names=["x", "phi", "xdot", "phidot"],
    low=[-1.0, -INVERTED_PENDULUM_LIMIT, -2.0, -3.0],
    high=[1.0, INVERTED_PENDULUM_LIMIT, 2.0, 3.0],
    # ctrl 0.3 is 30 N through the gear of 100: at gym's full 3 (300 N) or
    # 1 a step moves the cart's speed by more than a cell of the grid, and
    # even the true constants' plan drops the pole within 40 steps.
    action_values=[-0.3, 0.0, 0.3],
    discrete=False,
    set_state=_inverted_pendulum_set,
    get_state=_inverted_pendulum_get,
    reward=lambda s: np.ones(len(s)),
    is_terminal=lambda s: np.abs(s[:, 1]) > INVERTED_PENDULUM_LIMIT,
    horizon=300,
    return_range=(0.0, 300.0),
    task_starts=_uniform_starts([-0.01] * 4, [0.01] * 4),
    data_start=_uniform([-0.01] * 4, [0.01] * 4),
    data_steps=300,
    grids={"quick": [5, 9, 9, 13], "full": [9, 15, 15, 21]},
    classes={
        "rigid-body": ModelSpec(InvertedPendulumRigidBody(), truth=_inverted_pendulum_truth),
        "textbook": ModelSpec(InvertedPendulumTextbook(), mistake="a point-mass pole, no damping, one Euler step"),
    },
)

#: The same with pushes of 100 N: too coarse for the grids, so even the
#: true constants' plan drops the pole (about 37 steps), while the
#: textbook class's RBMS search finds a model whose plan holds it for most
#: of the 300 steps: a case where RBMS beats ML for a reason.
INVERTED_PENDULUM_STRONG_PUSH = dataclasses.replace(INVERTED_PENDULUM, name="inverted-pendulum-strong-push",
                                                    action_values=[-1.0, 0.0, 1.0])

SYSTEMS: Dict[str, System] = {s.name: s for s in (PENDULUM, CARTPOLE, MOUNTAIN_CAR, ACROBOT, INVERTED_PENDULUM,
                                                  INVERTED_PENDULUM_STRONG_PUSH, PENDULUM_CONTROLLER_LOGS,
                                                  MOUNTAIN_CAR_CONTROLLER_LOGS)}
