"""The threading contract for a user's callbacks (see `Domain.custom`): by
default no two of a domain's callbacks ever run at once, even when they
release the GIL, and `true_step` is called in the order of a single
thread, so a simulator with state of its own gives the same numbers for
any thread count; `thread_safe=True` lets them run in parallel. Checked
with callbacks that detect concurrent entry, with a simulator that keeps
its own random stream, and with a real MuJoCo environment (skipped where
`mujoco` is not installed)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

import rbms
from conftest import PointMass, point_task, point_true_step


class EntryDetector:
    """Counts calls and records whether two threads were ever inside at
    once; `time.sleep` releases the GIL, as MuJoCo's step or numpy on a
    large array do."""

    def __init__(self):
        self.lock = threading.Lock()
        self.inside = 0
        self.overlaps = 0
        self.calls = 0

    def __call__(self, f):
        def wrapped(*args):
            with self.lock:
                self.inside += 1
                self.calls += 1
                if self.inside > 1:
                    self.overlaps += 1
            try:
                time.sleep(0.0005)
                return f(*args)
            finally:
                with self.lock:
                    self.inside -= 1

        return wrapped


class DetectingPointMass(PointMass):
    def __init__(self, detector):
        self.predict = detector(super().predict)


def _detected_domain(thread_safe):
    detector = EntryDetector()
    task = point_task()
    task.reward = detector(task.reward)
    task.is_terminal = detector(task.is_terminal)
    domain = rbms.Domain.custom(
        task,
        DetectingPointMass(detector),
        grid=[21, 21],
        true_step=detector(point_true_step),
        name="point-mass",
        thread_safe=thread_safe,
    )
    return domain, detector


def _exercise(domain):
    data = domain.collect(12, seed=0)
    fit = rbms.fit(domain, data, method="rbms", budget=8, restarts=1, accept="always")
    domain.evaluate(fit, rollouts=12)
    rbms.mfmc(domain, data, fit, episodes_p=5)
    return data


def test_callbacks_never_run_concurrently_by_default():
    """collect, an RBMS fit (plans of several parameters at once), evaluate
    and MFMC: no callback of a default domain is ever entered while another
    runs."""
    domain, detector = _detected_domain(thread_safe=False)
    _exercise(domain)
    assert detector.calls > 100
    assert detector.overlaps == 0, f"{detector.overlaps} concurrent entries in {detector.calls} calls"


@pytest.mark.skipif((os.cpu_count() or 1) < 2 or os.environ.get("RAYON_NUM_THREADS") == "1", reason="needs two threads")
def test_thread_safe_callbacks_run_concurrently():
    """With `thread_safe=True` the same work enters callbacks concurrently
    (so the detector above would see a missing lock)."""
    domain, detector = _detected_domain(thread_safe=True)
    _exercise(domain)
    assert detector.overlaps > 0


#: A simulator with state of its own: its noise comes from a generator it
#: owns, not from the `rng` argument, so its numbers depend on the order
#: of the calls. Prints the evaluation's returns and the collected states.
STATEFUL = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import rbms
    sys.path.insert(0, {tests!r})
    from conftest import PointMass, point_task

    noise = np.random.default_rng(7)

    def true_step(state, u, rng):
        v = np.clip(state[1] + 0.8 * u * 0.1 + noise.normal(0.0, 0.01), -1.0, 1.0)
        return np.array([state[0] + v * 0.1, v])

    d = rbms.Domain.custom(point_task(), PointMass(), grid=[21, 21], true_step=true_step)
    data = d.collect(8, seed=0)
    fit = rbms.fit(d, data, method="ml")
    e = d.evaluate(fit, rollouts=8)
    print(json.dumps({{"returns": e.returns.tolist(), "x": data.to_arrays()["observations"].tolist()}}))
    """
)


def _run(script, threads):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_stateful_true_step_gives_the_same_numbers_for_one_and_two_threads():
    """The stateful simulator above is stepped in rollout order, so data and
    returns are identical with 1 and 2 rayon threads."""
    script = STATEFUL.format(tests=os.path.dirname(__file__))
    one, two = _run(script, 1), _run(script, 2)
    assert one == two


