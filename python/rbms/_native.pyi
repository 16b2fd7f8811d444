"""Type stubs of the Rust extension module behind :mod:`rbms`.

The docstrings are the extension's own (its Rust docs, what ``help()``
shows); ``python/tests/test_stub.py`` holds them equal, and
``RBMS_BLESS=1`` rewrites them from the extension."""

from os import PathLike
from typing import Any, Callable, Dict, Iterable, List, Literal, Mapping, Optional, Protocol, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt
from typing_extensions import TypedDict, Unpack

from . import Param, Task

_Path = Union[str, PathLike]
_FitOrTrue = Union["Fit", Literal["true"]]
_Floats = npt.NDArray[np.float64]

#: A built-in domain's name.
DomainName = Literal["mountain-car", "cart-pole", "hydro-cart-pole"]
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
#: What the tabular model makes of (node, action) pairs without data.
UnvisitedRule = Literal["pessimistic", "self-loop", "terminal"]
#: How cart-pole's wind acts on the pole.
WindForm = Literal["tanh", "downward"]
#: Who scores a sensitivity draw.
Judge = Literal["true", "mfmc", "corrected"]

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
    #: Search on a grid with this many times fewer cells per axis (1, the default: the paper's search).
    coarsen: int
    #: Evaluations on the domain's grid after a coarsened search.
    refine_budget: int

