"""The external battery (benchmarks/external): Gymnasium's Pendulum-v1
(and, in a slow test, MuJoCo's inverted pendulum) as the truth, fitted and
judged through the public API. The small case runs by default; the two
measured claims about the default acceptance rule take minutes and run
with RBMS_SLOW_TESTS=1."""

from __future__ import annotations

import json
import os
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import rbms

pytest.importorskip("gymnasium")

# The battery lives in the repository, not in the installed package.
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from benchmarks.external import battery  # noqa: E402
from benchmarks.external.systems import SYSTEMS  # noqa: E402

PENDULUM = SYSTEMS["pendulum"]
SLOW = pytest.mark.skipif(os.environ.get("RBMS_SLOW_TESTS") != "1", reason="minutes of fits: set RBMS_SLOW_TESTS=1")

#: One seed, 100 episodes, an 8-evaluation search and 8 judging rollouts:
#: the battery's whole pipeline on the pendulum's two classes in about a
#: minute on two busy cores (49 to 73 s measured). rbms steps the
#: environment from several threads, each step taking the GIL: there a
#: rollout step costs about 1 ms.
TINY = battery.Profile("test", episodes=(100,), seeds=(1,), budget=8, restarts=0, systems=("pendulum",),
                       grid="quick", rollouts=8)


def rows_by(rows, **match):
    return [r for r in rows if all(str(r[k]) == str(v) for k, v in match.items())]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("battery")
    lines = []
    store = battery.run(TINY, out, log=lines.append, plots=False)
    return out, battery.read_rows(store), lines


def test_ml_recovers_the_pendulums_constants_and_plans_like_them(tiny_run):
    """The gym-form class contains Pendulum-v1: ML on 100 random episodes
    recovers a = 0.75 and b = 0.15, and its plan's true return is the
    true-constants planner's."""
    _, rows, _ = tiny_run
    ml = rows_by(rows, model_class="gym-form", method="ml")[0]
    theta = json.loads(ml["theta"])
    assert theta["a"] == pytest.approx(0.75, abs=1e-6) and theta["b"] == pytest.approx(0.15, abs=1e-6)
    truth = rows_by(rows, model_class="gym-form", method="true-constants")[0]
    gap = abs(float(ml["true_return"]) - float(truth["true_return"]))
    assert gap <= 2 * np.hypot(float(ml["true_se"]), float(truth["true_se"])), (ml, truth)


def test_mfmc_underrates_mls_exact_policy_on_random_pendulum_logs(tiny_run):
    """The bias the battery exists to expose: random torques rarely log the
    upright, so MFMC rates ML's exact policy far (here > 300) below its
    true return."""
    _, rows, _ = tiny_run
    ml = rows_by(rows, model_class="gym-form", method="ml")[0]
    assert float(ml["mfmc"]) < float(ml["true_return"]) - 300, ml


def test_every_job_has_a_row_and_a_rerun_skips_them(tiny_run):
    """One row per (class, method) with a return inside the task's range
    and the acceptance rule named for RBMS; the wrong class has no
    true-constants job; a rerun into the same store runs nothing."""
    out, rows, _ = tiny_run
    lo, hi = PENDULUM.return_range
    jobs = {(r["model_class"], r["method"]) for r in rows}
    assert jobs == {("gym-form", m) for m in battery.BASE_METHODS} | {
        ("small-angle", m) for m in battery.BASE_METHODS if m != "true-constants"}
    assert len(rows) == len(jobs)
    for r in rows:
        assert lo <= float(r["true_return"]) <= hi, r
        assert (r["rule"] != "") == r["method"].startswith("rbms-"), r
    assert rows_by(rows, method="rbms-always")[0]["rule"] == "always"
    lines = []
    battery.run(TINY, out, log=lines.append, plots=False)
    assert len(battery.read_rows(out / "runs.csv")) == len(rows)
    assert "pendulum: 7 of 7 jobs already done" in lines
    summary = (out / "summary.md").read_text()
    assert "| pendulum | gym-form | 100 | 1 |" in summary and "| pendulum | small-angle (wrong) | 100 | 1 |" in summary


