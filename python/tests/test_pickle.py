"""Domains, datasets and fits pickle, so they cross process boundaries
(`multiprocessing`, `concurrent.futures`, joblib) and caches: what comes
back is the same domain, the same transitions and the same fit, checked
again on the way in as a file would be."""

from __future__ import annotations

import copy
import multiprocessing
import pickle
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import rbms
from rbms.examples import MountainCarModel, SwitchingLinePolicy
from conftest import CAR, POINT_HORIZON, PointMass, assert_arrays_equal, point_domain, point_task, point_true_step


def _round_trip(obj):
    return pickle.loads(pickle.dumps(obj))


def test_a_built_in_domain_and_its_data_and_fits_come_back_the_same(car, car_data):
    """Settings, transitions (steps and action count included) and each
    fit's method, parameters and report survive; the unpickled fit plans
    the same policy, so its true return is the original's to the bit."""
    fits = rbms.fit_methods(car, car_data, ["ml", "rbms"], budget=8)
    domain, data, back = _round_trip((car, car_data, fits))
    assert domain.settings == car.settings
    assert domain.name == car.name
    assert_arrays_equal(data.to_arrays(), car_data.to_arrays())
    assert (len(data), data.episodes, data.dim) == (len(car_data), car_data.episodes, car_data.dim)
    for method, fit in fits.items():
        again = back[method]
        assert (again.method, again.theta, again.report) == (fit.method, fit.theta, fit.report)
        assert again.trace == fit.trace
        assert domain.evaluate(again, rollouts=5, seed=3).returns.tolist() == car.evaluate(fit, rollouts=5, seed=3).returns.tolist()
    # The unpickled data fit on the unpickled domain as the originals do.
    assert rbms.fit(domain, data, method="ml").theta == fits["ml"].theta


def test_steps_are_kept_exactly(tmp_path, car):
    """Steps that do not start at 0 or skip (a log with dropped frames)
    come back as they were, not renumbered."""
    base = car.collect(3, seed=2).to_arrays()
    n = len(base["rewards"])
    arrays = {k: base[k] for k in ("observations", "rewards", "next_observations", "terminated", "truncated", "episode_ids")}
    data = rbms.Dataset.from_arrays(actions=np.zeros(n, int), **arrays)
    path = tmp_path / "gaps.csv"
    data.to_csv(path, car)
    lines = path.read_text().splitlines()
    # Renumber every step to 10 + 3 k: gaps, and no step 0.
    out, per_episode = lines[:2], {}
    for line in lines[2:]:
        fields = line.split(",")
        k = per_episode.get(fields[0], 0)
        per_episode[fields[0]] = k + 1
        fields[1] = str(10 + 3 * k)
        out.append(",".join(fields))
    path.write_text("\n".join(out) + "\n")
    read = rbms.Dataset.from_csv(path, car)
    back = _round_trip(read)
    assert_arrays_equal(back.to_arrays(), read.to_arrays())
    assert back.to_arrays()["steps"][0] == 10


def test_a_custom_domain_pickles_with_its_numpy_classes():
    """A custom domain is rebuilt from the task, classes and functions it
    was made with (module-level objects, pickled by reference): the
    unpickled one collects the same data and fits the same parameters."""
    point = point_domain()
    data = point.collect(20, seed=4)
    again = _round_trip(point)
    assert again.name == "point-mass"
    assert_arrays_equal(again.collect(20, seed=4).to_arrays(), data.to_arrays())
    assert rbms.fit(again, data, method="ml").theta == rbms.fit(point, data, method="ml").theta


def test_a_built_in_domain_with_your_classes_pickles_with_them():
    """A built-in domain with a numpy model class and a policy class swapped
    in comes back with the same classes, and fits as the original does."""
    car = rbms.Domain(
        "mountain-car", model_class=MountainCarModel(), policy_class=SwitchingLinePolicy(), **CAR
    )
    again = _round_trip(car)
    assert (again.model_class, again.policy_class) == (car.model_class, car.policy_class)
    data = car.collect(10, seed=3)
    assert rbms.fit(again, data, method="ml").theta == rbms.fit(car, data, method="ml").theta