class DomainSettings(TypedDict, total=False):
    """The settings of the built-in domains, each tagged with the domains
    that take it (a domain refuses the others' settings); each unset one
    takes the domain's default (``Domain(name).settings`` shows them)."""

    #: (hydro-cart-pole) Cart acceleration ``A_max`` at full command (m/s^2).
    accel_max: float
    #: (mountain-car) The two actions are ``-action_magnitude`` and ``+action_magnitude``.
    action_magnitude: float
    #: (hydro-cart-pole) The discrete commands ``u`` in ``[-1, 1]``, strictly increasing, 2 to 21 of them.
    actions: Sequence[float]
    #: (hydro-cart-pole) Time constant of the actuator's first-order lag ``tau_a`` (s).
    actuator_lag: float
    #: (hydro-cart-pole) Per-episode range of ``kd``, the gain on ``psidot`` (s/rad).
    behaviour_kd: Sequence[float]
    #: (hydro-cart-pole) Per-episode range ``[lo, hi]`` of ``kp``, the gain on ``psi`` (1/rad) of the poor linear controllers that log the training data.
    behaviour_kp: Sequence[float]
    #: (hydro-cart-pole) Per-episode range of ``kv``, the gain on ``xdot`` (s/m).
    behaviour_kv: Sequence[float]
    #: (hydro-cart-pole) Per-episode range of ``kx``, the gain on ``x`` (1/m).
    behaviour_kx: Sequence[float]
    #: (hydro-cart-pole) Range ``[lo, hi]`` of the per-episode standard deviation of the Gaussian noise added to the command ``u`` (dimensionless).
    behaviour_noise: Sequence[float]
    #: (cart-pole) True cart mass ``m_c`` (kg).
    cart_mass: float
    #: (hydro-cart-pole) Plate chord ``c`` (m), pivot to leading edge.
    chord: float
    #: (cart-pole) Whether ``xdot`` enters the MFMC distance.
    distance_xdot: bool
    #: (hydro-cart-pole) Normal-force coefficient ``C_D90`` of the plate broadside to the flow.
    drag_coefficient_90: float
    #: (cart-pole, hydro-cart-pole) Time step (s).
    dt: float
    #: (cart-pole) ``|psi| > fail_angle`` is terminal (rad).
    fail_angle: float
    #: (hydro-cart-pole) Free-stream flow speed ``U`` (m/s).
    flow_speed: float
    #: (hydro-cart-pole) Flywheel inertia about the pivot ``I_fw`` (kg m^2).
    flywheel_inertia: float
    #: (cart-pole) The actions are ``-force`` and ``+force`` (N).
    force: float
    #: (mountain-car) ``theta2`` of both valleys.
    frequency: float
    #: (mountain-car) ``x >= goal`` is terminal.
    goal: float
    #: (cart-pole) Gravity (m/s^2).
    gravity: float
    #: (mountain-car) ``theta1`` of the left valley.
    gravity_left: float
    #: (mountain-car) ``theta1`` of the right (goal) valley.
    gravity_right: float
    #: (cart-pole, hydro-cart-pole) Planner grid points along ``psi``.
    grid_psi: int
    #: (hydro-cart-pole) Grid, distance and state-space range ``[-limit, limit]`` of ``psi`` (rad).
    grid_psi_limit: float
    #: (cart-pole, hydro-cart-pole) Planner grid points along ``psidot``.
    grid_psidot: int
    #: (hydro-cart-pole) Grid, distance and state-space range ``[-limit, limit]`` of ``psidot`` (rad/s).
    grid_psidot_limit: float
    #: (mountain-car) Planner grid points along ``v`` (over ``[-max_speed, max_speed]``).
    grid_v: int
    #: (mountain-car, hydro-cart-pole) Planner grid points along ``x``.
    grid_x: int
    #: (hydro-cart-pole) Grid (and MFMC distance, and state-space) range ``[-limit, limit]`` of ``x`` (m).
    grid_x_limit: float
    #: (cart-pole, hydro-cart-pole) Planner grid points along ``xdot``.
    grid_xdot: int
    #: (hydro-cart-pole) Grid, distance and state-space range ``[-limit, limit]`` of ``xdot`` (m/s).
    grid_xdot_limit: float
    #: (mountain-car, cart-pole, hydro-cart-pole) Episode length ``T``.
    horizon: int
    #: (hydro-cart-pole) Lift-curve slope ``a_L`` (1/rad); ``None``: from the aspect ratio.
    lift_slope: Optional[float]
    #: (mountain-car) Speed limit ``|v| <= max_speed``.
    max_speed: float
    #: (hydro-cart-pole) The force (N) that action ``u = 1`` applies in the model class (fixed, not fitted).
    model_force_scale: float
    #: (cart-pole) Standard deviation of the noise added to ``psi`` each step (rad).
    noise: float
    #: (hydro-cart-pole) Standard deviation of the shedding phase jitter, drawn once per control step (rad).
    phase_jitter: float
    #: (hydro-cart-pole) Pivot damping ``b`` (N m s).
    pivot_damping: float
    #: (hydro-cart-pole) Plate mass ``m_p`` (kg).
    plate_mass: float
    #: (cart-pole) True pivot-to-centre-of-mass length ``l`` of the pole (m), half the pole's length in the Barto-Sutton-Anderson form.
    pole_length: float
    #: (cart-pole) True pole mass ``m_p`` (kg).
    pole_mass: float
    #: (hydro-cart-pole) Centre of pressure at small angles of attack, as a fraction of the chord from the pivot.
    pressure_centre: float
    #: (hydro-cart-pole) How far the centre of pressure moves toward mid-chord at ``|sin(alpha)| = 1``, as a fraction of the chord (dimensionless).
    pressure_centre_shift: float
    #: (hydro-cart-pole) ``|psi| > psi_max`` is terminal (rad); it also scales the reward.
    psi_max: float
    #: (hydro-cart-pole) Standard deviation of the sensor noise on the observed ``psi`` (rad).
    psi_noise: float
    #: (cart-pole) Planner (and distance) range ``[-limit, limit]`` of ``psidot`` (rad/s).
    psidot_limit: float
    #: (hydro-cart-pole) Water density ``rho`` (kg/m^3).
    rho: float
    #: (mountain-car) ``c``: the speed lost when crossing the rock (the misspecification knob).
    rock: float
    #: (mountain-car) Where the rock is.
    rock_position: float
    #: (hydro-cart-pole) Amplitude of the shedding torque in units of ``0.5 rho U^2 s c^2`` times the projected width (dimensionless).
    shedding_amplitude: float
    #: (hydro-cart-pole) Added to ``|sin(alpha)|`` as the plate's projected width (in chords) that sets the shedding torque and frequency (dimensionless).
    shedding_width: float
    #: (hydro-cart-pole) Plate span ``s`` (m), the submerged height.
    span: float
    #: (mountain-car) Centre of the evaluation starts in ``x`` (at ``v = 0``).
    start_center: float
    #: (mountain-car) Half-width of the evaluation start interval in ``x`` (0: a fixed start).
    start_half_width: float
    #: (hydro-cart-pole) Strouhal number ``St`` of the shedding (dimensionless).
    strouhal: float
    #: (hydro-cart-pole) RK4 substeps per control step.
    substeps: int
    #: (hydro-cart-pole) Reward per step for not having fallen, added to the quadratic cost.
    survival_reward: float
    #: (hydro-cart-pole) Hard stops at ``|x| = track_limit`` (m); also ``x_max`` of the reward.
    track_limit: float
    #: (cart-pole) The true step clips ``psidot`` to ``[-v, v]`` (rad/s); ``None``: no clip.
    true_psidot_clip: Optional[float]
    #: (cart-pole) Euler substeps of ``dt / n`` per true step.
    true_substeps: int
    #: (cart-pole) The true step clips ``x`` to ``[-v, v]`` (m), a wall; ``None``: no clip.
    true_x_clip: Optional[float]
    #: (cart-pole) The true step clips ``xdot`` to ``[-v, v]`` (m/s); ``None``: no clip.
    true_xdot_clip: Optional[float]
    #: (mountain-car, cart-pole, hydro-cart-pole) The tabular model: what (node, action) pairs without data lead to.
    unvisited: UnvisitedRule
    #: (mountain-car) The hill top between the valleys; left-valley dynamics apply below it.
    valley_boundary: float
    #: (hydro-cart-pole) The immediate share of ``C_qs`` in ``C_N`` (dimensionless).
    wagner_direct: float
    #: (hydro-cart-pole) Steady-state gain of ``w1`` on ``C_qs`` (dimensionless).
    wagner_gain1: float
    #: (hydro-cart-pole) Steady-state gain of ``w2`` on ``C_qs`` (dimensionless).
    wagner_gain2: float
    #: (hydro-cart-pole) Rate of ``w1`` in units of ``2U/c`` (dimensionless).
    wagner_rate1: float
    #: (hydro-cart-pole) Rate of ``w2`` in units of ``2U/c`` (dimensionless).
    wagner_rate2: float
    #: (cart-pole) Wind strength ``f`` (N), the misspecification knob.
    wind: float
    #: (cart-pole) How the wind acts: the saturating torque or the literal downward force.
    wind_form: WindForm
    #: (cart-pole) Angle scale of the tanh wind (rad).
    wind_width: float
    #: (mountain-car) Right end of the track.
    x_max: float
    #: (mountain-car) Left wall (inelastic).
    x_min: float
    #: (cart-pole) Planner (and distance) range ``[-limit, limit]`` of ``xdot`` (m/s).
    xdot_limit: float