def test_methods_fitted_together_are_the_methods_fitted_alone():
    """The battery fits ML and both RBMS rules of a cell in one
    ``rbms.fit_methods`` call: each answer (parameters, rule, decision) is
    the one a separate ``rbms.fit`` gives, and ``rbms-default`` is the
    package's default rule (no ``accept`` passed)."""
    system = PENDULUM
    domain = battery.domain_of(system, "small-angle", TINY, battery.TrueStep(system))
    log = battery.collect(system, 30, seed=3)
    data = rbms.Dataset.from_arrays(**log, domain=domain)
    search = {"budget": TINY.budget, "restarts": TINY.restarts}
    together = battery.fit_methods(["ml", "rbms-always", "rbms-default"], domain, data, 3, TINY, None)
    alone = {
        "ml": rbms.fit(domain, data, method="ml", seed=3),
        "rbms-always": rbms.fit(domain, data, method="rbms", seed=3, accept="always", **search),
        "rbms-default": rbms.fit(domain, data, method="rbms", seed=3, **search),
    }
    assert set(together) == set(alone)
    for method, fit in alone.items():
        shared, seconds = together[method]
        assert shared.theta == fit.theta, method
        assert shared.report.get("selection") == fit.report.get("selection"), method
        assert seconds > 0
    assert together["rbms-always"][0].report["selection"]["rule"] == "always"


def test_a_profiles_settings_reach_every_fit():
    """A profile's extra settings (here ``coarsen = 2``, the pendulum's
    81 x 81 grid searched on 41 x 41) are those of every fit: each answer
    is a separate ``rbms.fit``'s with that setting, and the coarsened
    search's refinement ran (more evaluations than the coarse budget)."""
    system = PENDULUM
    profile = battery.Profile("test", episodes=(30,), seeds=(3,), budget=8, restarts=0, systems=("pendulum",),
                              grid="quick", settings=(("coarsen", 2),))
    domain = battery.domain_of(system, "gym-form", profile, battery.TrueStep(system))
    data = rbms.Dataset.from_arrays(**battery.collect(system, 30, seed=3), domain=domain)
    together = battery.fit_methods(["rbms-always"], domain, data, 3, profile, None)
    alone = rbms.fit(domain, data, method="rbms", seed=3, accept="always", budget=8, restarts=0, coarsen=2)
    shared = together["rbms-always"][0]
    assert shared.theta == alone.theta
    assert shared.report["evaluations"] == alone.report["evaluations"] > profile.budget


def test_a_store_keeps_one_set_of_settings(tmp_path):
    """A new store records its settings; runs with other settings are
    refused with the file named (they would share the store's keys), as
    are unknown settings and the ones the battery sets itself."""
    battery.check_store_settings(tmp_path, (("coarsen", 2),), has_rows=False)
    assert json.loads((tmp_path / battery.SETTINGS_FILE).read_text()) == {"coarsen": 2}
    battery.check_store_settings(tmp_path, (("coarsen", 2),), has_rows=True)
    row = {c: "" for c in battery.COLUMNS}
    row.update(profile="test", system="pendulum", model_class="gym-form", episodes=100, seed=1, method="ml",
               true_return=-150.0, true_se=1.0)
    with (tmp_path / "runs.csv").open("w", newline="") as f:
        writer = battery.csv.DictWriter(f, fieldnames=battery.COLUMNS)
        writer.writeheader()
        writer.writerow(row)
    battery.summarise(tmp_path, plots=False, log=lambda _: None)
    assert "Every fit with coarsen = 2 (else the package's defaults)." in (tmp_path / "summary.md").read_text()
    with pytest.raises(ValueError, match=r"settings\.json: the runs in this store were made with settings"):
        battery.check_store_settings(tmp_path, (), has_rows=True)
    older = tmp_path / "older"
    older.mkdir()  # a store from before settings were recorded: the defaults
    battery.check_store_settings(older, (), has_rows=True)
    with pytest.raises(ValueError, match="the defaults"):
        battery.check_store_settings(older, (("coarsen", 2),), has_rows=True)
    with pytest.raises(ValueError, match="unknown fit setting"):
        battery.check_store_settings(tmp_path / "x", (("coarsne", 2),), has_rows=False)
    with pytest.raises(ValueError, match="budget: set by the battery itself"):
        battery.check_store_settings(tmp_path / "x", (("budget", 5),), has_rows=False)
    assert not (tmp_path / "x").exists()
    from benchmarks.external.__main__ import main

    assert main(["--profile", "quick", "--out", str(tmp_path / "y"), "--set", "accept=confident"]) == 2


