"""Fitting (ML, trimmed ML, RBMS, tabular), evaluating and MFMC, and the
numpy mountain-car class against the built-in one it re-implements."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import rbms
from conftest import CAR, PointMass, point_domain, point_task, point_true_step
from rbms.examples import MountainCarModel


def _value(entry):
    """An RBMS trace entry's MFMC value: the key `J`, as the `Fit.trace`
    docstring and the model file's trace name it (and nothing else)."""
    assert set(entry) == {"start", "theta", "J"}, f"trace entry {entry}"
    return entry["J"]


def _theta_vector(fit, domain):
    return np.array([fit.theta[p.name] for p in domain.params])


def test_methods_and_settings_are_listed():
    """The documented learners and fit settings are what the package lists."""
    assert rbms.methods() == [
        "true-model", "ml", "ml-trimmed", "rbms", "rbms-safe", "rbms-ps", "ml-tabular",
    ]
    assert rbms.fit_settings() == [
        "starts", "search", "restarts", "budget", "episodes_p", "on_exhausted", "mfmc_seed",
        "accept", "bootstrap", "confidence", "lipschitz", "sparsity_probes", "finalists",
        "finalist_replicates", "coarsen", "refine_budget",
    ]


@pytest.mark.parametrize(
    "method, canonical",
    [("ml", "ml"), ("ml-trimmed", "ml-trimmed"), ("rbms", "rbms"), ("ml-tabular", "ml-tabular"), ("tabular", "ml-tabular")],
)
def test_every_method_fits(car, car_data, method, canonical):
    """Every learner (and the `tabular` alias) returns a Fit with its
    canonical name; parametric fits have theta inside the class's box, the
    tabular fit has none; only RBMS has a trace; the fit can be evaluated."""
    fit = rbms.fit(car, car_data, method=method, budget=3)
    assert fit.method == canonical
    if canonical == "ml-tabular":
        assert fit.theta is None
    else:
        assert sorted(fit.theta) == ["theta1", "theta2"]
        for p in car.params:
            assert p.lo <= fit.theta[p.name] <= p.hi
    assert isinstance(fit.report, dict)
    assert (len(fit.trace) > 0) == (canonical == "rbms")
    e = car.evaluate(fit, rollouts=3)
    assert e.rollouts == 3 and -car.horizon <= e.mean <= 0


def test_rbms_trace_and_report(car, car_data):
    """RBMS starts from theta_ML (the first trace entry, start 0), spends at
    most `budget` fresh evaluations, and returns the best point it saw: its
    theta is a trace entry with the highest value, which is report["J"].
    (theta_ML is the ML fit's with the same seed: the seed also draws ML's
    starts.)"""
    ml = rbms.fit(car, car_data, method="ml", seed=3)
    fit = rbms.fit(car, car_data, method="rbms", budget=6, restarts=1, seed=3)
    trace = fit.trace
    assert trace[0]["start"] == 0
    assert trace[0]["theta"] == pytest.approx(ml.theta, rel=1e-12)
    assert {e["start"] for e in trace} <= {0, 1}
    distinct = {tuple(sorted(e["theta"].items())) for e in trace}
    assert len(distinct) <= 6
    assert fit.report["evaluations"] <= 6
    values = [_value(e) for e in trace if _value(e) is not None]
    best = max(values)
    assert fit.report["J"] == pytest.approx(best)
    assert any(e["theta"] == fit.theta and _value(e) == best for e in trace)


def test_fit_is_deterministic(car, car_data):
    """The same data, method, settings and seed give the same theta and
    trace; the seed matters to RBMS's restarts."""
    a = rbms.fit(car, car_data, method="rbms", budget=4, restarts=1, seed=5)
    b = rbms.fit(car, car_data, method="rbms", budget=4, restarts=1, seed=5)
    assert a.theta == b.theta
    assert a.trace == b.trace
    c = rbms.fit(car, car_data, method="rbms", budget=4, restarts=1, seed=6)
    assert [e["theta"] for e in c.trace if e["start"] == 1] != [e["theta"] for e in a.trace if e["start"] == 1]