class _ModelClass(Protocol):
    """What :class:`Domain` reads of a model class (see :class:`rbms.ModelClass`)."""

    name: str
    params: Sequence[Param]
    def predict(self, theta: _Floats, states: _Floats, actions: _Floats) -> _Floats: ...

class _PolicyClass(Protocol):
    """What :class:`Domain` reads of a policy class (see :class:`rbms.PolicyClass`)."""

    name: str
    params: Sequence[Param]
    def act(self, theta: _Floats, states: _Floats) -> npt.NDArray[np.integer[Any]]: ...

#: ``true_step(state, action_value, rng) -> next state``.
_TrueStep = Callable[[_Floats, float, np.random.Generator], npt.ArrayLike]

def domains() -> List[str]:
    """The built-in domains' names."""
def methods() -> List[str]:
    """The learners' canonical names."""
def fit_settings() -> List[str]:
    """The keyword settings :func:`fit` accepts, by the core's names."""
def accept_rules() -> List[AcceptRule]:
    """The rules that decide whether RBMS's answer replaces ML's fit (its
    ``accept`` setting).
    """

class Domain:
    """A decision problem, a model class and a planner grid: what every other
    call of the package takes.

    ``Domain(name, **settings)`` is a built-in domain (:func:`domains` lists
    them) with the command line's ``--set`` settings; a bad key or value is
    a :class:`rbms.SettingsError` naming the key. ``model_class`` (an
    :class:`rbms.ModelClass`) and ``policy_class`` (an
    :class:`rbms.PolicyClass`) replace the built-in classes;
    ``thread_safe`` is as for :meth:`custom` (it concerns the user's classes
    only). :meth:`custom` builds a domain from a task written in Python.
    """

    def __init__(
        self,
        name: DomainName,
        model_class: Optional[_ModelClass] = None,
        policy_class: Optional[_PolicyClass] = None,
        thread_safe: bool = False,
        **settings: Unpack[DomainSettings],
    ) -> None: ...
    @staticmethod
    def custom(
        task: Task,
        model_class: _ModelClass,
        grid: Sequence[int],
        distance_weights: Optional[Sequence[float]] = None,
        true_step: Optional[_TrueStep] = None,
        name: str = "custom",
        policy_class: Optional[_PolicyClass] = None,
        thread_safe: bool = False,
    ) -> Domain:
        """A domain from an :class:`rbms.Task`, a model class and grid point
        counts per state dimension (a periodic dimension of the task, see
        :class:`rbms.Task`, wraps: its last grid point is its first). The
        planner's grid has 2 to 4 axes, so the task's state 2 to 4
        dimensions.
        ``distance_weights`` weigh the state dimensions in the MFMC distance
        (default: each by the inverse of its range).
        ``true_step(state, action_value, rng)`` makes :meth:`collect` and
        :meth:`evaluate` available; ``policy_class`` makes
        ``method="rbms-ps"`` available.

        Threading. By default rbms never runs two of the domain's callbacks
        (``true_step``, the model class's ``predict``, the policy class's
        ``act``, the task's ``reward`` and ``is_terminal``) at the same time,
        even where a callback releases the GIL (numpy on large arrays, a
        MuJoCo step), so a simulator with state of its own needs no lock.
        ``true_step`` is moreover called in the order of a single thread
        (every step of rollout 0, then of rollout 1, ...), so
        :meth:`collect`, :meth:`evaluate` and :func:`rbms.sensitivity` give
        the same numbers for any thread count (``RAYON_NUM_THREADS``) even if
        it carries state between calls. The other callbacks are called in an
        order that depends on the thread count, so they must be functions of
        their arguments; they are (the core's work around them stays
        parallel). ``thread_safe=True`` declares every callback safe to run
        on several threads at once: the lock is dropped and rollouts run in
        parallel; results stay the same only if ``true_step`` depends on its
        arguments alone (its ``rng`` is seeded from the rollout's own
        stream).
        """
    @property
    def name(self) -> str:
        """The registered name (or the custom domain's)."""
    @property
    def settings(self) -> DomainSettings:
        """Every setting's effective value (defaults included); empty for a
        custom domain.
        """
    @property
    def state_names(self) -> List[str]:
        """The names of the observed state's dimensions."""
    @property
    def periodic(self) -> List[str]:
        """The names of the periodic (angle) state dimensions, in state order."""
    @property
    def low(self) -> _Floats:
        """The state space's lower corner."""
    @property
    def high(self) -> _Floats:
        """The state space's upper corner."""
    @property
    def action_values(self) -> List[float]:
        """The action values; datasets and policies use indices into them."""
    @property
    def horizon(self) -> int:
        """The episode length ``T``."""
    @property
    def model_class(self) -> str:
        """The model class's name."""
    @property
    def params(self) -> List[Param]:
        """The model class's parameters, each an :class:`rbms.Param`."""
    @property
    def policy_class(self) -> Optional[str]:
        """The policy class's name (``None`` where the domain has none)."""
    @property
    def policy_params(self) -> List[Param]:
        """The policy class's parameters, each an :class:`rbms.Param` (empty
        where the domain has none).
        """
    @property
    def has_true_system(self) -> bool:
        """Whether the domain has a true system (to collect data from and
        evaluate on).
        """
    def collect(self, episodes: int, seed: int = 0) -> Dataset:
        """``episodes`` episodes of the domain's behaviour policy on its true
        system; episode ``i`` draws from stream ``(seed, i)``.
        """
    def evaluate(self, fit: _FitOrTrue, rollouts: int = 100, seed: int = 1) -> Evaluation:
        """The mean return of ``rollouts`` true-system episodes of the policy
        planned from ``fit`` (a :class:`Fit`, or ``"true"`` for the
        true-model planner), seeded by ``seed`` alone.
        """
    def simulation(self) -> Simulation:
        """The true system stepped one action at a time (what
        :func:`rbms.make_env` wraps).
        """
    def callback_stats(self) -> Dict[str, int]:
        """The calls into Python so far: ``predict_calls``, ``predict_rows``,
        ``task_calls``, ``task_rows`` and ``act_calls`` (zeros for built-in
        classes).
        """

