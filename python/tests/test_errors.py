"""Errors reach Python as the right exceptions with useful messages: a
user's exception from predict comes back as itself; bad returns, settings,
data, files and fits are the matching ``rbms.Error`` subclasses (each also
a ``ValueError``) naming the culprit; and Ctrl-C stops a long fit
promptly."""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time

import numpy as np
import pytest

import rbms
from conftest import CAR
from rbms.examples import MountainCarModel

#: Rows of one plan on the coarse grid: every node with both actions.
GRID_ROWS = CAR["grid_x"] * CAR["grid_v"] * 2

#: How soon after Ctrl-C a fit must have returned.
INTERRUPT_LATENCY = 2.0


class Boom(Exception):
    """A user's own exception type."""


class Armed(MountainCarModel):
    """The numpy mountain car that raises Boom from predict, once armed,
    on the calls `when(rows)` selects."""

    name = "armed-mountain-car"

    def __init__(self, when=lambda rows: True):
        super().__init__()
        self.armed = True
        self.when = when

    def predict(self, theta, states, actions):
        if self.armed and self.when(len(actions)):
            raise Boom(f"boom on {len(actions)} rows")
        return super().predict(theta, states, actions)


class Returns(MountainCarModel):
    """The numpy mountain car whose predict returns `bad(good_result)`."""

    def __init__(self, name, bad):
        super().__init__()
        self.name = name
        self.bad = bad

    def predict(self, theta, states, actions):
        return self.bad(super().predict(theta, states, actions))


def _assert_predict_in_traceback(excinfo):
    """The traceback reaches the user's predict (this file's Armed.predict)."""
    frames = [(e.name, str(e.path)) for e in excinfo.traceback]
    assert any(name == "predict" and path.endswith("test_errors.py") for name, path in frames), frames


# --- the hierarchy -----------------------------------------------------------


@pytest.mark.parametrize("error", [rbms.SettingsError, rbms.DataError, rbms.ModelFileError,
                                   rbms.CallbackError, rbms.MethodError])
def test_every_error_is_an_rbms_error_and_still_a_value_error(error):
    """Each specific error is an ``rbms.Error`` and a ``ValueError``, so
    ``except ValueError`` written before the hierarchy still catches it; it
    is shown as ``rbms.<Name>``."""
    assert issubclass(error, rbms.Error) and issubclass(error, ValueError)
    assert error.__module__ == "rbms" and getattr(rbms, error.__name__) is error
    assert issubclass(rbms.Error, Exception) and not issubclass(rbms.Error, ValueError)


# --- a user's exception from predict ---------------------------------------


def test_predict_exception_propagates_from_ml_fit(car_data):
    """An exception raised in predict during an ML fit comes back as that
    exception (type and message), with a traceback through predict; the
    domain works again afterwards."""
    cls = Armed()
    domain = rbms.Domain("mountain-car", model_class=cls, **CAR)
    with pytest.raises(Boom, match=f"boom on {len(car_data)} rows") as excinfo:
        rbms.fit(domain, car_data, method="ml")
    assert type(excinfo.value) is Boom, "not wrapped in an rbms.Error"
    _assert_predict_in_traceback(excinfo)
    cls.armed = False
    assert rbms.fit(domain, car_data, method="ml").theta is not None


def test_predict_exception_propagates_from_rbms_planning(car_data):
    """An exception raised in predict while RBMS plans (a whole-grid call,
    after the ML start has been fitted, on a worker thread) comes back as
    that exception with a traceback through predict."""
    cls = Armed(when=lambda rows: rows == GRID_ROWS)
    domain = rbms.Domain("mountain-car", model_class=cls, **CAR)
    with pytest.raises(Boom, match=f"boom on {GRID_ROWS} rows") as excinfo:
        rbms.fit(domain, car_data, method="rbms", budget=4, restarts=1)
    _assert_predict_in_traceback(excinfo)
    cls.armed = False
    assert rbms.fit(domain, car_data, method="rbms", budget=2, restarts=0).method == "rbms"


