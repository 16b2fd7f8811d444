"""Type stubs of the Rust extension module behind :mod:`rbms`."""

from os import PathLike
from typing import Any, Dict, Iterable, List, Literal, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt
from typing_extensions import TypedDict, Unpack

_Path = Union[str, PathLike]
_FitOrTrue = Union["Fit", str]

#: A learner's name (canonical, or an alias).
MethodName = Literal[
    "true-model", "ml", "ml-trimmed", "rbms", "rbms-safe", "rbms-ps", "ml-tabular",
    "true", "tabular", "policy-search",
]
#: When RBMS's answer replaces ML's fit.
AcceptRule = Literal["always", "margin", "confident", "guarded"]
#: RBMS's search strategy.
SearchName = Literal["gradient", "compass"]
#: What MFMC does when the data run out.
ExhaustionRule = Literal["fail", "pessimistic"]

class FitSettings(TypedDict, total=False):
    """The keyword settings of :func:`fit`; each unset one takes the core's
    default (``rbms fit --help`` shows them)."""

    #: Least-squares starts.
    starts: int
    #: The search strategy (default: gradient; compass for rbms-ps).
    search: SearchName
    #: Random restarts in addition to the ML start.
    restarts: int
    #: Objective evaluations for the whole search.
    budget: int
    #: MFMC artificial episodes ``p`` per objective evaluation.
    episodes_p: int
    #: What MFMC does when the data run out during the search.
    on_exhausted: ExhaustionRule
    #: Seed of the MFMC start states (default: the fit's seed).
    mfmc_seed: int
    #: When the search's answer replaces ML's fit.
    accept: AcceptRule
    #: Bootstrap resamples of the final comparison.
    bootstrap: int
    #: Confidence of its lower bound, in (0, 1).
    confidence: float
    #: A Lipschitz constant ``C`` of the return (the bias bound ``2 C alpha_pT``).
    lipschitz: float
    #: Random probes per action for ``alpha_pT``.
    sparsity_probes: int
    #: Best distinct points judged again (default: 10 for rbms-ps, 1 for rbms).
    finalists: int
    #: Independent estimates per finalist.
    finalist_replicates: int

def domains() -> List[str]:
    """The built-in domains' names."""

def methods() -> List[str]:
    """The learners' canonical names."""

def fit_settings() -> List[str]:
    """The keyword settings :func:`fit` accepts."""

class Domain:
    """A decision problem, a model class and a planner grid."""

    def __init__(
        self,
        name: str,
        model_class: Optional[Any] = None,
        policy_class: Optional[Any] = None,
        thread_safe: bool = False,
        **settings: Any,
    ) -> None:
        """A built-in domain with the CLI's ``--set`` settings; ``model_class``
        (an :class:`rbms.ModelClass`) and ``policy_class`` (an
        :class:`rbms.PolicyClass`) replace the built-in classes. Bad keys
        and values raise ``ValueError`` naming the key. ``thread_safe``: as
        for :meth:`custom` (it concerns the user's classes only)."""
    @staticmethod
    def custom(
        task: Any,
        model_class: Any,
        grid: Sequence[int],
        distance_weights: Optional[Sequence[float]] = None,
        true_step: Optional[Any] = None,
        name: str = "custom",
        policy_class: Optional[Any] = None,
        thread_safe: bool = False,
    ) -> "Domain":
        """A domain from an :class:`rbms.Task`, a model class and grid point
        counts per state dimension (a periodic dimension of the task, see
        :class:`rbms.Task`, wraps: its last grid point is its first).
        ``true_step(state, action_value, rng)``
        makes ``collect`` and ``evaluate`` available; ``policy_class``
        makes ``method="rbms-ps"`` available.

        Threading. By default rbms never runs two of the domain's callbacks
        (``true_step``, the model class's ``predict``, the policy class's
        ``act``, the task's ``reward`` and ``is_terminal``) at the same time,
        even where a callback releases the GIL (numpy on large arrays, a
        MuJoCo step), so a simulator with state of its own needs no lock.
        ``true_step`` is moreover called in the order of a single thread
        (every step of rollout 0, then of rollout 1, ...), so ``collect``,
        ``evaluate`` and ``sensitivity`` give the same numbers for any
        thread count (``RAYON_NUM_THREADS``) even if it carries state
        between calls. The other callbacks are called in an order that
        depends on the thread count, so they must be functions of their
        arguments; they are (the core's work around them stays parallel).
        ``thread_safe=True`` declares every callback safe to run on several
        threads at once: the lock is dropped and rollouts run in parallel;
        results stay the same only if ``true_step`` depends on its arguments
        alone (its ``rng`` is seeded from the rollout's own stream)."""
    @property
    def name(self) -> str: ...
    @property
    def settings(self) -> Dict[str, Any]: ...
    @property
    def state_names(self) -> List[str]: ...
    @property
    def periodic(self) -> List[str]:
        """Names of the periodic (angle) state dimensions."""
    @property
    def low(self) -> npt.NDArray[np.float64]: ...
    @property
    def high(self) -> npt.NDArray[np.float64]: ...
    @property
    def action_values(self) -> List[float]: ...
    @property
    def horizon(self) -> int: ...
    @property
    def model_class(self) -> str: ...
    @property
    def params(self) -> List[Tuple[str, float, float, bool]]: ...
    @property
    def policy_class(self) -> Optional[str]: ...
    @property
    def policy_params(self) -> List[Tuple[str, float, float, bool]]: ...
    @property
    def has_true_system(self) -> bool: ...
    def collect(self, episodes: int, seed: int = 0) -> "Dataset":
        """Episodes of the behaviour policy on the true system."""
    def evaluate(self, fit: _FitOrTrue, rollouts: int = 100, seed: int = 1) -> "Evaluation":
        """The planned policy's mean return on the true system."""
    def simulation(self) -> "Simulation": ...
    def callback_stats(self) -> Dict[str, int]:
        """Python calls so far: predict_calls, predict_rows, task_calls,
        task_rows, act_calls."""