class Dataset:
    """Logged transitions ``(s, a, r, s', terminated, truncated)`` grouped in
    episodes; ``a`` is an index into the domain's action values.
    """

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
    ) -> Dataset:
        """From arrays: ``observations[N, d]``, ``actions[N]``, ``rewards[N]``,
        ``next_observations[N, d]``, ``terminated[N]``, ``truncated[N]``, and
        ``episode_ids[N]`` (default: a new episode after every terminated or
        truncated transition). Episodes' rows may interleave, but a row of
        an episode after its terminated or truncated one is refused (two
        logs numbered from 0, concatenated: renumber one).

        With ``domain``, ``actions`` are the logged action *values*, each one
        of the domain's :attr:`Domain.action_values` (to within a millionth
        of the largest action magnitude, so float32 logs match); without it,
        they are indices into the action values. Bad columns are
        :class:`rbms.DataError` naming the column and the row.
        """
    @staticmethod
    def from_episodes(episodes: Iterable[Mapping[str, npt.ArrayLike]], domain: Optional[Domain] = None) -> Dataset:
        """From Minari-style episodes: an iterable of mappings with
        ``observations[T+1, d]``, ``actions[T]``, ``rewards[T]``,
        ``terminations[T]`` and ``truncations[T]`` (duck-typed: any object
        indexable by those keys whose values numpy can read). ``actions`` and
        ``domain`` are as for :meth:`from_arrays`.
        """
    @staticmethod
    def from_csv(path: _Path, domain: Domain) -> Dataset:
        """Read the command line's CSV format for ``domain`` (errors name the
        file, the line and the field).
        """
    def to_csv(self, path: _Path, domain: Optional[Domain] = None) -> None:
        """Write the command line's CSV format to ``path``, with the column
        names of ``domain`` (by default the domain the data were collected
        from or read for).
        """
    def to_arrays(self) -> Dict[str, np.ndarray]:
        """The columns as numpy arrays: ``observations``, ``actions`` (indices),
        ``rewards``, ``next_observations``, ``terminated``, ``truncated``,
        ``episode_ids`` and ``steps``.
        """
    def __len__(self) -> int: ...
    @property
    def episodes(self) -> int:
        """The number of episodes (distinct episode ids)."""
    @property
    def dim(self) -> int:
        """The state dimension."""

