"""RBMS fit wall time with the numpy mountain-car model class against the
built-in class on the same data, policy search (`rbms-ps`) with the numpy
switching line against the built-in one, and the number of Python calls
per fit.

    python python/benchmarks/numpy_class.py [episodes] [budget]
"""

import sys
import time

import rbms
from rbms.examples import MountainCarModel, SwitchingLinePolicy

episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 2500
budget = int(sys.argv[2]) if len(sys.argv) > 2 else 200

builtin = rbms.Domain("mountain-car", rock=0.005)
numpy_domain = rbms.Domain(
    "mountain-car",
    model_class=MountainCarModel(),
    policy_class=SwitchingLinePolicy(),
    rock=0.005,
)
data = builtin.collect(episodes, seed=1)
print(f"data: {len(data)} transitions, {episodes} episodes; budget {budget}")
for label, domain in [("built-in", builtin), ("numpy", numpy_domain)]:
    for method in ["ml", "rbms", "rbms-ps"]:
        start = time.perf_counter()
        fit = rbms.fit(domain, data, method=method, seed=1, budget=budget)
        wall = time.perf_counter() - start
        true = domain.evaluate(fit, rollouts=100, seed=1)
        print(
            f"{label:8} {method:4} wall {wall:7.2f} s  theta {fit.theta}  true return {true.mean:8.2f}"
            f"  python calls so far {domain.callback_stats()}"
        )