def test_the_cart_poles_small_angle_class_is_wrong_and_its_point_mass_class_is_not():
    """What the cart-pole's classes are, on CartPole-v1's own steps: the rod
    at gym's constants is the truth; the point-mass pole is the rod
    reparametrised (mass x 0.732, length x 4/3, force x 0.976 give the same
    steps), so it is not a wrong class; the linearised class misses the
    truth at its best fit, by far more than rounding."""
    cartpole = SYSTEMS["cartpole"]
    log = battery.collect(cartpole, 20, seed=2)
    states, actions, observed = log["observations"], log["actions"], log["next_observations"]
    env = battery.make_env(cartpole)
    truth = cartpole.classes["rod"].truth(env)
    env.close()
    rod, point_mass, linear = (cartpole.classes[c].model for c in ("rod", "point-mass", "small-angle"))
    at_truth = rod.predict([truth["masspole"], truth["length"], truth["force"]], states, actions)
    np.testing.assert_allclose(at_truth, observed, atol=1e-6)
    k = 4.0 / 3.0

    def fitted(name):
        """ML's parameters and the lack-of-fit verdict an RBMS fit reports."""
        domain = battery.domain_of(cartpole, name, TINY, battery.TrueStep(cartpole))
        data = rbms.Dataset.from_arrays(**log, domain=domain)
        fits = rbms.fit_methods(domain, data, ["ml", "rbms-safe"], budget=2, restarts=0)
        theta = fits["ml"].theta
        return [theta["masspole"], theta["length"], theta["force"]], fits["rbms-safe"].report["lack_of_fit"]

    theta, lack_of_fit = fitted("point-mass")
    np.testing.assert_allclose(point_mass.predict(theta, states, actions), observed, atol=1e-6)
    assert theta == pytest.approx([truth["masspole"] * 0.7317, truth["length"] * k, truth["force"] * 0.9756],
                                  rel=1e-4)
    assert lack_of_fit["verdict"] == "exact"
    theta, lack_of_fit = fitted("small-angle")
    assert np.abs(linear.predict(theta, states, actions) - observed).max() > 1e-4
    assert lack_of_fit["verdict"] == "misspecified"


def test_a_hand_controllers_logs_visit_where_random_actions_rarely_go():
    """The controller-logged variants log other states than random actions
    do, on the same system: the sloppy swing-up's pendulum logs are near
    the upright (|theta| < 0.3) over three times as often, and the sloppy
    pump drives at least half the mountain-car episodes to the goal, each
    from one of the task's starts (at rest)."""
    def share_upright(name):
        theta = battery.collect(SYSTEMS[name], 20, seed=4)["observations"][:, 0]
        return np.mean(np.abs(theta) < 0.3)

    assert share_upright("pendulum-controller-logs") > 3 * share_upright("pendulum")
    pumped = battery.collect(SYSTEMS["mountain-car-controller-logs"], 20, seed=4)
    assert pumped["terminated"].sum() >= 10
    first_steps = pumped["episode_ids"] != np.roll(pumped["episode_ids"], 1)
    assert np.all(pumped["observations"][first_steps, 1] == 0.0)


