"""`rbms.Dataset`: arrays, CSV files and Minari-style episodes all hold
the same transitions, and collecting is reproducible."""

from __future__ import annotations

import numpy as np
import pytest

import rbms
from conftest import ALL_COLUMNS, COLUMNS, PointMass, assert_arrays_equal, point_task


def _random_arrays(rng, n=40, d=3, actions=3):
    """Arbitrary transitions (not a real system's) in 4 episodes, the last
    truncated, one terminated."""
    ids = np.repeat([0, 1, 2, 3], n // 4)
    terminated = np.zeros(n, bool)
    truncated = np.zeros(n, bool)
    ends = np.flatnonzero(np.diff(ids)).tolist() + [n - 1]
    terminated[ends[1]] = True
    truncated[[ends[0], ends[2], ends[3]]] = True
    return {
        "observations": rng.normal(size=(n, d)),
        "actions": rng.integers(0, actions, size=n),
        "rewards": rng.normal(size=n),
        "next_observations": rng.normal(size=(n, d)),
        "terminated": terminated,
        "truncated": truncated,
        "episode_ids": ids,
    }


def _episodes_of(arrays):
    """Split a collected dataset's columns into Minari-style episodes
    (observations[T+1, d], actions[T], rewards[T], terminations[T],
    truncations[T])."""
    ids = arrays["episode_ids"]
    out = []
    for e in np.unique(ids):
        rows = np.flatnonzero(ids == e)
        obs = arrays["observations"][rows]
        last = arrays["next_observations"][rows[-1]]
        # Within an episode each transition starts where the previous ended.
        np.testing.assert_array_equal(obs[1:], arrays["next_observations"][rows[:-1]])
        out.append(
            {
                "observations": np.vstack([obs, last]),
                "actions": arrays["actions"][rows],
                "rewards": arrays["rewards"][rows],
                "terminations": arrays["terminated"][rows],
                "truncations": arrays["truncated"][rows],
            }
        )
    return out


def test_from_arrays_to_arrays_round_trip():
    """Arrays -> Dataset -> to_arrays gives back every column exactly
    (float64 states and rewards, int64 actions and ids, bool flags), with
    steps counted from 0 within each episode."""
    a = _random_arrays(np.random.default_rng(0))
    data = rbms.Dataset.from_arrays(**a)
    assert len(data) == 40 and data.episodes == 4 and data.dim == 3
    got = data.to_arrays()
    assert set(got) == set(ALL_COLUMNS)
    assert_arrays_equal(got, a, keys=COLUMNS + ("episode_ids",))
    np.testing.assert_array_equal(got["steps"], np.tile(np.arange(10), 4))
    assert got["observations"].dtype == np.float64
    assert got["actions"].dtype == np.int64
    assert got["terminated"].dtype == np.bool_


def test_from_arrays_accepts_lists_and_other_dtypes():
    """Lists and other numeric dtypes are read as the documented dtypes."""
    a = _random_arrays(np.random.default_rng(1), n=8, d=2, actions=2)
    lists = {k: v.tolist() for k, v in a.items()}
    lists["observations"] = np.asarray(a["observations"], np.float32)
    data = rbms.Dataset.from_arrays(**lists)
    got = data.to_arrays()
    np.testing.assert_array_equal(got["observations"], a["observations"].astype(np.float32).astype(np.float64))
    assert_arrays_equal(got, a, keys=("actions", "rewards", "next_observations", "terminated", "truncated"))


def test_default_episode_ids_split_after_every_end():
    """Without episode_ids, a new episode starts after every terminated or
    truncated transition (and only there); steps restart at 0."""
    n = 7
    terminated = np.array([0, 1, 0, 0, 0, 0, 0], bool)
    truncated = np.array([0, 0, 0, 1, 0, 0, 1], bool)
    data = rbms.Dataset.from_arrays(
        np.arange(2 * n, dtype=float).reshape(n, 2),
        np.zeros(n, int),
        np.zeros(n),
        np.arange(2 * n, dtype=float).reshape(n, 2) + 1,
        terminated,
        truncated,
    )
    got = data.to_arrays()
    np.testing.assert_array_equal(got["episode_ids"], [0, 0, 1, 1, 2, 2, 2])
    np.testing.assert_array_equal(got["steps"], [0, 1, 0, 1, 0, 1, 2])
    assert data.episodes == 3


def test_interleaved_episodes_count_their_own_steps():
    """Rows of several episodes interleaved (a vectorised environment's log)
    keep each episode's own step count, not a count restarted at every
    change of id."""
    a = _random_arrays(np.random.default_rng(2), n=8, d=2, actions=2)
    a["episode_ids"] = np.array([0, 1, 0, 1, 1, 0, 0, 1])
    a["terminated"][:] = False
    a["truncated"][:] = False
    a["truncated"][[6, 7]] = True
    got = rbms.Dataset.from_arrays(**a).to_arrays()
    np.testing.assert_array_equal(got["steps"], [0, 0, 1, 1, 2, 2, 3, 3])


def test_an_episode_id_reused_after_its_end_is_refused():
    """Two logs numbered from 0, concatenated: the second log's episode 0
    would silently join the first's (one episode to the bootstrap and to
    `episodes`), so it is refused at its first row, whichever flag ended
    the first."""
    a = _random_arrays(np.random.default_rng(3))
    both = {k: np.concatenate([v, v]) for k, v in a.items()}
    with pytest.raises(rbms.DataError, match=r"transition 40: episode 0 goes on after it ended \(`truncated` is 1 at its step 9\)"):
        rbms.Dataset.from_arrays(**both)
    # Numbered apart, the same rows are eight episodes.
    both["episode_ids"] = np.concatenate([a["episode_ids"], a["episode_ids"] + 4])
    assert rbms.Dataset.from_arrays(**both).episodes == 8


def test_data_of_one_domain_are_not_fitted_on_another_with_other_actions_or_states(tmp_path):
    """Data collected with five actions, handed to a domain of 21: index 1
    would mean -0.9 instead of -0.5, so fitting, estimating and writing
    them are refused, naming both action sets; and so are data of another
    state space of the same dimension. Data read for the domain itself
    pass."""
    five = rbms.Domain("hydro-cart-pole", actions=[-1.0, -0.5, 0.0, 0.5, 1.0])
    full = rbms.Domain("hydro-cart-pole")
    data = five.collect(3, seed=1)
    says = r"domain `hydro-cart-pole`, with actions \[-1, -0.5, 0, 0.5, 1\]; domain `hydro-cart-pole` has actions \[-1, -0.9"
    with pytest.raises(rbms.DataError, match=says):
        rbms.fit(full, data, method="ml")
    with pytest.raises(rbms.DataError, match=says):
        data.to_csv(tmp_path / "x.csv", full)
    assert not (tmp_path / "x.csv").exists()
    assert rbms.fit(five, data, method="ml").method == "ml"
    pole = rbms.Domain("cart-pole").collect(2, seed=1)
    with pytest.raises(rbms.DataError, match=r"domain `cart-pole`, with actions \[-5, 5\]; domain `hydro-cart-pole`"):
        rbms.fit(full, pole, method="ml")
    # The point mass's task with its states renamed: the same actions.
    point, renamed = point_task(), point_task()
    renamed.state_names = ["p", "q"]
    arrays = _random_arrays(np.random.default_rng(4), n=8, d=2, actions=2)
    arrays["actions"] = np.array([-1.0, 1.0])[arrays["actions"]]  # action values
    logged = rbms.Dataset.from_arrays(**arrays, domain=rbms.Domain.custom(renamed, PointMass(), grid=[5, 5], name="pq"))
    with pytest.raises(rbms.DataError, match=r"domain `pq`, with states \[p, q\]; domain `point` has states \[x, v\]"):
        rbms.fit(rbms.Domain.custom(point, PointMass(), grid=[5, 5], name="point"), logged, method="ml")


def test_default_episode_ids_match_collected(car, car_data):
    """Dropping a collected dataset's episode ids and letting from_arrays
    infer them recovers the same episodes (collected episodes end only by
    termination or truncation)."""
    a = car_data.to_arrays()
    inferred = rbms.Dataset.from_arrays(**{k: a[k] for k in COLUMNS})
    assert inferred.episodes == car_data.episodes == 30
    assert_arrays_equal(inferred.to_arrays(), a)


def test_csv_round_trip(tmp_path, car, car_data):
    """to_csv -> from_csv gives back every column bit for bit (floats are
    written with enough digits to read back exactly)."""
    path = tmp_path / "car.csv"
    car_data.to_csv(path, car)
    header = path.read_text().splitlines()[:2]
    assert header[1] == "episode,step,x,v,action,reward,next_x,next_v,terminated,truncated"
    back = rbms.Dataset.from_csv(path, car)
    assert len(back) == len(car_data)
    assert_arrays_equal(back.to_arrays(), car_data.to_arrays())
    # And str paths work as well as pathlib paths.
    assert len(rbms.Dataset.from_csv(str(path), car)) == len(car_data)


def test_a_csv_line_given_twice_is_refused_at_its_line_and_step(tmp_path, car, car_data):
    """A line copied twice into a log would be one transition counted twice
    (twice the weight in ML's fit, two MFMC matches); it is refused naming
    the file, the copy's line and the `step` column."""
    path = tmp_path / "car.csv"
    car_data.to_csv(path, car)
    lines = path.read_text().splitlines(keepends=True)
    # Lines: declaration, header, then transitions; copy the third one.
    lines.insert(5, lines[4])
    path.write_text("".join(lines))
    with pytest.raises(rbms.DataError, match=r"car\.csv: line 6: column `step`: episode 0's step 2 comes after its step 2"):
        rbms.Dataset.from_csv(path, car)


def test_csv_round_trip_four_dimensional(tmp_path):
    """The CSV round trip holds for a 4-D domain (cart-pole) too."""
    pole = rbms.Domain("cart-pole")
    data = pole.collect(5, seed=2)
    path = tmp_path / "pole.csv"
    data.to_csv(path, pole)
    assert_arrays_equal(rbms.Dataset.from_csv(path, pole).to_arrays(), data.to_arrays())


def test_from_episodes_equals_from_arrays(car, car_data):
    """Minari-style episodes built from a collected dataset give the same
    Dataset as from_arrays of its columns: same transitions, episode ids
    0..n-1 and steps; with domain=, their actions are action values, as
    for from_arrays."""
    a = car_data.to_arrays()
    episodes = _episodes_of(a)
    assert len(episodes) == 30
    from_eps = rbms.Dataset.from_episodes(episodes)
    from_arr = rbms.Dataset.from_arrays(**{k: a[k] for k in COLUMNS}, episode_ids=a["episode_ids"])
    assert_arrays_equal(from_eps.to_arrays(), from_arr.to_arrays())
    assert_arrays_equal(from_eps.to_arrays(), a)
    values = np.asarray(car.action_values)
    logged = [dict(e, actions=values[e["actions"]]) for e in episodes]
    assert_arrays_equal(rbms.Dataset.from_episodes(logged, domain=car).to_arrays(), a)
    # A generator of duck-typed mappings is accepted too.

    class Episode:
        def __init__(self, d):
            self.d = d

        def __getitem__(self, key):
            return self.d[key]

    duck = rbms.Dataset.from_episodes(Episode(e) for e in episodes)
    assert_arrays_equal(duck.to_arrays(), a)


def test_from_episodes_checks_lengths():
    """An episode whose observations are not one longer than its actions is
    a ValueError naming the episode; so is a missing key."""
    ep = {
        "observations": np.zeros((4, 2)),
        "actions": np.zeros(4, int),
        "rewards": np.zeros(4),
        "terminations": np.zeros(4, bool),
        "truncations": np.zeros(4, bool),
    }
    with pytest.raises(ValueError, match="episode 0"):
        rbms.Dataset.from_episodes([ep])
    good = dict(ep, actions=np.zeros(3, int), rewards=np.zeros(3), terminations=np.zeros(3, bool), truncations=np.zeros(3, bool))
    assert len(rbms.Dataset.from_episodes([good])) == 3
    missing = {k: v for k, v in good.items() if k != "rewards"}
    with pytest.raises(ValueError, match="rewards"):
        rbms.Dataset.from_episodes([good, missing])


def test_from_arrays_validation():
    """Bad arrays are DataErrors (still ValueErrors) saying what is wrong:
    mismatched lengths, a negative index, non-finite states, shapes."""
    z = np.zeros((2, 2))
    flags = np.zeros(2, bool)
    with pytest.raises(rbms.DataError, match="actions"):
        rbms.Dataset.from_arrays(z, [0], [0.0, 0.0], z, flags, flags)
    with pytest.raises(ValueError, match=r"actions\[1\] = -1 is not an index into action_values"):
        rbms.Dataset.from_arrays(z, [0, -1], [0.0, 0.0], z, flags, flags)
    with pytest.raises(rbms.DataError, match="finite"):
        rbms.Dataset.from_arrays(np.full((2, 2), np.nan), [0, 1], [0.0, 0.0], z, flags, flags)
    with pytest.raises(rbms.DataError, match="next_observations"):
        rbms.Dataset.from_arrays(z, [0, 1], [0.0, 0.0], np.zeros((2, 3)), flags, flags)


#: A pendulum-like rig's torques: -2 and 2 are no indices, 0 is index 1.
TORQUES = [-2.0, 0.0, 2.0]


def _rig():
    """A custom domain whose action values are TORQUES."""
    task = point_task()
    task.action_values = TORQUES
    return rbms.Domain.custom(task, PointMass(), grid=[11, 11])


def _transitions(actions):
    n = len(actions)
    z = np.zeros((n, 2))
    return dict(observations=z, actions=actions, rewards=np.zeros(n), next_observations=z,
                terminated=np.zeros(n, bool), truncated=np.arange(n) == n - 1)


def test_from_arrays_with_a_domain_reads_action_values():
    """With domain=, the actions are the logged torques themselves, mapped
    to the indices of the domain's action values; float32 logs of the
    values match too."""
    rig = _rig()
    logged = np.array([-2.0, 2.0, 0.0, 2.0, -2.0])
    data = rbms.Dataset.from_arrays(**_transitions(logged), domain=rig)
    np.testing.assert_array_equal(data.to_arrays()["actions"], [0, 2, 1, 2, 0])
    tenth = np.array([-0.1, 0.1, -0.1], dtype=np.float32)  # 0.1 is not a float32
    car = rbms.Domain("mountain-car", action_magnitude=0.1)
    assert car.action_values == [-0.1, 0.1]
    np.testing.assert_array_equal(
        rbms.Dataset.from_arrays(**_transitions(tenth), domain=car).to_arrays()["actions"], [0, 1, 0]
    )


def test_an_action_outside_the_domains_action_set_names_index_value_and_set():
    """An action that is no action value of the domain (and the column no
    valid indices either) is a DataError naming the row, the value and the
    action set; without domain=, logged torques are refused as no indices
    into action_values, with a hint to pass domain=."""
    rig = _rig()
    with pytest.raises(rbms.DataError) as bad:
        rbms.Dataset.from_arrays(**_transitions(np.array([-2.0, 0.0, 1.5, 2.0])), domain=rig)
    message = str(bad.value)
    assert "actions[2] = 1.5" in message and "[-2.0, 0.0, 2.0]" in message, message
    assert "indices into action_values" in message, message
    with pytest.raises(rbms.DataError, match=r"actions\[0\] = -2 is not an index into action_values.*domain="):
        rbms.Dataset.from_arrays(**_transitions(np.array([-2.0, 0.0, 2.0])))


def test_indices_with_a_domain_still_read_with_a_deprecation_warning():
    """Indices passed with domain= (what domain= meant before it meant
    action values) are still read as indices for one release, with a
    DeprecationWarning saying so; so are indices that are all action values
    too (then the values would be the other actions)."""
    rig = _rig()
    with pytest.warns(DeprecationWarning, match="actions are action values"):
        data = rbms.Dataset.from_arrays(**_transitions(np.array([0, 1, 2, 1])), domain=rig)
    np.testing.assert_array_equal(data.to_arrays()["actions"], [0, 1, 2, 1])
    with pytest.warns(DeprecationWarning, match="both"):
        data = rbms.Dataset.from_arrays(**_transitions(np.array([0, 2, 0])), domain=rig)
    np.testing.assert_array_equal(data.to_arrays()["actions"], [1, 2, 1])


def test_from_episodes_warns_in_its_own_name():
    """The deprecation warning of indices given with domain= names the
    constructor called, Dataset.from_episodes, and what to pass instead."""
    rig = _rig()
    t = _transitions(np.array([0, 1, 2, 1]))
    episode = dict(observations=np.vstack([t["observations"], t["next_observations"][-1:]]),
                   actions=t["actions"], rewards=t["rewards"],
                   terminations=t["terminated"], truncations=t["truncated"])
    with pytest.warns(DeprecationWarning, match=r"^Dataset\.from_episodes: .*pass indices without domain=") as caught:
        rbms.Dataset.from_episodes([episode], domain=rig)
    assert not any("from_arrays" in str(w.message) for w in caught)


def test_from_episodes_of_one_episode_asks_for_a_list(car_data):
    """One episode (a mapping) given where an iterable of episodes is
    expected is a DataError saying so, not "episode 0 has no
    observations" from iterating its keys."""
    a = car_data.to_arrays()
    first = a["episode_ids"] == 0
    episode = dict(observations=np.vstack([a["observations"][first], a["next_observations"][first][-1:]]),
                   actions=a["actions"][first], rewards=a["rewards"][first],
                   terminations=a["terminated"][first], truncations=a["truncated"][first])
    with pytest.raises(rbms.DataError, match=r"expected an iterable of episodes .* pass \[episode\]"):
        rbms.Dataset.from_episodes(episode)
    assert len(rbms.Dataset.from_episodes([episode])) == first.sum()


def test_dataset_of_other_dimension_is_rejected(car):
    """A dataset whose states have another dimension than the domain's is a
    ValueError when fitting, not a silent reshape."""
    pole_data = rbms.Domain("cart-pole").collect(2, seed=0)
    with pytest.raises(ValueError, match="dimensions"):
        rbms.fit(car, pole_data)


def test_collect_is_reproducible(car):
    """collect(n, seed) is a function of (n, seed): the same seed gives the
    same data; another seed other data; episode i is the same whatever n."""
    a = car.collect(6, seed=4).to_arrays()
    assert_arrays_equal(car.collect(6, seed=4).to_arrays(), a)
    assert not np.array_equal(car.collect(6, seed=5).to_arrays()["observations"][:10], a["observations"][:10])
    # Episode i draws from stream (seed, i): a longer collection extends it.
    longer = car.collect(8, seed=4).to_arrays()
    keep = longer["episode_ids"] < 6
    assert_arrays_equal({k: v[keep] for k, v in longer.items()}, a)


def test_collected_data_is_consistent(car, car_data):
    """Collected transitions chain within an episode, rewards are the
    mountain car's -1 per step, and each episode ends with exactly one
    terminated-or-truncated flag, truncation at the horizon."""
    a = car_data.to_arrays()
    np.testing.assert_array_equal(a["rewards"], -1.0)
    for e in np.unique(a["episode_ids"]):
        rows = np.flatnonzero(a["episode_ids"] == e)
        np.testing.assert_array_equal(a["steps"][rows], np.arange(len(rows)))
        ends = a["terminated"][rows] | a["truncated"][rows]
        assert ends[-1] and not ends[:-1].any()
        assert not (a["terminated"][rows[-1]] and a["truncated"][rows[-1]])
        if a["truncated"][rows[-1]]:
            assert len(rows) == car.horizon
        else:
            assert len(rows) <= car.horizon
            assert a["next_observations"][rows[-1], 0] >= car.settings["goal"]


def test_non_integer_action_index_is_rejected():
    """Without domain=, actions are indices: a fractional action such as
    1.7 is a ValueError
    (as the CSV reader's "not a non-negative integer"), not silently
    truncated to action 1. Integer-valued floats may be accepted."""
    z = np.zeros((2, 2))
    flags = np.zeros(2, bool)
    exact = rbms.Dataset.from_arrays(z, np.array([0.0, 1.0]), [0.0, 0.0], z, flags, flags)
    np.testing.assert_array_equal(exact.to_arrays()["actions"], [0, 1])
    with pytest.raises(ValueError, match="action"):
        rbms.Dataset.from_arrays(z, np.array([0.0, 1.7]), [0.0, 0.0], z, flags, flags)


def test_to_csv_defaults_to_the_domain_the_data_came_from(car, tmp_path):
    """Collected data know their domain, so `to_csv(path)` needs no domain;
    arrays without one are refused with a message saying what to pass."""
    data = car.collect(3, seed=2)
    data.to_csv(tmp_path / "d.csv")
    back = rbms.Dataset.from_csv(tmp_path / "d.csv", car)
    assert len(back) == len(data)
    back.to_csv(tmp_path / "again.csv")
    assert (tmp_path / "again.csv").read_text() == (tmp_path / "d.csv").read_text()
    a = data.to_arrays()
    loose = rbms.Dataset.from_arrays(a["observations"], a["actions"], a["rewards"],
                                     a["next_observations"], a["terminated"], a["truncated"])
    with pytest.raises(ValueError, match="domain="):
        loose.to_csv(tmp_path / "x.csv")
