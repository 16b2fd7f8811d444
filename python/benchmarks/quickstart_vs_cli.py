"""The quickstart's fits (ML and RBMS, mountain car c = 0.005) through
Python with the numpy model class, against the same fits by the `rbms`
command line on the same data, in the same run: the ratio of their wall
times is what a numpy class costs over the built-in one. Each setting of
`coarsen` given is timed both ways (none given: the default settings).

    python python/benchmarks/quickstart_vs_cli.py [episodes] [coarsen ...]

Needs the `rbms` binary (`RBMS_BIN`, default `target/release/rbms`).
"""

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rbms
from rbms.examples import MountainCarModel

episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 2500
coarsens = [int(c) for c in sys.argv[2:]] or [None]
binary = os.environ.get("RBMS_BIN", "target/release/rbms")
methods = ["ml", "rbms"]

builtin = rbms.Domain("mountain-car", rock=0.005)
numpy_domain = rbms.Domain("mountain-car", model_class=MountainCarModel(), rock=0.005)
with tempfile.TemporaryDirectory() as tmp:
    csv = Path(tmp) / "data.csv"
    subprocess.run(
        [binary, "collect", "--set", "rock=0.005", "--episodes", str(episodes), "--seed", "1",
         "--out", str(csv)],
        check=True, capture_output=True,
    )
    data = rbms.Dataset.from_csv(str(csv), builtin)
    print(f"data: {len(data)} transitions, {episodes} episodes; methods {methods}")
    for coarsen in coarsens:
        flag = [] if coarsen is None else ["--coarsen", str(coarsen)]
        keyword = {} if coarsen is None else {"coarsen": coarsen}
        start = time.perf_counter()
        subprocess.run(
            [binary, "fit", "--set", "rock=0.005", "--data", str(csv), "--method", ",".join(methods),
             "--seed", "1", *flag, "--quiet", "--out", str(Path(tmp) / "models")],
            check=True, capture_output=True,
        )
        cli = time.perf_counter() - start
        before = numpy_domain.callback_stats()
        start = time.perf_counter()
        fits = rbms.fit_methods(numpy_domain, data, methods, seed=1, **keyword)
        numpy_wall = time.perf_counter() - start
        after = numpy_domain.callback_stats()
        calls = after["predict_calls"] - before["predict_calls"]
        rows = after["predict_rows"] - before["predict_rows"]
        true = numpy_domain.evaluate(fits["rbms"], rollouts=100, seed=1)
        print(
            f"coarsen {coarsen or 'default'}: CLI {cli:6.2f} s (data read from CSV)  numpy class {numpy_wall:6.2f} s"
            f" ({numpy_wall / cli:.2f}x)  predict calls {calls}, rows {rows / 1e6:.1f} M;"
            f"  RBMS true return {true.mean:.1f}"
        )