class Fit:
    """A fitted model of one domain: the answer of :func:`fit` or
    :func:`load_fit`, which :meth:`Domain.evaluate`, :func:`mfmc` and
    :func:`compare` plan.
    """

    @property
    def method(self) -> str:
        """The method's canonical name."""
    @property
    def theta(self) -> Optional[Dict[str, float]]:
        """Parameters by name: the model class's, or the policy class's for a
        policy-search answer (``None`` for a tabular model).
        """
    @property
    def is_policy(self) -> bool:
        """Whether the answer is a directly parameterised policy (``rbms-ps``
        whose policy was accepted) rather than a model.
        """
    @property
    def trace(self) -> List[Dict[str, Any]]:
        """RBMS's search: one dict per evaluated point (``start``, ``theta``,
        ``J``: the MFMC estimate, ``None`` where planning failed); empty for
        other methods.
        """
    @property
    def report(self) -> Dict[str, Any]:
        """The fit's report as a dict (the model file's ``fit`` section)."""
    def save(self, path: _Path) -> None:
        """Write the command line's model file (JSON) to ``path``. A tabular
        model is rebuilt from its dataset file when loaded, so its data must
        come from :meth:`Dataset.from_csv`.
        """

class Evaluation:
    """A policy's mean return on the true system (:meth:`Domain.evaluate`)."""

    @property
    def mean(self) -> float:
        """The mean return over the rollouts."""
    @property
    def stderr(self) -> float:
        """Its standard error."""
    @property
    def rollouts(self) -> int:
        """The number of rollouts."""
    @property
    def returns(self) -> _Floats:
        """Each rollout's return, in rollout order (float64)."""
    @property
    def mean_steps(self) -> float:
        """The mean number of steps per rollout."""