def test_numpy_class_ml_matches_builtin_and_batches_calls():
    """The numpy MountainCarModel is the built-in class in numpy: on the
    same 300 episodes (rock=0.005) its ML theta equals the built-in's to
    1e-6 relative. And rbms calls predict in large batches: an ML fit makes
    few calls (< 1000) that together pass more rows than the dataset has,
    on average >= 10,000 rows per call -- not one call per transition --
    and none over 65,536 rows (the block that keeps numpy in cache), so
    the 120,000-transition dataset's residual is split."""
    largest = []

    class Recording(MountainCarModel):
        def predict(self, theta, states, actions):
            largest.append(len(actions))
            return super().predict(theta, states, actions)

    builtin = rbms.Domain("mountain-car", **CAR)
    numpy_domain = rbms.Domain("mountain-car", model_class=Recording(), **CAR)
    assert numpy_domain.model_class == "numpy-mountain-car"
    assert numpy_domain.params == builtin.params
    data = builtin.collect(300, seed=1)
    assert numpy_domain.callback_stats()["predict_calls"] == 0
    want = rbms.fit(builtin, data, method="ml")
    got = rbms.fit(numpy_domain, data, method="ml")
    np.testing.assert_allclose(_theta_vector(got, numpy_domain), _theta_vector(want, builtin), rtol=1e-6)
    stats = numpy_domain.callback_stats()
    assert set(stats) == {"predict_calls", "predict_rows", "task_calls", "task_rows", "act_calls"}
    assert 0 < stats["predict_calls"] < 1000
    assert stats["predict_rows"] > len(data)
    assert stats["predict_rows"] / stats["predict_calls"] >= 10_000
    assert max(largest) == 65_536 < len(data)
    assert stats["task_calls"] == 0  # the built-in task needs no Python
    assert builtin.callback_stats() == dict.fromkeys(stats, 0)


@pytest.mark.slow
def test_numpy_class_rbms_matches_builtin_and_beats_ml():
    """RBMS with the numpy class reaches the goal where ML cannot.

    With rock=0.005, 2500 collected episodes, the coarse 150 x 75 grid and
    method="rbms", budget=16, restarts=1, seed=1, we assert:

    - the numpy class's RBMS theta equals the built-in class's to 1e-6
      relative, and its true return (100 rollouts) is within 1.0 of the
      built-in RBMS policy's: the numpy class is the same model, so RBMS
      must make the same choices with it;
    - the ML policy (built-in class, same data) never reaches the goal
      (mean return -500: the rock pulls ML's gravity to the left valley's);
    - the numpy RBMS policy does: mean return >= -250 and at least 200
      above ML's.

    Not -150: on this coarse grid with a budget of 16, RBMS's best policy
    takes ~187 steps for both classes (the true-model planner on the same
    grid ~100); -150 needs the default grid or a larger budget, which would
    take minutes.
    """
    builtin = rbms.Domain("mountain-car", **CAR)
    numpy_domain = rbms.Domain("mountain-car", model_class=MountainCarModel(), **CAR)
    data = builtin.collect(2500, seed=1)
    settings = dict(method="rbms", seed=1, budget=16, restarts=1)
    rbms_builtin = rbms.fit(builtin, data, **settings)
    rbms_numpy = rbms.fit(numpy_domain, data, **settings)
    np.testing.assert_allclose(
        _theta_vector(rbms_numpy, numpy_domain), _theta_vector(rbms_builtin, builtin), rtol=1e-6
    )
    ml = rbms.fit(builtin, data, method="ml", seed=1)
    assert rbms_numpy.report["ml_parameters"] == pytest.approx(ml.theta, rel=1e-6)

    ml_return = builtin.evaluate(ml, rollouts=100, seed=1)
    builtin_return = builtin.evaluate(rbms_builtin, rollouts=100, seed=1)
    numpy_return = numpy_domain.evaluate(rbms_numpy, rollouts=100, seed=1)
    assert ml_return.mean == -500.0
    assert abs(numpy_return.mean - builtin_return.mean) <= 1.0
    assert numpy_return.mean >= -250.0
    assert numpy_return.mean >= ml_return.mean + 200.0


