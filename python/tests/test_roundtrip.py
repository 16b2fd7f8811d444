"""Every file rbms writes reads back into the same value: a model file
whose report holds infinite numbers (`alpha_pT` and the margin `2 C
alpha_pT` of the `margin` rule on data too few for `p T` transitions per
pool) is read by `load_fit` into the same report, with the infinities as
Python floats; datasets round-trip through CSV exactly."""

from __future__ import annotations

import json
import math

import numpy as np

import rbms
from conftest import CAR, assert_arrays_equal


def test_a_report_with_infinite_numbers_reads_back(tmp_path):
    """The reproduction of the unreadable model file: 5 episodes, `margin`
    with C = 1, budget 20. The file spells the infinities as strings and
    `load_fit` gives back the same report."""
    car = rbms.Domain("mountain-car", **CAR)
    data = car.collect(5, seed=3)
    fit = rbms.fit(car, data, method="rbms", accept="margin", lipschitz=1.0, budget=20)
    selection = fit.report["selection"]
    assert selection["alpha_pt"] == math.inf and selection["margin"] == math.inf, selection
    path = tmp_path / "m.json"
    fit.save(path)
    written = json.loads(path.read_text())
    assert written["format"] == "rbms-model/2"
    assert written["fit"]["selection"]["alpha_pt"] == "Infinity"
    back = rbms.load_fit(path, car)
    assert back.report == fit.report
    assert back.theta == fit.theta
    assert back.trace == fit.trace


def test_datasets_round_trip_through_csv_bit_for_bit(tmp_path):
    """Extreme finite values (subnormals, the largest doubles, negative
    zero) survive a CSV round trip exactly."""
    car = rbms.Domain("mountain-car", **CAR)
    edge = np.array([[5e-324, -0.0], [1.7976931348623157e308, -2.2250738585072014e-308], [0.1, 1 / 3]])
    columns = {
        "observations": edge,
        "actions": np.array([0, 1, 0]),
        "rewards": np.array([-1.0, 1e-300, -1e300]),
        "next_observations": edge[::-1].copy(),
        "terminated": np.array([False, False, True]),
        "truncated": np.array([False, False, False]),
    }
    data = rbms.Dataset.from_arrays(**columns)
    path = tmp_path / "d.csv"
    data.to_csv(path, car)
    back = rbms.Dataset.from_csv(path, car).to_arrays()
    assert_arrays_equal(back, data.to_arrays())
    assert np.signbit(back["observations"][0, 1])