def test_predict_exception_propagates_from_evaluate(car_data):
    """An exception raised in predict while the policy acts in evaluate
    (one state's actions per call) comes back as that exception with a
    traceback through predict; so does one raised while mfmc plans."""
    cls = Armed(when=lambda rows: rows <= 2)
    cls.armed = False
    domain = rbms.Domain("mountain-car", model_class=cls, **CAR)
    fit = rbms.fit(domain, car_data, method="ml")
    cls.armed = True
    with pytest.raises(Boom, match="boom on [12] rows") as excinfo:
        domain.evaluate(fit, rollouts=2)
    _assert_predict_in_traceback(excinfo)
    cls.when = lambda rows: rows == GRID_ROWS
    with pytest.raises(Boom) as excinfo:
        rbms.mfmc(domain, car_data, fit, on_exhausted="pessimistic")
    _assert_predict_in_traceback(excinfo)
    cls.armed = False
    assert domain.evaluate(fit, rollouts=2).rollouts == 2


# --- predict returning the wrong thing -------------------------------------


def test_wrong_shape_is_a_value_error_naming_class_and_shape(car_data):
    """predict returning [N, 3] for a 2-D task is a CallbackError naming the
    class and the shape it returned."""
    domain = rbms.Domain("mountain-car", model_class=Returns("three-columns", lambda y: np.zeros((len(y), 3))), **CAR)
    with pytest.raises(rbms.CallbackError, match="three-columns") as excinfo:
        rbms.fit(domain, car_data)
    assert re.search(rf"\b{len(car_data)},\s*3\b", str(excinfo.value)), str(excinfo.value)
    flat = rbms.Domain("mountain-car", model_class=Returns("flat", lambda y: y.ravel()), **CAR)
    with pytest.raises(rbms.CallbackError, match="flat"):
        rbms.fit(flat, car_data)


@pytest.mark.parametrize("dtype", [np.float32, np.int64])
def test_wrong_dtype_is_a_value_error(car_data, dtype):
    """predict returning float32 or int is a CallbackError naming the class
    and the dtype, not a silent conversion."""
    name = f"returns-{np.dtype(dtype).name}"
    domain = rbms.Domain("mountain-car", model_class=Returns(name, lambda y: y.astype(dtype)), **CAR)
    with pytest.raises(rbms.CallbackError, match=name) as excinfo:
        rbms.fit(domain, car_data)
    assert np.dtype(dtype).name in str(excinfo.value)


def test_non_array_is_a_value_error(car_data):
    """predict returning a list is a CallbackError naming the class."""
    domain = rbms.Domain("mountain-car", model_class=Returns("returns-list", lambda y: y.tolist()), **CAR)
    with pytest.raises(rbms.CallbackError, match="returns-list"):
        rbms.fit(domain, car_data)


def test_non_finite_prediction_everywhere_is_a_value_error(car_data):
    """A class predicting NaN everywhere cannot be fitted (MethodError from
    the fit, ML and RBMS alike) nor planned (MethodError from evaluate)."""
    nan = Returns("all-nan", lambda y: np.full_like(y, np.nan))
    domain = rbms.Domain("mountain-car", model_class=nan, **CAR)
    for method in ("ml", "rbms"):
        with pytest.raises(rbms.MethodError, match="finite"):
            rbms.fit(domain, car_data, method=method, budget=2)
    ok = rbms.Domain("mountain-car", model_class=Returns("all-nan", lambda y: y), **CAR)
    fit = rbms.fit(ok, car_data)
    with pytest.raises(rbms.MethodError, match="non-finite"):
        domain.evaluate(fit, rollouts=1)