def test_fortran_ordered_prediction_is_read_by_index(car_data):
    """A float64 [N, d] prediction is the same prediction whatever its
    memory layout: a class returning a Fortran-ordered copy (or a
    transposed view) of the numpy class's result fits the same ML theta.
    (Reading it in memory order would scramble x and v.)"""

    class Fortran(MountainCarModel):
        name = "numpy-mountain-car-fortran"

        def predict(self, theta, states, actions):
            return np.asfortranarray(super().predict(theta, states, actions))

    class TransposedView(MountainCarModel):
        name = "numpy-mountain-car-transposed"

        def predict(self, theta, states, actions):
            return np.ascontiguousarray(super().predict(theta, states, actions).T).T

    want = rbms.fit(rbms.Domain("mountain-car", model_class=MountainCarModel(), **CAR), car_data)
    for cls in (Fortran, TransposedView):
        domain = rbms.Domain("mountain-car", model_class=cls(), **CAR)
        got = rbms.fit(domain, car_data)
        assert got.theta == pytest.approx(want.theta, rel=1e-9), cls.name


def test_save_load_round_trip(tmp_path, car, car_data):
    """Fit.save writes the CLI's model file and load_fit reads back the
    same fit: method, report and theta bit for bit (a model file must
    reproduce the policy exactly), and hence the same evaluation."""
    for method in ("ml", "rbms"):
        fit = rbms.fit(car, car_data, method=method, budget=3)
        path = tmp_path / f"{method}.json"
        fit.save(path)
        text = json.loads(path.read_text())
        assert text["domain"] == "mountain-car" and text["model_class"] == "standard-mountain-car"
        back = rbms.load_fit(path, car)
        assert back.method == fit.method
        assert back.report == fit.report
        assert back.theta == fit.theta, f"{method}: {back.theta!r} != {fit.theta!r}"
        np.testing.assert_array_equal(car.evaluate(back, rollouts=5).returns, car.evaluate(fit, rollouts=5).returns)


def test_load_fit_reads_parameters_exactly(tmp_path, car, car_data):
    """load_fit reads a model file's parameters exactly as written: for 100
    values spread over theta1's box, written by Python's json (shortest
    round-trip repr), the loaded theta1 is that float bit for bit. A model
    file that moves a parameter by an ulp on reading does not reproduce its
    fit."""
    path = tmp_path / "ml.json"
    rbms.fit(car, car_data).save(path)
    model = json.loads(path.read_text())
    wrong = []
    for x in np.random.default_rng(0).uniform(-0.03, 0.0, 100).tolist() + [-0.009572455403961469]:
        model["parameters"]["theta1"] = x
        path.write_text(json.dumps(model))
        got = rbms.load_fit(path, car).theta["theta1"]
        if got != x:
            wrong.append((x, got))
    assert not wrong, f"{len(wrong)} of 101 values read back differently, e.g. {wrong[:3]}"


def test_tabular_fit_is_saved_against_its_csv(tmp_path, car, car_data):
    """A tabular model is rebuilt from its dataset file: saving one fitted
    on arrays is a ModelFileError saying so; one fitted on Dataset.from_csv
    saves and loads back to the same policy."""
    with pytest.raises(rbms.ModelFileError, match="from_csv"):
        rbms.fit(car, car_data, method="tabular").save(tmp_path / "t.json")
    csv = tmp_path / "d.csv"
    car_data.to_csv(csv, car)
    data = rbms.Dataset.from_csv(csv, car)
    fit = rbms.fit(car, data, method="tabular")
    fit.save(tmp_path / "t.json")
    back = rbms.load_fit(tmp_path / "t.json", car)
    assert back.method == "ml-tabular" and back.theta is None
    np.testing.assert_array_equal(car.evaluate(back, rollouts=5).returns, car.evaluate(fit, rollouts=5).returns)