class MfmcEstimate:
    """An MFMC estimate of a policy's return from logged data (:func:`mfmc`)."""

    @property
    def mean(self) -> float:
        """The mean of the artificial episodes' returns."""
    @property
    def stderr(self) -> float:
        """Its standard error over the artificial episodes."""
    @property
    def returns(self) -> _Floats:
        """Each artificial episode's return, in episode order (float64)."""
    @property
    def mean_match_distance(self) -> float:
        """The mean distance of a matched step."""
    @property
    def max_match_distance(self) -> float:
        """The largest distance of a matched step."""
    @property
    def transitions_used(self) -> int:
        """The logged transitions the artificial episodes consumed."""
    @property
    def exhausted_episodes(self) -> int:
        """The artificial episodes filled pessimistically when the data ran out."""
    @property
    def alpha_pt(self) -> Optional[float]:
        """The data's sparsity ``alpha_pT`` (with ``sparsity_probes > 0``)."""
    @property
    def interval(self) -> Optional[Tuple[float, float]]:
        """``(lo, hi)``, the bootstrap interval (with ``bootstrap > 0``)."""
    @property
    def bias_bound(self) -> Optional[float]:
        """``C * alpha_pT`` (with ``lipschitz``)."""
    @property
    def smallest_pool(self) -> int:
        """The fewest logged transitions any action can be matched to."""
    @property
    def full_horizon_need(self) -> int:
        """``p * T``: what ``p`` full-horizon episodes need in every pool; with
        fewer the estimate cannot show whether a policy lasts the horizon.
        """

class Comparison:
    """Two policies estimated on the same data, start states and resamples
    (:func:`compare`).
    """

    @property
    def first(self) -> MfmcEstimate:
        """The first policy's estimate."""
    @property
    def second(self) -> MfmcEstimate:
        """The second policy's estimate."""
    @property
    def difference(self) -> float:
        """``J(first) - J(second)`` on the same start states."""
    @property
    def difference_interval(self) -> Optional[Tuple[float, float]]:
        """``(lo, hi)``, its paired bootstrap interval (with ``bootstrap > 0``)."""