class Dataset:
    """Logged transitions grouped in episodes."""

    @staticmethod
    def from_arrays(
        observations: npt.ArrayLike,
        actions: npt.ArrayLike,
        rewards: npt.ArrayLike,
        next_observations: npt.ArrayLike,
        terminated: npt.ArrayLike,
        truncated: npt.ArrayLike,
        episode_ids: Optional[npt.ArrayLike] = None,
        domain: Optional[Domain] = None,
    ) -> "Dataset": ...
    @staticmethod
    def from_episodes(episodes: Iterable[Mapping[str, Any]], domain: Optional[Domain] = None) -> "Dataset": ...
    @staticmethod
    def from_csv(path: _Path, domain: Domain) -> "Dataset": ...
    def to_csv(self, path: _Path, domain: Optional[Domain] = None) -> None: ...
    def to_arrays(self) -> Dict[str, np.ndarray]: ...
    def __len__(self) -> int: ...
    @property
    def episodes(self) -> int: ...
    @property
    def dim(self) -> int: ...

class Fit:
    """A fitted model of one domain."""

    @property
    def method(self) -> str: ...
    @property
    def theta(self) -> Optional[Dict[str, float]]: ...
    @property
    def is_policy(self) -> bool: ...
    @property
    def trace(self) -> List[Dict[str, Any]]: ...
    @property
    def report(self) -> Dict[str, Any]: ...
    def save(self, path: _Path) -> None: ...

class Evaluation:
    mean: float
    stderr: float
    rollouts: int
    returns: List[float]
    mean_steps: float

class MfmcEstimate:
    mean: float
    stderr: float
    returns: List[float]
    mean_match_distance: float
    max_match_distance: float
    transitions_used: int
    exhausted_episodes: int
    alpha_pt: Optional[float]
    #: ``(lo, hi)``, the bootstrap interval (``bootstrap > 0``).
    interval: Optional[Tuple[float, float]]
    #: ``C * alpha_pT`` (with ``lipschitz``).
    bias_bound: Optional[float]
    #: The fewest logged transitions any action can be matched to.
    smallest_pool: int
    #: ``p * T``: what ``p`` full-horizon episodes need in every pool; with
    #: fewer the estimate cannot show whether a policy lasts the horizon.
    full_horizon_need: int

class Comparison:
    first: MfmcEstimate
    second: MfmcEstimate
    #: ``J(first) - J(second)`` on the same start states.
    difference: float
    #: ``(lo, hi)``, its paired bootstrap interval.
    difference_interval: Optional[Tuple[float, float]]