def test_a_tabular_fit_is_not_saved_against_a_file_that_changed(tmp_path, car, car_data, monkeypatch):
    """The saved file records its dataset's hash, and loading rebuilds the
    table from the dataset: had the CSV changed since it was read, the
    file would describe another model. Saving is then refused; a loaded
    tabular fit keeps the dataset's real path (recorded relative to the
    model file), so saving it elsewhere, from another directory, still
    names the right data."""
    csv = tmp_path / "d.csv"
    car_data.to_csv(csv, car)
    fit = rbms.fit(car, rbms.Dataset.from_csv(csv, car), method="tabular")
    car.collect(5, seed=9).to_csv(csv, car)
    with pytest.raises(rbms.ModelFileError, match="written to since it was read"):
        fit.save(tmp_path / "t.json")
    models = tmp_path / "models"
    models.mkdir()
    car_data.to_csv(models / "d.csv", car)
    rbms.fit(car, rbms.Dataset.from_csv(models / "d.csv", car), method="tabular").save(models / "t.json")
    monkeypatch.chdir(tmp_path)
    loaded = rbms.load_fit("models/t.json", car)
    loaded.save("again.json")
    again = rbms.load_fit("again.json", car)
    np.testing.assert_array_equal(car.evaluate(again, rollouts=5).returns, car.evaluate(loaded, rollouts=5).returns)
    # Read by a relative path, then saved from another directory: the
    # dataset is still found.
    relative = rbms.fit(car, rbms.Dataset.from_csv("models/d.csv", car), method="tabular")
    monkeypatch.chdir(models)
    relative.save("from-inside.json")
    inside = rbms.load_fit("from-inside.json", car)
    np.testing.assert_array_equal(car.evaluate(inside, rollouts=5).returns, car.evaluate(loaded, rollouts=5).returns)


def test_evaluation_statistics(car):
    """Evaluation reports `rollouts` returns (a float64 array) with mean =
    their mean, stderr = their standard error, mean_steps = the mean
    episode length (-return for the mountain car's -1 per step); the same
    seed repeats them; the true-model planner reaches the goal."""
    e = car.evaluate("true", rollouts=20, seed=3)
    r = e.returns
    assert isinstance(r, np.ndarray) and r.dtype == np.float64
    assert e.rollouts == len(r) == 20
    assert e.mean == pytest.approx(r.mean())
    assert e.stderr == pytest.approx(r.std(ddof=1) / np.sqrt(len(r)))
    assert e.mean_steps == pytest.approx(-e.mean)
    assert e.mean > -200
    np.testing.assert_array_equal(car.evaluate("true", rollouts=20, seed=3).returns, r)
    assert not np.array_equal(car.evaluate("true", rollouts=20, seed=4).returns, r)


def test_mfmc_estimate(car, car_data):
    """MFMC from logged data: `episodes_p` artificial episodes whose returns
    (a float64 array) average to .mean, matches at finite distances,
    transitions used, the same seed gives the same estimate, and
    sparsity_probes adds alpha_pT."""
    m = rbms.mfmc(car, car_data, "true", episodes_p=4, on_exhausted="pessimistic", seed=2)
    assert isinstance(m.returns, np.ndarray) and m.returns.dtype == np.float64
    assert len(m.returns) == 4
    assert m.mean == pytest.approx(np.mean(m.returns))
    assert -car.horizon <= m.mean <= 0
    assert m.transitions_used > 0
    assert 0 <= m.mean_match_distance <= m.max_match_distance < np.inf
    assert m.alpha_pt is None
    again = rbms.mfmc(car, car_data, "true", episodes_p=4, on_exhausted="pessimistic", seed=2)
    np.testing.assert_array_equal(again.returns, m.returns)
    probed = rbms.mfmc(car, car_data, "true", episodes_p=4, on_exhausted="pessimistic", seed=2, sparsity_probes=5)
    assert probed.alpha_pt is not None and probed.alpha_pt >= 0


def test_mfmc_exhaustion_rules(car):
    """When the data run out, on_exhausted="fail" is a DataError saying so
    and "pessimistic" fills the episodes with the worst reward and counts
    them; an unknown rule is a SettingsError listing the known ones."""
    few = car.collect(3, seed=0)
    with pytest.raises(rbms.DataError, match="ran out of data"):
        rbms.mfmc(car, few, "true", episodes_p=20, on_exhausted="fail")
    m = rbms.mfmc(car, few, "true", episodes_p=20, on_exhausted="pessimistic")
    assert m.exhausted_episodes > 0
    assert m.mean >= -car.horizon
    with pytest.raises(rbms.SettingsError, match="pessimistic"):
        rbms.mfmc(car, few, "true", on_exhausted="optimistic")