class Sensitivity:
    """Random parameter draws over a class's box, scored by MFMC and by
    model-corrected MFMC on data and on the true system (see
    :func:`sensitivity`).
    """

    @property
    def class_name(self) -> str:
        """The class the draws come from."""
    @property
    def params(self) -> List[str]:
        """Its parameter names, in the column order of :attr:`thetas`."""
    @property
    def thetas(self) -> npt.NDArray[np.float64]:
        """The drawn parameters, one row per draw, columns as :attr:`params`."""
    def returns(self, judge: Judge) -> _Floats:
        """Each draw's score by ``judge``: ``"true"``, ``"mfmc"`` or
        ``"corrected"`` (model-corrected MFMC, ML's model correcting); NaN
        where a draw has none.
        """
    @property
    def ml(self) -> Optional[Dict[str, Any]]:
        """ML's fit: ``parameters``, ``mfmc``, ``corrected``, ``true_return``
        and ``error``; ``None`` without data.
        """
    @property
    def lack_of_fit(self) -> Optional[Dict[str, Any]]:
        """The lack-of-fit test of ML's fit (``verdict``: ``"exact"``,
        ``"noise-floor"`` or ``"misspecified"``; per-dimension ``ratio`` and
        ``lower_bound``), or ``None`` without data or where the data cannot
        tell.
        """
    @property
    def errors(self) -> List[Optional[str]]:
        """Why each draw failed (``None`` where it did not)."""
    @property
    def return_range(self) -> Tuple[float, float]:
        """``(lowest, highest)``, the task's possible returns."""
    def column(self, judge: Judge, threshold: Optional[float] = None) -> Optional[Dict[str, Any]]:
        """The distribution of ``judge``'s scores as a dict: quantiles, mean,
        ``poor_share``, ML's score, the draws above ML and (with
        ``threshold``) the fraction of draws at or above it; ``None`` if no
        draw has that score.
        """
    @property
    def rank_correlation(self) -> Optional[float]:
        """Spearman's rank correlation of the MFMC and the true scores."""
    def __len__(self) -> int: ...

class Simulation:
    """A true system stepped one action at a time (what the Gymnasium
    environments of :func:`rbms.make_env` wrap); from
    :meth:`Domain.simulation`.
    """

    def reset(self, seed: int) -> _Floats:
        """Start an episode from the task's evaluation start distribution
        (stream ``seed``); the first observation.
        """
    def step(self, action: int) -> Tuple[_Floats, float, bool, bool]:
        """Take the action of index ``action``: ``(observation, reward,
        terminated, truncated)``. The reward is ``R(s)`` of the state left,
        and the episode is truncated at the horizon.
        """

def fit(domain: Domain, data: Dataset, method: MethodName = "ml", seed: int = 0, **settings: Unpack[FitSettings]) -> Fit:
    """Fit ``method`` on ``data``: a :class:`Fit`.

    ``method`` is ``ml``, ``ml-trimmed``, ``rbms``, ``rbms-safe``,
    ``rbms-ps`` or ``ml-tabular`` (or an alias); ``seed`` drives ML's
    starts, RBMS's restarts and the MFMC start states. The keyword settings
    are the command line's (:func:`fit_settings` lists them; an unknown or
    bad one is a :class:`rbms.SettingsError` naming it). RBMS's ``accept``
    is ``"guarded"`` (ML's fit unless the class misses structure in the
    data, the bootstrap is confident of the gain, and model-corrected MFMC
    confirms it; ``fit.report["selection"]`` says why and
    ``fit.report["lack_of_fit"]`` how well the class fits) unless set to
    ``"confident"`` (the bootstrap alone), ``"always"`` (the paper's rule)
    or ``"margin"`` (needs ``lipschitz``). ``rbms-ps`` searches the domain's
    policy class; its answer is the policy (:attr:`Fit.is_policy`) or, when
    the rule rejects it, ML's model.
    """
