"""Reward Based Model Search (Joseph et al., ICRA 2013) from Python.

Fit the parameters of a small, wrong model class two ways and compare:
maximum likelihood (least prediction error) and RBMS (the parameters whose
planned policy earns the highest return, estimated from the same logged
data by Model-Free Monte Carlo). The numerics run in Rust; a model class,
a task and a true system can be written in numpy.

>>> import rbms
>>> d = rbms.Domain("mountain-car", rock=0.005)
>>> data = d.collect(episodes=50, seed=1)
>>> ml = rbms.fit(d, data, method="ml")
>>> sorted(ml.theta)
['theta1', 'theta2']
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Iterator, Optional, Sequence, Tuple

import numpy as np

from ._errors import CallbackError, DataError, Error, FitWarning, MethodError, ModelFileError, SettingsError
from ._native import (
    Comparison,
    Dataset,
    Domain,
    Evaluation,
    Fit,
    MfmcEstimate,
    Sensitivity,
    Simulation,
    accept_rules,
    compare,
    domains,
    fit,
    fit_methods,
    fit_settings,
    load_fit,
    methods,
    mfmc,
    sensitivity,
)

if TYPE_CHECKING:
    from typing_extensions import Unpack

    from ._native import DomainName, DomainSettings
    from .envs import RbmsEnv

__all__ = [
    "CallbackError",
    "Comparison",
    "DataError",
    "Dataset",
    "Domain",
    "Error",
    "Evaluation",
    "Fit",
    "FitWarning",
    "MethodError",
    "MfmcEstimate",
    "ModelClass",
    "ModelFileError",
    "Param",
    "PolicyClass",
    "Sensitivity",
    "SettingsError",
    "Simulation",
    "Task",
    "accept_rules",
    "compare",
    "domains",
    "fit",
    "fit_methods",
    "fit_settings",
    "load_fit",
    "make_env",
    "methods",
    "mfmc",
    "sensitivity",
]


@dataclass(frozen=True)
class Param:
    """One parameter of a model or policy class and its search box
    ``[lo, hi]``; ``log=True`` searches it on a log scale (then
    ``lo > 0``). :attr:`Domain.params` and :attr:`Domain.policy_params`
    hold them."""

    name: str
    lo: float
    hi: float
    log: bool = False

    # Deprecated: the tuple ``(name, lo, hi, log)`` that ``Domain.params``
    # held before it held Params, unpacked or indexed.

    def __iter__(self) -> Iterator[Any]:
        return iter(self._as_tuple())

    def __getitem__(self, index: int) -> Any:
        return self._as_tuple()[index]

    def _as_tuple(self) -> Tuple[str, float, float, bool]:
        warnings.warn(
            "Domain.params and Domain.policy_params hold rbms.Param objects: "
            "read .name, .lo, .hi and .log instead of unpacking or indexing a parameter",
            DeprecationWarning,
            stacklevel=3,
        )
        return (self.name, self.lo, self.hi, self.log)


class ModelClass:
    """Base class of a user's model class.

    Set ``name`` (written to model files; default: the class's own name)
    and ``params`` (a list of
    :class:`Param`), and implement :meth:`predict`. rbms calls ``predict``
    with large batches: the planner grid and the dataset in blocks of up to
    65,536 rows, and all actions of one state when a policy acts. ``predict`` must be a function of its arguments: it is never
    called from two threads at once (unless the domain is declared
    ``thread_safe``), but the order of the calls may depend on the thread
    count.
    """

    name: str = ""
    params: Sequence[Param] = ()

    def predict(self, theta: np.ndarray, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Next states ``[N, d]`` (float64) for ``theta[k]``, ``states[N, d]``
        and ``actions[N]`` (action *values*, not indices)."""
        raise NotImplementedError(f"{type(self).__name__}.predict")


class PolicyClass:
    """Base class of a user's directly parameterised policy, for policy
    search (``method="rbms-ps"``): RBMS's search and MFMC objective over
    the policy's parameters, with no model and no planning.

    Set ``name`` (written to policy files; default: the class's own name)
    and ``params`` (a list of
    :class:`Param`), and implement :meth:`act`; pass an instance as
    ``policy_class=`` to :class:`Domain` or :meth:`Domain.custom`. ``act``
    must be deterministic and act on each row alone (a row's action may not
    depend on the other rows). An MFMC episode only acts at its start state
    and at logged next states, so rbms asks about the next states of a
    whole logged episode in one call, the first time it needs one of them
    (and about start states one at a time): write it vectorised.

    Read only the state dimensions the MFMC distance weighs (the
    ``distance_weights`` of :meth:`Domain.custom`; every dimension by
    default): MFMC matches on those alone, so any other dimension holds an
    unrelated logged value when the policy acts, and the estimate misjudges
    the policy.
    """

    name: str = ""
    params: Sequence[Param] = ()

    def act(self, theta: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Action *indices* ``[N]`` (integers below the number of actions)
        for ``theta[k]`` and ``states[N, d]``."""
        raise NotImplementedError(f"{type(self).__name__}.act")


@dataclass
class Task:
    """A decision problem defined in Python, for :meth:`Domain.custom`.

    ``reward(states[N, d]) -> [N]`` is the reward for being in each
    (non-terminal) state; ``is_terminal(states[N, d]) -> bool[N]``;
    evaluation (and MFMC) episodes start at rows of ``start_states[M, d]``
    drawn uniformly. ``reward_range`` bounds the per-step reward, used when
    data run out (pessimistic fill); by default the extremes of ``reward``
    over the planner grid.

    ``periodic`` names the state dimensions that are angles (for example
    ``periodic=["theta"]``): such a dimension is a circle of circumference
    ``high - low`` on which ``low`` and ``high`` are the same point, so
    ``-pi`` and ``pi`` are neighbours for the MFMC distance, and the
    planner wraps predicted states into ``[low, high)`` instead of clamping
    them. The model class is then asked only about wrapped states; logged
    data may hold the angle unwrapped. A name that is not in
    ``state_names``, or one given twice, raises ``ValueError`` naming
    ``task.periodic``.

    ``reward`` and ``is_terminal`` must be functions of their arguments:
    they are called with large blocks of states, one call at a time (never
    from two threads at once, unless the domain is declared
    ``thread_safe``), in an order that may depend on the thread count. See
    :meth:`Domain.custom` for the threading contract of every callback.
    """

    state_names: Sequence[str]
    low: Sequence[float]
    high: Sequence[float]
    action_values: Sequence[float]
    horizon: int
    reward: Callable[[np.ndarray], np.ndarray]
    is_terminal: Callable[[np.ndarray], np.ndarray]
    start_states: np.ndarray
    reward_range: Optional[Tuple[float, float]] = field(default=None)
    periodic: Sequence[str] = field(default=())


def make_env(name: DomainName, **settings: Unpack[DomainSettings]) -> RbmsEnv:
    """A Gymnasium environment of a built-in domain's true system (needs
    ``gymnasium``). Settings are the domain's, as for :class:`Domain`."""
    from .envs import RbmsEnv

    return RbmsEnv(domain=name, **settings)


try:  # Register the environments when Gymnasium is installed.
    from .envs import register_envs as _register_envs

    _register_envs()
except ImportError:  # pragma: no cover - gymnasium is optional
    pass