#: A MuJoCo inverted pendulum (gymnasium's InvertedPendulum-v5) as the true
#: system, stepped through one environment with no lock in user code.
MUJOCO = textwrap.dedent(
    """
    import json
    import gymnasium as gym
    import numpy as np
    import rbms

    env = gym.make("InvertedPendulum-v5")
    env.reset(seed=0)

    def true_step(state, u, rng):
        env.unwrapped.set_state(state[:2], state[2:])
        obs, *_ = env.step(np.array([u]))
        return obs

    DT = 0.04

    class Linear(rbms.ModelClass):
        name = "linear-pendulum"
        params = [rbms.Param("push", 0.1, 20.0), rbms.Param("fall", 0.1, 40.0)]

        def predict(self, theta, s, a):
            v = s[:, 2] + DT * theta[0] * a
            w = s[:, 3] + DT * (theta[1] * s[:, 1] - theta[0] * a)
            return np.stack([s[:, 0] + DT * v, s[:, 1] + DT * w, v, w], axis=1)

    task = rbms.Task(
        state_names=["x", "angle", "v", "w"],
        low=[-1.0, -0.2, -3.0, -3.0],
        high=[1.0, 0.2, 3.0, 3.0],
        action_values=[-3.0, 3.0],
        horizon=40,
        reward=lambda s: np.ones(len(s)),
        is_terminal=lambda s: np.abs(s[:, 1]) > 0.2,
        start_states=np.array([[0.0, 0.01, 0.0, 0.0], [0.0, -0.01, 0.0, 0.0], [0.05, 0.0, 0.0, 0.0]]),
    )
    d = rbms.Domain.custom(task, Linear(), grid=[5, 7, 5, 7], true_step=true_step, name="mujoco-pendulum")
    data = d.collect(10, seed=0)
    fit = rbms.fit(d, data, method="ml")
    e = d.evaluate(fit, rollouts=16)
    print(json.dumps({"returns": e.returns.tolist(), "transitions": len(data)}))
    """
)


def test_a_mujoco_true_step_without_a_lock_is_safe_and_thread_count_independent():
    """`Domain.collect` and `Domain.evaluate` with a MuJoCo `true_step` that
    steps one shared environment (no lock in user code) complete -- two
    threads stepping one `MjData` at once crash the interpreter -- and give
    the same returns for 1 and 2 threads."""
    pytest.importorskip("mujoco")
    pytest.importorskip("gymnasium")
    one, two = _run(MUJOCO, 1), _run(MUJOCO, 2)
    assert one["transitions"] > 10
    assert len(one["returns"]) == 16 and all(np.isfinite(one["returns"]))
    assert one == two


REENTRANT = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import rbms
    X_MIN = -1.2 - 2 * np.pi / 3
    car = rbms.Domain("mountain-car", rock=0.005, grid_x=50, grid_v=25)
    data = car.collect(5, seed=1)
    seen = []

    class ReEntering(rbms.ModelClass):
        name = "re-entering"
        params = [rbms.Param("theta1", -0.03, 0.0), rbms.Param("theta2", 1.0, 5.0)]

        def predict(self, theta, states, actions):
            if not seen:
                try:
                    rbms.fit(car, data)
                except RuntimeError as e:
                    seen.append(str(e))
                    raise
            x, v = states[:, 0], states[:, 1]
            v = np.clip(v + actions + theta[0] * np.cos(theta[1] * x), -0.07, 0.07)
            return np.stack([np.clip(x + v, X_MIN, 0.6), v], axis=1)

    mine = rbms.Domain("mountain-car", model_class=ReEntering(), rock=0.005, grid_x=50, grid_v=25)
    try:
        rbms.fit(mine, data, method="ml")
        outcome = "fitted"
    except RuntimeError as e:
        outcome = str(e)
    print(json.dumps({"outcome": outcome, "seen": seen}))
    """
)


def test_calling_rbms_from_inside_a_callback_is_an_error_not_a_hang():
    """A callback that calls rbms again would wait for the core work that
    waits for it (a hang on two cores): the inner call raises instead, and
    the outer call gets that exception back. Run in a subprocess, so a
    regression fails on the timeout rather than hanging the suite."""
    out = _run(REENTRANT, 2)
    assert out["seen"] and "inside one of its callbacks" in out["seen"][0], out
    assert out["outcome"] == out["seen"][0]