def test_bad_model_class_is_rejected_when_the_domain_is_built():
    """A model class without predict or params, with a name that is not a
    string, or with an empty, inverted or infinitely wide parameter box is
    a CallbackError at Domain(...)."""

    class NoPredict:
        name = "no-predict"
        params = [rbms.Param("a", 0.0, 1.0)]

    class NoParams(rbms.ModelClass):
        name = "no-params"

        def predict(self, theta, states, actions):
            return states

    class Inverted(NoParams):
        name = "inverted"
        params = [rbms.Param("a", 1.0, 0.0)]

    class LogAtZero(NoParams):
        name = "log-at-zero"
        params = [rbms.Param("a", 0.0, 1.0, log=True)]

    class Unbounded(NoParams):
        """Finite ends, but a width of infinity: no point can be drawn in it."""

        name = "unbounded"
        params = [rbms.Param("a", -1e308, 1e308)]

    with pytest.raises(rbms.CallbackError, match="predict"):
        rbms.Domain("mountain-car", model_class=NoPredict())
    with pytest.raises(rbms.CallbackError, match="finite width"):
        rbms.Domain("mountain-car", model_class=Unbounded())

    class Nameless(rbms.ModelClass):
        """The base class's empty name: model files record the type's name."""

        params = [rbms.Param("a", 0.0, 1.0)]

        def predict(self, theta, states, actions):
            return states

    class Numbered(Nameless):
        name = 5

    with pytest.raises(rbms.CallbackError, match="`name` must be a string .*got 5$"):
        rbms.Domain("mountain-car", model_class=Numbered())
    # A class that keeps the base class's empty name is named by its type.
    assert rbms.Domain("mountain-car", model_class=Nameless()).model_class.endswith("Nameless")
    for cls in (NoParams, Inverted, LogAtZero, Unbounded):
        with pytest.raises(rbms.CallbackError, match=cls.name):
            rbms.Domain("mountain-car", model_class=cls())


# --- settings ----------------------------------------------------------------


@pytest.mark.parametrize(
    "domain, settings, key",
    [
        ("mountain-car", {"bogus": 1}, "bogus"),
        ("mountain-car", {"grid_x": "abc"}, "grid_x"),
        ("mountain-car", {"grid_x": -5}, "grid_x"),
        ("mountain-car", {"grid_x": 1}, "grid_x"),
        ("mountain-car", {"horizon": 0}, "horizon"),
        ("mountain-car", {"rock": float("nan")}, "rock"),
        ("mountain-car", {"rock": [1, 2]}, "rock"),
        ("cart-pole", {"wind_form": "nope"}, "wind_form"),
        ("hydro-cart-pole", {"grid_psi": 0}, "grid_psi"),
    ],
)
def test_bad_domain_setting_names_the_key(domain, settings, key):
    """A bad domain setting key or value is a SettingsError naming the key."""
    with pytest.raises(rbms.SettingsError, match=re.escape(key)):
        rbms.Domain(domain, **settings)


#: Integer arguments and settings out of range: each call, the name it
#: must give, and the range it must state ("from 0 to" the type's largest).
_OUT_OF_RANGE = [
    (lambda car, data: car.evaluate("true", rollouts=-1), "rollouts"),
    (lambda car, data: car.evaluate("true", seed=2**64), "seed"),
    (lambda car, data: car.collect(-1), "episodes"),
    (lambda car, data: car.collect(2, seed=-1), "seed"),
    (lambda car, data: rbms.fit(car, data, seed=-1), "seed"),
    (lambda car, data: rbms.fit_methods(car, data, ["ml"], seed=-1), "seed"),
    (lambda car, data: rbms.mfmc(car, data, "true", bootstrap=-1), "bootstrap"),
    (lambda car, data: rbms.mfmc(car, data, "true", seed=-1), "seed"),
    (lambda car, data: rbms.mfmc(car, data, "true", episodes_p=10**40), "episodes_p"),
    (lambda car, data: rbms.compare(car, data, "true", "true", bootstrap=-1), "bootstrap"),
    (lambda car, data: rbms.sensitivity(car, data, draws=-2), "draws"),
    (lambda car, data: car.simulation().reset(-1), "seed"),
]


@pytest.mark.parametrize("call, name", _OUT_OF_RANGE)
def test_an_integer_argument_out_of_range_names_itself_and_its_range(car, car_data, call, name):
    """A negative or oversized int for a count or a seed is a SettingsError
    (a ValueError) naming the argument and the range it must lie in, not
    an OverflowError naming nothing."""
    with pytest.raises(rbms.SettingsError, match=rf"`{name}` must be an integer from [01] to \d+, got -?\d+"):
        call(car, car_data)


@pytest.mark.parametrize("call, key", [
    (lambda car, data: rbms.fit(car, data, method="ml", budget=10**30), "budget"),
    (lambda car, data: rbms.Domain("mountain-car", horizon=2**70), "horizon"),
])
def test_an_oversized_integer_setting_names_the_key(car, car_data, call, key):
    """An integer setting beyond every integer type is a SettingsError
    naming the key, not an OverflowError."""
    with pytest.raises(rbms.SettingsError, match=rf"`{key}` must be an integer from"):
        call(car, car_data)