def fit_methods(
    domain: Domain,
    data: Dataset,
    methods: Sequence[MethodName],
    seed: int = 0,
    **settings: Unpack[FitSettings],
) -> Dict[str, Fit]:
    """Fit each of ``methods`` on ``data`` with one ``seed`` and one set of
    keyword settings: a dict from each method, by the name given (an alias
    too; :attr:`Fit.method` is the canonical name), to its :class:`Fit`,
    each the one :func:`fit` gives. The work the methods share
    is done once: ML's fit (ML itself, RBMS's start and baseline, policy
    search's baseline), MFMC's index of the data, and RBMS's search
    (``rbms`` and ``rbms-safe`` judge the same one), so
    ``fit_methods(d, data, ["ml", "rbms", "rbms-safe"])`` costs about one
    RBMS fit. A method named twice (or by an alias) is a
    :class:`rbms.SettingsError`.
    """
def load_fit(path: _Path, domain: Domain) -> Fit:
    """The fit in the model (or policy) file at ``path``, written by
    :meth:`Fit.save` or ``rbms fit``, checked against ``domain`` (its name,
    class, action set and parameter box).
    """
def mfmc(
    domain: Domain,
    data: Dataset,
    fit: _FitOrTrue,
    episodes_p: Optional[int] = None,
    on_exhausted: Optional[ExhaustionRule] = None,
    seed: Optional[int] = None,
    sparsity_probes: Optional[int] = None,
    bootstrap: int = 0,
    confidence: Optional[float] = None,
    lipschitz: Optional[float] = None,
    *,
    episodes: Optional[int] = None,
) -> MfmcEstimate:
    """The MFMC estimate, from ``data``, of the return of the policy planned
    from ``fit`` (a :class:`Fit`, or ``"true"`` for the true-model
    planner): ``episodes_p`` artificial episodes from start states drawn
    with ``seed``, and ``on_exhausted`` for when the data run out. With
    ``sparsity_probes`` it reports the data's sparsity ``alpha_pT``, with
    ``bootstrap`` resamples of the logged episodes (at least
    ``2 / (1 - confidence)``) the interval at ``confidence``, and with
    ``lipschitz`` the bias bound. An option left
    ``None`` takes the core's default (``rbms mfmc --help`` shows them);
    ``episodes`` is the deprecated name of ``episodes_p``.
    """
def compare(
    domain: Domain,
    data: Dataset,
    first: _FitOrTrue,
    second: _FitOrTrue,
    bootstrap: int = 200,
    confidence: Optional[float] = None,
    episodes_p: Optional[int] = None,
    on_exhausted: Optional[ExhaustionRule] = None,
    seed: Optional[int] = None,
    *,
    episodes: Optional[int] = None,
) -> Comparison:
    """Both policies (each a :class:`Fit` or ``"true"``) estimated by MFMC on
    the same start states and ``bootstrap`` resamples, with the paired
    interval of ``J(first) - J(second)`` at ``confidence``. ``episodes_p``,
    ``on_exhausted`` and ``seed`` are as for :func:`mfmc`; ``episodes`` is
    the deprecated name of ``episodes_p``.
    """
def sensitivity(
    domain: Domain,
    data: Optional[Dataset] = None,
    draws: int = 100,
    policies: bool = False,
    rollouts: int = 100,
    episodes_p: Optional[int] = None,
    seed: int = 1,
) -> Sensitivity:
    """Does the choice of parameters matter, and can MFMC judge it? Plans (or,
    with ``policies``, binds) ``draws`` parameter vectors drawn over the
    class's box, plus ML's fit when ``data`` is given, and scores each by
    MFMC (``episodes_p`` episodes) on ``data`` and on the true system
    (``rollouts`` per draw; 0 for a rig without a simulator).
    """
