"""One default RBMS fit (`rbms-safe`) with the battery's 4-D numpy cart-pole
class (the rod) on Gymnasium's `CartPole-v1`: 1000 random episodes, the
full 9 x 15 x 21 x 21 planner grid, timed beside one plan of the same class
at ML's fit (the reference it is compared with, in the same run), with
the Python calls it made. Each `coarsen` given is timed (none: the
default settings).

    python -m python.benchmarks.cartpole_fit [episodes] [coarsen ...]

Run from the repository root with the `bench` extra installed.
"""

import sys
import time

import rbms
from benchmarks.external.battery import PROFILES, TrueStep, collect, domain_of
from benchmarks.external.systems import SYSTEMS

episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
coarsens = [int(c) for c in sys.argv[2:]] or [None]
system = SYSTEMS["cartpole"]
log = collect(system, episodes, seed=1)
domain = domain_of(system, "rod", PROFILES["full"], TrueStep(system))
data = rbms.Dataset.from_arrays(log["observations"], log["actions"], log["rewards"], log["next_observations"],
                                log["terminated"], log["truncated"], episode_ids=log["episode_ids"], domain=domain)
ml = rbms.fit(domain, data, method="ml", seed=1)
start = time.perf_counter()
domain.evaluate(ml, rollouts=1, seed=1)  # one plan, and one short rollout
plan = time.perf_counter() - start
print(f"data: {len(data)} transitions, {episodes} episodes; one plan (+1 rollout) {plan:.2f} s")
for coarsen in coarsens:
    before = domain.callback_stats()
    start = time.perf_counter()
    keyword = {} if coarsen is None else {"coarsen": coarsen}
    fit = rbms.fit(domain, data, method="rbms-safe", seed=1, **keyword)
    wall = time.perf_counter() - start
    after = domain.callback_stats()
    true = domain.evaluate(fit, rollouts=20, seed=1)
    calls = {k: after[k] - before[k] for k in after}
    print(f"coarsen {coarsen or 'default'}: rbms-safe {wall:6.2f} s ({wall / plan:.0f} plans)  evaluations "
          f"{fit.report['evaluations']}  true return {true.mean:.1f}  calls {calls}")