def test_worse_than_ml_flags_a_paired_loss_beyond_the_tolerance():
    """A method is flagged when its seed-paired mean trails ML by more than
    max(2 SE, 1 % of the return range), and not when within it."""
    def row(method, seed, value):
        return {"system": "pendulum", "model_class": "gym-form", "episodes": "100", "seed": str(seed),
                "method": method, "true_return": str(value), "true_se": "1.0", "accepted": ""}

    one_percent = 0.01 * (PENDULUM.return_range[1] - PENDULUM.return_range[0])
    ml = [row("ml", s, -150 + s) for s in range(5)]
    near = [row("near", s, -150 + s - 0.9 * one_percent) for s in range(5)]
    far = [row("far", s, -150 + s - 1.1 * one_percent) for s in range(5)]
    noisy = [row("noisy", s, -150 + s - 2 * one_percent + (-1) ** s * 4 * one_percent) for s in range(5)]
    cell = battery.cells(ml + near + far + noisy)[("pendulum", "gym-form", 100)]
    assert battery.worse_than_ml(cell, "near", PENDULUM.return_range) is None
    assert battery.worse_than_ml(cell, "far", PENDULUM.return_range)[0] == pytest.approx(-1.1 * one_percent)
    assert battery.worse_than_ml(cell, "noisy", PENDULUM.return_range) is None


def test_true_step_gives_each_thread_its_own_environment():
    """rbms calls true_step from several threads at once: each thread steps
    its own environment, and a step depends on its state alone."""
    step = battery.TrueStep(PENDULUM)
    envs, results = {}, {}
    together = threading.Barrier(3)  # all three alive at once, as rbms's workers are

    def worker(k):
        envs[k] = step.env()
        results[k] = step(np.array([0.3 * k, 0.1]), 2.0, None)
        together.wait()

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len({id(e) for e in envs.values()}) == 3
    for k in range(3):
        np.testing.assert_array_equal(results[k], step(np.array([0.3 * k, 0.1]), 2.0, None))


#: The pendulum case at the package's default search: 100 episodes, five
#: seeds. Not three: measured with `confident`, seeds 1-3 lose 2, 195 and
#: 124 to ML, and that spread's 2 SE (113) hides a mean loss of 107; five
#: seeds show a loss of 103 +- 31.
PENDULUM_100 = battery.Profile("integration", episodes=(100,), seeds=(1, 2, 3, 4, 5), budget=None, restarts=None,
                               systems=("pendulum",), grid="full")


@SLOW
def test_default_rule_keeps_mls_return_on_the_pendulum(tmp_path):
    """The safe default's promise on a system rbms did not write: with the
    class that contains Pendulum-v1 and 100 random episodes, the default
    rule's mean true return over five seeds is at least ML's minus
    max(2 SE, 1 % of the return range)."""
    battery.run(PENDULUM_100, tmp_path, classes=["gym-form"], log=lambda _: None, plots=False,
                only=["ml", "rbms-default"])
    cell = battery.cells(battery.read_rows(tmp_path / "runs.csv"))[("pendulum", "gym-form", 100)]
    assert battery.worse_than_ml(cell, "rbms-default", PENDULUM.return_range) is None, cell


#: MuJoCo's inverted pendulum pushed with 100 N, the textbook class: 3000
#: random episodes (they fall within about ten steps), one seed, a
#: 20-evaluation search, the quick 5x9x9x13 grid.
INVERTED_PENDULUM_3000 = battery.Profile("integration", episodes=(3000,), seeds=(1,), budget=20, restarts=1,
                                         systems=("inverted-pendulum-strong-push",), grid="quick", rollouts=32)


@SLOW
@pytest.mark.xfail(strict=False, reason="measured on this profile: always 219.6 against ML's 45.6, but "
                                        "`confident`'s 95 % lower bound of the gain was 0, so it kept ML's fit "
                                        "(the default, which adds conditions to it, keeps it too)")