def test_collect_needs_at_least_one_episode(car):
    """collect(0) is a SettingsError naming episodes, as the command line
    refuses --episodes 0, rather than an empty dataset."""
    with pytest.raises(rbms.SettingsError, match=r"`episodes` must be an integer from 1 to"):
        car.collect(0)


def test_unknown_domain_lists_the_known_ones():
    """An unknown domain name is a SettingsError listing the built-in ones."""
    with pytest.raises(rbms.SettingsError, match="mountain-car"):
        rbms.Domain("moon-car")


@pytest.mark.parametrize(
    "settings, key",
    [
        ({"bogus": 1}, "bogus"),
        ({"search": "nope"}, "search"),
        ({"budget": -1}, "budget"),
        ({"budget": "many"}, "budget"),
        ({"starts": 0}, "starts"),
        ({"on_exhausted": "nope"}, "on_exhausted"),
    ],
)
def test_bad_fit_setting_names_the_key(car, car_data, settings, key):
    """A bad fit setting key or value is a SettingsError naming the key."""
    with pytest.raises(rbms.SettingsError, match=re.escape(key)):
        rbms.fit(car, car_data, method="rbms", **settings)


def test_bad_method(car, car_data):
    """An unknown method is a SettingsError listing the known ones; the
    true-model 'method' learns nothing and is refused."""
    with pytest.raises(rbms.SettingsError, match="ml-trimmed"):
        rbms.fit(car, car_data, method="maximum-likelihood")
    with pytest.raises(rbms.SettingsError, match="true"):
        rbms.fit(car, car_data, method="true-model")


# --- files -------------------------------------------------------------------


def test_bad_csv_names_file_and_line(tmp_path, car, car_data):
    """A CSV with a bad number on line 3 is a DataError naming the file,
    the line and the column."""
    good = tmp_path / "good.csv"
    car_data.to_csv(good, car)
    lines = good.read_text().splitlines()
    assert lines[0].startswith("# actions") and lines[1].startswith("episode,")
    fields = lines[2].split(",")
    fields[3] = "0.0.1"  # column `v` of the first transition
    lines[2] = ",".join(fields)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(rbms.DataError) as excinfo:
        rbms.Dataset.from_csv(bad, car)
    message = str(excinfo.value)
    assert str(bad) in message and "line 3" in message and "`v`" in message, message


def test_csv_of_another_domain_is_rejected(tmp_path, car):
    """A cart-pole CSV read as mountain-car data is a DataError about the
    header (or the declared actions), naming the file."""
    pole = rbms.Domain("cart-pole")
    path = tmp_path / "pole.csv"
    pole.collect(2).to_csv(path, pole)
    with pytest.raises(rbms.DataError, match=re.escape(str(path))):
        rbms.Dataset.from_csv(path, car)


def test_missing_csv_names_the_file(tmp_path, car):
    """A missing CSV file is a DataError naming the file."""
    path = tmp_path / "missing.csv"
    with pytest.raises(rbms.DataError, match=re.escape(str(path))):
        rbms.Dataset.from_csv(path, car)


def test_corrupted_model_file_names_the_file(tmp_path, car, car_data):
    """load_fit of a truncated (invalid JSON) model file is a ModelFileError
    naming the file; so is a valid file of another domain, and one with a
    parameter outside its box."""
    good = tmp_path / "fit.json"
    rbms.fit(car, car_data).save(good)
    bad = tmp_path / "corrupt.json"
    bad.write_text(good.read_text()[:120])
    with pytest.raises(rbms.ModelFileError, match=re.escape(str(bad))):
        rbms.load_fit(bad, car)
    with pytest.raises(rbms.ModelFileError, match=re.escape(str(good))):
        rbms.load_fit(good, rbms.Domain("cart-pole"))
    edited = json.loads(good.read_text())
    edited["parameters"]["theta1"] = 5.0  # outside its box [-0.03, 0]
    out_of_box = tmp_path / "box.json"
    out_of_box.write_text(json.dumps(edited))
    with pytest.raises(rbms.ModelFileError, match="theta1"):
        rbms.load_fit(out_of_box, car)