class Sensitivity:
    """Random parameter draws over a class's box, scored by MFMC and by
    model-corrected MFMC on data and on the true system (see
    :func:`sensitivity`)."""

    @property
    def class_name(self) -> str: ...
    @property
    def params(self) -> List[str]: ...
    @property
    def thetas(self) -> npt.NDArray[np.float64]:
        """The drawn parameters, one row per draw, columns as ``params``."""
    def returns(self, judge: Literal["true", "mfmc", "corrected"]) -> npt.NDArray[np.float64]:
        """Each draw's score by ``"true"``, ``"mfmc"`` or ``"corrected"``
        (model-corrected MFMC, ML's model correcting; NaN where none)."""
    @property
    def ml(self) -> Optional[Dict[str, Any]]:
        """ML's fit: ``parameters``, ``mfmc``, ``corrected``,
        ``true_return``, ``error``."""
    @property
    def lack_of_fit(self) -> Optional[Dict[str, Any]]:
        """The lack-of-fit test of ML's fit (``verdict``: ``"exact"``,
        ``"noise-floor"`` or ``"misspecified"``; per-dimension ``ratio``
        and ``lower_bound``), or None without data."""
    @property
    def errors(self) -> List[Optional[str]]: ...
    @property
    def return_range(self) -> Tuple[float, float]: ...
    def column(self, judge: Literal["true", "mfmc", "corrected"], threshold: Optional[float] = None) -> Optional[Dict[str, Any]]:
        """Quantiles, mean, ``poor_share``, ML's score, draws above ML and
        (with ``threshold``) the fraction of draws at or above it."""
    @property
    def rank_correlation(self) -> Optional[float]:
        """Spearman's rho between the MFMC and the true scores."""
    def __len__(self) -> int: ...

class Simulation:
    def reset(self, seed: int) -> npt.NDArray[np.float64]: ...
    def step(self, action: int) -> Tuple[npt.NDArray[np.float64], float, bool, bool]: ...

def fit(domain: Domain, data: Dataset, method: MethodName = "ml", seed: int = 0, **settings: Unpack[FitSettings]) -> Fit:
    """Fit ``method`` (ml, ml-trimmed, rbms, rbms-safe, rbms-ps, ml-tabular)
    on ``data``. RBMS's ``accept`` is ``"guarded"`` (ML's fit unless the
    class misses structure in the data, the bootstrap is confident of the
    gain, and model-corrected MFMC confirms it; ``fit.report["selection"]``
    says why and ``fit.report["lack_of_fit"]`` how well the class fits)
    unless set to ``"confident"`` (the bootstrap alone), ``"always"`` (the
    paper's rule) or ``"margin"`` (needs ``lipschitz``).
    ``rbms-ps`` searches the domain's policy class; its answer is the policy
    (``Fit.is_policy``) or, when the rule rejects it, ML's model."""

def load_fit(path: _Path, domain: Domain) -> Fit: ...

def mfmc(
    domain: Domain,
    data: Dataset,
    fit: _FitOrTrue,
    episodes: Optional[int] = None,
    on_exhausted: Optional[ExhaustionRule] = None,
    seed: Optional[int] = None,
    sparsity_probes: Optional[int] = None,
    bootstrap: int = 0,
    confidence: Optional[float] = None,
    lipschitz: Optional[float] = None,
) -> MfmcEstimate:
    """The MFMC estimate of the planned policy's return from ``data``;
    with ``bootstrap`` resamples of the logged episodes, its interval."""

def compare(
    domain: Domain,
    data: Dataset,
    first: _FitOrTrue,
    second: _FitOrTrue,
    bootstrap: int = 200,
    confidence: Optional[float] = None,
    episodes: Optional[int] = None,
    on_exhausted: Optional[ExhaustionRule] = None,
    seed: Optional[int] = None,
) -> Comparison:
    """Both policies on the same start states and resamples, with the
    paired interval of ``J(first) - J(second)``."""

def sensitivity(
    domain: Domain,
    data: Optional[Dataset] = None,
    draws: int = 100,
    policies: bool = False,
    rollouts: int = 100,
    episodes_p: Optional[int] = None,
    seed: int = 1,
) -> Sensitivity:
    """Does the choice of parameters matter, and can MFMC judge it? Plans
    (or, with ``policies``, binds) ``draws`` parameter vectors drawn over the
    class's box, plus ML's fit when ``data`` is given, and scores each by
    MFMC on ``data`` and on the true system (``rollouts`` per draw; 0 for a
    rig without a simulator)."""