def test_a_domain_whose_class_does_not_pickle_says_so():
    """A class defined in a function cannot be pickled by reference:
    pickling its domain raises pickle's own error naming it."""

    class Local(rbms.ModelClass):
        name = "local"
        params = [rbms.Param("gain", 0.1, 3.0)]

        def predict(self, theta, states, actions):
            return states

    domain = point_domain(model_class=Local())
    with pytest.raises((pickle.PicklingError, AttributeError), match="Local"):
        pickle.dumps(domain)


def test_a_domain_pickles_as_it_was_built_not_as_its_arguments_are_now():
    """Arguments changed after a domain was made (a settings list, a task's
    field, a weights array) change nothing of the live domain, and so
    nothing of the one that unpickles."""
    actions = [-1.0, 0.0, 1.0]
    hydro = rbms.Domain("hydro-cart-pole", actions=actions)
    actions[0] = -0.5
    assert _round_trip(hydro).action_values == hydro.action_values == [-1.0, 0.0, 1.0]
    task = point_task()
    weights = np.array([1.0, 2.0])
    point = rbms.Domain.custom(task, PointMass(), grid=[41, 41], distance_weights=weights, true_step=point_true_step)
    task.horizon, weights[1] = 5, 50.0
    again = _round_trip(point)
    assert again.horizon == point.horizon == POINT_HORIZON
    data = point.collect(10, seed=2)
    fit = rbms.fit(point, data, method="ml")
    assert rbms.mfmc(again, data, fit).returns.tolist() == rbms.mfmc(point, data, fit).returns.tolist()


def test_a_tabular_fit_is_refused_saying_why(tmp_path, car, car_data):
    """A tabular model is rebuilt from its dataset file, which another
    process may not see as it was fitted (or, for arrays, at all): pickling
    one is refused with the reason and what to do instead."""
    tabular = rbms.fit(car, car_data, method="ml-tabular")
    with pytest.raises(rbms.ModelFileError, match="tabular fit cannot be pickled.*pickle the Dataset"):
        pickle.dumps(tabular)
    path = tmp_path / "car.csv"
    car_data.to_csv(path, car)
    from_file = rbms.fit(car, rbms.Dataset.from_csv(path, car), method="ml-tabular")
    with pytest.raises(rbms.ModelFileError, match="tabular fit cannot be pickled"):
        pickle.dumps(from_file)
    # A copy in this process needs no file: it copies, and plans the same.
    for fit in (tabular, from_file):
        shallow = copy.copy(fit)
        domain, deep = copy.deepcopy((car, fit))
        want = car.evaluate(fit, rollouts=3).returns.tolist()
        assert car.evaluate(shallow, rollouts=3).returns.tolist() == want
        assert domain.evaluate(deep, rollouts=3).returns.tolist() == want


def test_a_tampered_pickle_is_checked_like_arrays():
    """Unpickling validates the transitions: a pickled dataset whose row
    is given twice is refused as `from_arrays` would refuse it."""
    data = rbms.Domain("mountain-car", **CAR).collect(2, seed=1)
    rebuild, (state,) = data.__reduce__()
    state = {k: (np.concatenate([v[:1], v]) if isinstance(v, np.ndarray) else v) for k, v in state.items()}
    with pytest.raises(rbms.DataError, match="step 0 comes after its step 0"):
        rebuild(state)


def _fit_in_worker(domain, data):
    return rbms.fit(domain, data, method="ml")


def test_a_fit_made_in_a_worker_process_comes_back(car, car_data):
    """The use pickling is for: a domain and data sent to a fresh (spawned)
    process, and the Fit it returns, equal to one made here."""
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
        fit = pool.submit(_fit_in_worker, car, car_data).result(timeout=120)
    here = rbms.fit(car, car_data, method="ml")
    assert (fit.method, fit.theta) == (here.method, here.theta)
