"""Old names keep working for one release, each with a DeprecationWarning
that says what to write instead: ``episodes=`` of ``mfmc`` and ``compare``
(now ``episodes_p=``, the core's name) and a parameter of
``Domain.params`` unpacked or indexed as the tuple it was. (``domain=``
with action indices in ``Dataset.from_arrays`` is in ``test_data.py``.)"""

from __future__ import annotations

import numpy as np
import pytest

import rbms


def test_mfmc_episodes_is_episodes_p_with_a_warning(car, car_data):
    """``mfmc(episodes=4)`` warns and gives the estimate of
    ``episodes_p=4``; both at once is a SettingsError."""
    args = dict(on_exhausted="pessimistic", seed=2)
    new = rbms.mfmc(car, car_data, "true", episodes_p=4, **args)
    with pytest.warns(DeprecationWarning, match="episodes_p="):
        old = rbms.mfmc(car, car_data, "true", episodes=4, **args)
    np.testing.assert_array_equal(old.returns, new.returns)
    with pytest.raises(rbms.SettingsError, match="episodes_p only"):
        rbms.mfmc(car, car_data, "true", episodes=4, episodes_p=4, **args)


def test_compare_episodes_is_episodes_p_with_a_warning(car, car_data):
    """``compare(episodes=3)`` warns and compares as ``episodes_p=3``."""
    args = dict(bootstrap=40, on_exhausted="pessimistic", seed=1)
    new = rbms.compare(car, car_data, "true", "true", episodes_p=3, **args)
    with pytest.warns(DeprecationWarning, match="episodes_p="):
        old = rbms.compare(car, car_data, "true", "true", episodes=3, **args)
    np.testing.assert_array_equal(old.first.returns, new.first.returns)
    assert len(new.first.returns) == 3


def test_a_param_unpacked_or_indexed_as_a_tuple_warns(car):
    """``name, lo, hi, log = p`` and ``p[0]`` still give the fields of the
    ``rbms.Param`` that ``Domain.params`` now holds, with a warning naming
    the attributes to read instead."""
    p = car.params[0]
    assert isinstance(p, rbms.Param)
    with pytest.warns(DeprecationWarning, match=r"\.name, \.lo, \.hi and \.log"):
        name, lo, hi, log = p
    assert (name, lo, hi, log) == (p.name, p.lo, p.hi, p.log)
    with pytest.warns(DeprecationWarning, match="rbms.Param"):
        assert p[0] == p.name