def test_fit_methods_gives_each_fit_and_shares_the_ml_fit(car_data):
    """fit_methods returns, by the names given, the same fits as separate
    fit calls (parameters and reports), and does the shared work once: with
    a numpy class, ML and RBMS together ask predict for fewer rows than the
    two fits alone, by exactly one ML fit (RBMS starts from ML's fit)."""
    settings = dict(budget=4, restarts=0, accept="always")

    def fresh():
        return rbms.Domain("mountain-car", model_class=MountainCarModel(), **CAR)

    alone_domain = fresh()
    ml = rbms.fit(alone_domain, car_data, method="ml", seed=3, **settings)
    ml_rows = alone_domain.callback_stats()["predict_rows"]
    rb = rbms.fit(alone_domain, car_data, method="rbms", seed=3, **settings)
    alone_rows = alone_domain.callback_stats()["predict_rows"]

    shared_domain = fresh()
    fits = rbms.fit_methods(shared_domain, car_data, ["ml", "rbms"], seed=3, **settings)
    shared_rows = shared_domain.callback_stats()["predict_rows"]
    assert list(fits) == ["ml", "rbms"]
    assert fits["ml"].theta == ml.theta and fits["rbms"].theta == rb.theta
    for got, want in [(fits["ml"], ml), (fits["rbms"], rb)]:
        g, w = dict(got.report), dict(want.report)
        g.pop("wall_seconds", None), w.pop("wall_seconds", None)
        assert g == w
    assert alone_rows - shared_rows == ml_rows

    with pytest.raises(rbms.SettingsError, match="named twice"):
        rbms.fit_methods(shared_domain, car_data, ["rbms-ps", "policy-search"])
    with pytest.raises(rbms.SettingsError, match="learns nothing"):
        rbms.fit_methods(shared_domain, car_data, ["ml", "true-model"])


def test_fit_methods_keys_are_the_names_given(car, car_data):
    """fit_methods' dict is keyed by the names as given, aliases too, so
    fits["tabular"] finds the fit asked for as "tabular"; each Fit still
    says its canonical method."""
    fits = rbms.fit_methods(car, car_data, ["tabular", "ml"])
    assert list(fits) == ["tabular", "ml"]
    assert fits["tabular"].method == "ml-tabular" and fits["ml"].method == "ml"


class _LogGain(rbms.ModelClass):
    """The point mass with its gain searched on a log scale over a hundred
    decades: almost all of that box is gains too small to change a
    prediction."""

    name = "log-gain"
    params = [rbms.Param("gain", 1e-100, 3.0, log=True)]

    def predict(self, theta, states, actions):
        return PointMass().predict(theta, states, actions)


def test_a_parameter_the_data_do_not_determine_is_warned_of_once():
    """ML's fit from the log box's centre (a gain of 1.7e-50) cannot move:
    no prediction changes there. The fit is returned, with a FitWarning
    naming the parameter and its value (once for ML and RBMS, which share
    the fit), and the report lists it; a fit the data determine warns of
    nothing."""
    domain = rbms.Domain.custom(point_task(), _LogGain(), grid=[21, 21], true_step=point_true_step)
    data = domain.collect(20, seed=1)
    with pytest.warns(rbms.FitWarning, match=r"does not determine `gain` \(at 1\.7321e-50\)") as caught:
        fits = rbms.fit_methods(domain, data, ["ml", "rbms"], budget=4)
    assert len(caught) == 1
    assert fits["ml"].report["undetermined"] == {"gain": fits["ml"].theta["gain"]}
    assert fits["rbms"].report["ml_undetermined"] == {"gain": fits["ml"].theta["gain"]}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = rbms.fit(point_domain(), data, method="ml")
    assert "undetermined" not in fit.report