def test_fit_of_another_domain_is_refused(car, car_data):
    """A fit of another domain or model class passed to evaluate or mfmc is
    a MethodError, not a policy planned with the wrong model; neither Fit
    nor "true" is accepted from anything else."""
    fit = rbms.fit(car, car_data)
    pole = rbms.Domain("cart-pole")
    with pytest.raises(rbms.MethodError, match="cart-pole"):
        pole.evaluate(fit, rollouts=1)
    with pytest.raises(rbms.MethodError, match="cart-pole"):
        rbms.mfmc(pole, pole.collect(2), fit)
    numpy_car = rbms.Domain("mountain-car", model_class=MountainCarModel(), **CAR)
    with pytest.raises(rbms.MethodError, match="numpy-mountain-car"):
        numpy_car.evaluate(fit, rollouts=1)
    for wrong in ("false", 3, None):
        with pytest.raises(rbms.MethodError, match="Fit"):
            car.evaluate(wrong, rollouts=1)


# --- Ctrl-C ------------------------------------------------------------------


def _interrupted_fit(domain, data):
    """Run an RBMS fit that would take hours, send SIGINT 0.5 s in; return
    the seconds from the signal to the fit's return."""
    return _interrupted(lambda: rbms.fit(domain, data, method="rbms", budget=1_000_000, restarts=10))


def _interrupted(call):
    """Run `call` (which must take far longer than a second), send SIGINT
    0.5 s in; return the seconds from the signal to its KeyboardInterrupt."""
    sent = []

    def interrupt():
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)

    timer = threading.Timer(0.5, interrupt)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            call()
        returned = time.perf_counter()
    finally:
        timer.cancel()
    assert sent, "the call ended before the signal"
    return returned - sent[0]


@pytest.fixture
def default_sigint():
    """Python's default SIGINT handler (raise KeyboardInterrupt)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_ctrl_c_stops_a_long_rbms_fit(default_sigint):
    """Ctrl-C during a long RBMS fit (default 500 x 250 grid, a budget of a
    million evaluations, 10 restarts) raises KeyboardInterrupt within
    INTERRUPT_LATENCY seconds of the signal -- however many restarts are
    left -- and the domain fits normally afterwards."""
    domain = rbms.Domain("mountain-car", rock=0.005)
    data = domain.collect(30, seed=1)
    latency = _interrupted_fit(domain, data)
    assert latency < INTERRUPT_LATENCY, f"the fit returned {latency:.2f} s after Ctrl-C"
    assert rbms.fit(domain, data, method="ml").theta is not None


def test_ctrl_c_stops_long_rollouts_and_bootstraps_of_a_built_in_system(default_sigint):
    """With no Python callback to stop, the core itself is asked between
    chunks of episodes and between bootstrap resamples: evaluating twenty
    million rollouts, or ten million MFMC bootstrap resamples (minutes of
    work each), raises KeyboardInterrupt within INTERRUPT_LATENCY seconds
    of Ctrl-C (both used to finish first), and the domain works afterwards.
    (Collecting and ML's fit are stopped the same way; they are tested in
    the core, since minutes of collected data would not fit in memory.)"""
    domain = rbms.Domain("mountain-car", **CAR)
    data = domain.collect(40, seed=1)
    fit = rbms.fit(domain, data, method="ml")
    for name, call in [
        ("evaluate", lambda: domain.evaluate(fit, rollouts=20_000_000)),
        ("mfmc", lambda: rbms.mfmc(domain, data, fit, bootstrap=10_000_000)),
    ]:
        latency = _interrupted(call)
        assert latency < INTERRUPT_LATENCY, f"{name} returned {latency:.2f} s after Ctrl-C"
    assert domain.evaluate(fit, rollouts=5).rollouts == 5


def test_ctrl_c_stops_a_long_rbms_fit_with_a_numpy_class(default_sigint):
    """The same with the numpy model class, where the signal may arrive
    while Python code runs in predict on a worker thread: KeyboardInterrupt
    within INTERRUPT_LATENCY seconds, and the domain (and its class) work
    afterwards."""
    domain = rbms.Domain("mountain-car", model_class=MountainCarModel(), rock=0.005)
    data = domain.collect(30, seed=1)
    latency = _interrupted_fit(domain, data)
    assert latency < INTERRUPT_LATENCY, f"the fit returned {latency:.2f} s after Ctrl-C"
    assert rbms.fit(domain, data, method="ml").theta is not None