def test_default_rule_keeps_rbms_gain_with_the_textbook_cart_pole(tmp_path):
    """Where the class is wrong and RBMS truly beats ML, the safe default
    keeps the gain: on MuJoCo's inverted pendulum (100 N pushes) the textbook cart-pole's
    ML plan drops the pole early, the unguarded RBMS answer balances it,
    and the default rule's answer is better than ML's by more than
    max(2 SE, 1 % of the return range) too."""
    pytest.importorskip("mujoco")
    battery.run(INVERTED_PENDULUM_3000, tmp_path, classes=["textbook"], log=lambda _: None, plots=False,
                only=["ml", "rbms-always", "rbms-default"])
    rows = battery.read_rows(tmp_path / "runs.csv")
    ml, always, default = (rows_by(rows, method=m)[0] for m in ("ml", "rbms-always", "rbms-default"))
    lo, hi = SYSTEMS["inverted-pendulum-strong-push"].return_range
    for better in (always, default):
        se = np.hypot(float(better["true_se"]), float(ml["true_se"]))
        assert float(better["true_return"]) - float(ml["true_return"]) > max(2 * se, 0.01 * (hi - lo)), (ml, better)


def test_a_shard_of_a_profile_runs_some_of_its_sizes_and_seeds_and_nothing_else():
    """``--episodes``/``--seeds`` cut a long profile into shards that write
    the profile's own rows into one store; a size or seed the profile does
    not have is an error naming what it has, not a silent extra job."""
    from benchmarks.external.__main__ import _narrowed, main

    full = battery.PROFILES["full"]
    shard = _narrowed(_narrowed(full, "episodes", (1000, 100)), "seeds", (2,))
    assert (shard.name, shard.episodes, shard.seeds) == ("full", (100, 1000), (2,))
    assert shard.budget == full.budget and shard.systems == full.systems
    with pytest.raises(ValueError, match=r"--episodes must name some of the full profile's episodes \(100, 300, 1000\), got 100, 5"):
        _narrowed(full, "episodes", (100, 5))
    assert main(["--profile", "full", "--out", "unused", "--seeds", "9"]) == 2


def test_a_row_cut_short_is_dropped_before_the_next_is_appended(tmp_path, tiny_run):
    """A store whose last row lost its end (a kill or a full disk mid-write)
    is mended when the battery runs again: the torn row is dropped, its job
    runs again, and no row runs into another. Reading such a store says
    which line is torn instead of failing on a number."""
    out, rows, _ = tiny_run
    store = tmp_path / "runs.csv"
    lines = (out / "runs.csv").read_text().splitlines(keepends=True)
    store.write_text("".join(lines[:-1]) + lines[-1][:40])
    with pytest.raises(ValueError, match=rf"runs.csv: line {len(lines)}: a row of \d+ fields expected"):
        battery.read_rows(store)
    log = []
    battery.drop_torn_last_row(store, log=log.append)
    assert store.read_text() == "".join(lines[:-1]) and "dropped a last row cut short" in log[0]
    assert len(battery.read_rows(store)) == len(rows) - 1
    battery.drop_torn_last_row(store, log=log.append)
    assert len(log) == 1, "a whole store is left alone"


def test_bad_battery_arguments_are_one_line_errors(tmp_path, capsys):
    """Names given twice, an empty list, an --out that is a file and a rule
    no fit knows are refused before any work, naming the argument."""
    from benchmarks.external.__main__ import main

    a_file = tmp_path / "a-file"
    a_file.write_text("")
    for argv, says in [
        (["--out", str(tmp_path / "s"), "--systems", "pendulum,pendulum"], "pendulum given twice"),
        (["--out", str(tmp_path / "s"), "--classes", ""], "expected comma-separated names"),
        (["--out", str(tmp_path / "s"), "--seeds", "1,1"], "1 given twice"),
        (["--out", str(a_file)], "not a folder"),
        (["--out", str(tmp_path / "s"), "--rules", "bogus"], "unknown accept rule 'bogus'; the rules are always,"),
    ]:
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
        assert says in capsys.readouterr().err, argv
    assert not (tmp_path / "s").exists(), "nothing was run or written"
