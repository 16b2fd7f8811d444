"""Run the external battery: log random actions on each system's own
environment, fit every model class with every method, and judge each
fit's planned policy on the environment.

A job is one (system, class, episodes, seed, method); its CSV row is
appended as soon as it finishes, and a rerun into the same directory skips
the jobs already there. :func:`run` is the whole battery,
:func:`summarise` the table and plots from the CSV.
"""

from __future__ import annotations

import csv
import importlib.metadata
import importlib.util
import json
import math
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

import rbms

from .systems import SYSTEMS, System, make_env


@dataclass(frozen=True)
class Profile:
    """What a battery runs: data sizes, seeds, the RBMS search's budget
    and restarts (None: the package's defaults), the systems by default,
    which of a system's planner grids (``System.grids``) it plans on, how
    many true-system rollouts judge a fit (None: the system's), and any
    other keyword settings every fit gets (``rbms.fit_settings()`` names
    them; none: the package's defaults), e.g. ``(("coarsen", 2),)`` to try
    a setting on the whole battery before it becomes a default."""

    name: str
    episodes: Tuple[int, ...]
    seeds: Tuple[int, ...]
    budget: Optional[int]
    restarts: Optional[int]
    systems: Tuple[str, ...]
    grid: str
    rollouts: Optional[int] = None
    settings: Tuple[Tuple[str, Any], ...] = ()


PROFILES = {
    "quick": Profile("quick", episodes=(100,), seeds=(1,), budget=20, restarts=1,
                     systems=("pendulum", "mountain-car"), grid="quick", rollouts=16),
    "full": Profile("full", episodes=(100, 300, 1000), seeds=(1, 2, 3, 4, 5), budget=None, restarts=None,
                    systems=tuple(SYSTEMS), grid="full"),
}

#: The methods every cell runs, before any extra ``--rules``: ML, RBMS
#: under the paper's unguarded rule, RBMS under whatever rule the
#: installed package defaults to (no ``accept`` is passed), and the
#: planner at the true constants where the class contains them.
BASE_METHODS = ("ml", "rbms-always", "rbms-default", "true-constants")

COLUMNS = [
    "profile", "system", "model_class", "episodes", "seed", "method", "true_return", "true_se", "rollouts",
    "theta", "mfmc", "mfmc_se", "mfmc_match_distance", "search_J", "rule", "accepted", "reason",
    "seconds", "commit", "rbms_version",
]


def missing_requirements(system: System) -> Optional[str]:
    """Why ``system`` cannot run here (a module it needs is missing, or
    its environment does not build), or None."""
    for module in system.needs:
        if importlib.util.find_spec(module) is None:
            return f"the {module!r} module is not installed (pip install \".[bench]\")"
    try:
        make_env(system).close()
    except Exception as e:  # a missing extra shows up here as gymnasium's DependencyNotInstalled
        return f"{system.env_id} does not build: {type(e).__name__}: {e}"
    return None


class TrueStep:
    """``true_step`` for :meth:`rbms.Domain.custom`: one step of the
    system's environment from a given state. rbms calls it from several
    threads at once, and an environment holds its state (MuJoCo's MjData
    may not even be stepped by two threads), so each thread has its own.

    Not ``threading.local()``: rbms's worker threads are not Python
    threads, and each call gets a fresh Python thread state, so a
    thread-local value is gone by the next call (a new environment every
    step: ten times slower on the pendulum, and a crash on MuJoCo). The
    environments are kept by OS thread id instead."""

    def __init__(self, system: System):
        self.system = system
        self.values = np.asarray(system.action_values, dtype=np.float64)
        self.envs: Dict[int, object] = {}
        self.lock = threading.Lock()

    def env(self):
        thread = threading.get_ident()
        env = self.envs.get(thread)
        if env is None:
            with self.lock:  # one environment built at a time
                env = self.envs[thread] = make_env(self.system)
        return env

    def __call__(self, state, action_value, rng):
        env = self.env()
        self.system.set_state(env, np.asarray(state, dtype=np.float64))
        env.step(self.system.gym_action(int(np.argmin(np.abs(self.values - action_value)))))
        return self.system.get_state(env)


def collect(system: System, episodes: int, seed: int) -> Dict[str, np.ndarray]:
    """Episodes of the system's logging controller (uniformly random
    actions unless it has one, ``System.data_policy``) on its environment,
    as :meth:`rbms.Dataset.from_arrays` columns (the actions as the values
    applied, as a rig logs them). Episode ``e`` draws from
    its own stream (seed, e), so the first n episodes of a larger log are
    the n-episode log. Rewards are the task's ``R(s)`` of the state a step
    leaves (what MFMC adds up; gym's own rewards may differ, e.g. by
    pendulum's torque cost)."""
    step = TrueStep(system)
    env = step.env()
    rows: Dict[str, List] = {k: [] for k in ("observations", "actions", "next_observations", "terminated",
                                             "truncated", "episode_ids")}
    n_actions = len(system.action_values)
    for e in range(episodes):
        rng = np.random.default_rng([seed, e])
        s = np.asarray(system.data_start(rng), dtype=np.float64)
        for t in range(system.data_steps):
            a = int(rng.integers(n_actions)) if system.data_policy is None else system.data_policy(s, rng)
            s2 = step(s, system.action_values[a], rng)
            terminated = bool(system.is_terminal(s2[None, :])[0])
            rows["observations"].append(s)
            rows["actions"].append(system.action_values[a])
            rows["next_observations"].append(s2)
            rows["terminated"].append(terminated)
            rows["truncated"].append(not terminated and t == system.data_steps - 1)
            rows["episode_ids"].append(e)
            if terminated:
                break
            s = s2
    env.close()
    out = {k: np.asarray(v) for k, v in rows.items()}
    out["rewards"] = system.reward(out["observations"]).astype(np.float64)
    return out


def first_episodes(log: Dict[str, np.ndarray], episodes: int) -> Dict[str, np.ndarray]:
    keep = log["episode_ids"] < episodes
    return {k: v[keep] for k, v in log.items()}


def domain_of(system: System, class_name: str, profile: Profile, true_step: TrueStep) -> rbms.Domain:
    task = rbms.Task(
        state_names=list(system.state_names), low=list(system.low), high=list(system.high),
        action_values=list(system.action_values), horizon=system.horizon, reward=system.reward,
        is_terminal=system.is_terminal, start_states=system.task_starts(), periodic=list(system.periodic),
    )
    return rbms.Domain.custom(task, system.classes[class_name].model, grid=list(system.grids[profile.grid]),
                              true_step=true_step, name=f"{system.name}-{class_name}")


def planner_at(domain: rbms.Domain, data: rbms.Dataset, theta: Dict[str, float]) -> rbms.Fit:
    """The domain's class planned at ``theta``. The public API plans only
    fits, so this writes ML's model file with ``theta`` as its parameters
    and reads it back (``load_fit`` checks the names and the box)."""
    ml = rbms.fit(domain, data, method="ml")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.json"
        ml.save(path)
        document = json.loads(path.read_text())
        if set(document["parameters"]) != set(theta):
            raise ValueError(f"true constants {sorted(theta)} are not the class's {sorted(document['parameters'])}")
        document["parameters"] = {k: float(v) for k, v in theta.items()}
        path.write_text(json.dumps(document))
        return rbms.load_fit(path, domain)


#: The battery's methods that one ``rbms.fit_methods`` call fits together,
#: by the package's method names: one ML fit serves ML and both rules'
#: baseline, and one search both rules (``rbms-safe`` applies the default
#: rule whatever ``accept`` says), with the numbers each alone would give.
SHARED_FITS = {"ml": "ml", "rbms-always": "rbms", "rbms-default": "rbms-safe"}


def fit_methods(methods: Sequence[str], domain: rbms.Domain, data: rbms.Dataset, seed: int, profile: Profile,
                truth: Optional[Dict[str, float]]) -> Dict[str, Tuple[rbms.Fit, float]]:
    """Each of ``methods`` (battery names) fitted on ``data``, with the wall
    seconds of the call that fitted it: the methods of :data:`SHARED_FITS`
    in one call (so they share its seconds), every other method alone."""
    search = {k: v for k, v in (("budget", profile.budget), ("restarts", profile.restarts)) if v is not None}
    search.update(profile.settings)
    fits: Dict[str, Tuple[rbms.Fit, float]] = {}
    shared = [m for m in methods if m in SHARED_FITS]
    if shared:
        start = time.perf_counter()
        together = rbms.fit_methods(domain, data, [SHARED_FITS[m] for m in shared], seed=seed, accept="always",
                                    **search)
        seconds = time.perf_counter() - start
        fits.update({m: (together[SHARED_FITS[m]], seconds) for m in shared})
    for method in methods:
        if method in fits:
            continue
        start = time.perf_counter()
        if method == "true-constants":
            fit = planner_at(domain, data, truth)
        elif method.startswith("rbms-"):
            fit = rbms.fit(domain, data, method="rbms", seed=seed, accept=method[len("rbms-"):], **search)
        else:
            raise ValueError(f"unknown battery method {method!r}")
        fits[method] = (fit, time.perf_counter() - start)
    return fits


def job_row(system: System, class_name: str, episodes: int, seed: int, method: str, profile: Profile,
            domain: rbms.Domain, data: rbms.Dataset, fit: rbms.Fit, seconds: float,
            commit: str, judgements: Dict) -> Dict[str, object]:
    """Judge ``method``'s ``fit``. ``judgements`` remembers each plan's
    true and MFMC scores by (class, data, theta): a plan is a function of
    its class and theta, and both judges are seeded, so a method that
    answers another's theta (a rule that keeps ML's fit, or accepts the
    same candidate as ``always``) is not judged twice."""
    key = (class_name, episodes, seed, json.dumps(fit.theta, sort_keys=True))
    if key not in judgements:
        judgements[key] = (
            domain.evaluate(fit, rollouts=profile.rollouts or system.rollouts, seed=1),
            # The same MFMC seed for every method of a cell: the same start states.
            rbms.mfmc(domain, data, fit, seed=seed, on_exhausted="pessimistic"),
        )
    judged, estimate = judgements[key]
    selection = fit.report.get("selection") or {}
    return {
        "profile": profile.name, "system": system.name, "model_class": class_name, "episodes": episodes,
        "seed": seed, "method": method, "true_return": judged.mean, "true_se": judged.stderr,
        "rollouts": judged.rollouts, "theta": json.dumps(fit.theta, sort_keys=True), "mfmc": estimate.mean,
        "mfmc_se": estimate.stderr, "mfmc_match_distance": estimate.mean_match_distance,
        "search_J": fit.report.get("J", ""), "rule": selection.get("rule", ""),
        "accepted": selection.get("accepted", ""), "reason": selection.get("reason", ""),
        "seconds": round(seconds, 3), "commit": commit, "rbms_version": importlib.metadata.version("rbms"),
    }


def source_commit() -> str:
    """The commit of the checkout this battery runs from (with ``+dirty``
    when it has uncommitted changes), or an empty string outside git."""
    root = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""
    return head + ("+dirty" if dirty else "")


def read_rows(path: Path) -> List[Dict[str, str]]:
    """The store's rows; a row with fewer or more fields than the header
    (a write cut short, or rows run together) is an error naming its line."""
    if not path.exists():
        return []
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        rows = []
        for row in reader:
            if None in row or None in row.values():
                raise ValueError(f"{path}: line {reader.line_num}: a row of {len(COLUMNS)} fields expected; "
                                 f"this one was cut short or run into another (running the battery again "
                                 f"drops a cut-short last row)")
            rows.append(row)
        return rows


def drop_torn_last_row(path: Path, log=print) -> None:
    """Cut a last row left without its line end (the process was killed, or
    the disk filled, mid-write) off the store, so the next row does not run
    into it; its job runs again."""
    if not path.exists():
        return
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return
    end = data.rfind(b"\n") + 1
    line = data.count(b"\n") + 1
    with path.open("r+b") as f:
        f.truncate(end)
    log(f"{path}: dropped a last row cut short ({len(data) - end} bytes, line {line}); its job runs again")


#: Beside a store's ``runs.csv``: the settings its runs were made with
#: (a store without it was made with the package's defaults).
SETTINGS_FILE = "settings.json"


def check_store_settings(out: Path, settings: Tuple[Tuple[str, Any], ...], has_rows: bool) -> None:
    """Refuse to add runs made with other settings to a store (its rows
    would mix two experiments under one key); record them in a new store.
    Unknown setting names are refused before anything is written."""
    given = dict(settings)
    own = sorted(set(given) & {"accept", "budget", "restarts"})
    if own:
        raise ValueError(f"{', '.join(own)}: set by the battery itself (its methods and profiles), not by a setting")
    unknown = sorted(set(given) - set(rbms.fit_settings()))
    if unknown:
        raise ValueError(f"unknown fit setting(s) {', '.join(unknown)}; the settings are "
                         f"{', '.join(rbms.fit_settings())}")
    path = out / SETTINGS_FILE
    recorded = json.loads(path.read_text()) if path.exists() else {}
    if has_rows and recorded != given:
        raise ValueError(f"{path}: the runs in this store were made with settings {recorded or 'the defaults'}, "
                         f"not {given or 'the defaults'}; give another --out")
    if not has_rows:
        path.write_text(json.dumps(given, sort_keys=True) + "\n")


def job_key(row) -> Tuple[str, str, str, int, int, str]:
    return (str(row["profile"]), str(row["system"]), str(row["model_class"]), int(row["episodes"]),
            int(row["seed"]), str(row["method"]))


def check_rules(rules: Sequence[str]) -> None:
    """A ``ValueError`` naming the first of ``rules`` that is no accept
    rule of the package's."""
    for rule in rules:
        if rule not in rbms.accept_rules():
            raise ValueError(f"unknown accept rule {rule!r}; the rules are {', '.join(rbms.accept_rules())}")


def run(profile: Profile, out: Path, systems: Optional[Sequence[str]] = None, classes: Optional[Sequence[str]] = None,
        rules: Sequence[str] = (), log=print, plots: bool = True, only: Optional[Sequence[str]] = None) -> Path:
    """Every job of ``profile`` not yet in ``out/runs.csv``, appended to it
    as each finishes; then the summary (and with ``plots`` the figures).
    ``only`` restricts the methods (``ml``, ``rbms-default``, ...). Returns
    the CSV's path."""
    names = list(systems or profile.systems)
    for name in names:
        if name not in SYSTEMS:
            raise ValueError(f"unknown system {name!r}; the systems are {', '.join(SYSTEMS)}")
    check_rules(rules)
    known = {c for name in names for c in SYSTEMS[name].classes}
    for c in classes or ():
        if c not in known:
            raise ValueError(f"unknown model class {c!r}; these systems' classes are {', '.join(sorted(known))}")
    out.mkdir(parents=True, exist_ok=True)
    store = out / "runs.csv"
    drop_torn_last_row(store, log)
    done = {job_key(r) for r in read_rows(store)}
    check_store_settings(out, profile.settings, has_rows=bool(done))
    methods = BASE_METHODS + tuple(f"rbms-{r}" for r in rules if f"rbms-{r}" not in BASE_METHODS)
    if only is not None:
        methods = tuple(m for m in methods if m in only)
    commit = source_commit()  # once: the code this process imported
    new_file = not store.exists()
    with store.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        if new_file:
            writer.writeheader()
        for name in names:
            system = SYSTEMS[name]
            why = missing_requirements(system)
            if why:
                log(f"skipping {name}: {why}")
                continue
            run_system(system, profile, classes, methods, done, writer, f, log, commit)
    summarise(out, profile.name, log=log, plots=plots)
    return store


def run_system(system, profile, classes, methods, done, writer, f, log, commit) -> None:
    class_names = [c for c in system.classes if classes is None or c in classes]
    # Smallest data first, every seed, so a run cut short has whole cells.
    jobs = [(seed, n, c, m) for n in profile.episodes for seed in profile.seeds for c in class_names
            for m in methods if not (m == "true-constants" and system.classes[c].truth is None)]
    todo = [j for j in jobs if (profile.name, system.name, j[2], j[1], j[0], j[3]) not in done]
    log(f"{system.name}: {len(jobs) - len(todo)} of {len(jobs)} jobs already done")
    if not todo:
        return
    true_step = TrueStep(system)
    domains = {c: domain_of(system, c, profile, true_step) for c in class_names}
    env = make_env(system)
    truths = {c: (spec.truth(env) if spec.truth else None) for c, spec in system.classes.items()}
    env.close()
    logs: Dict[int, Dict[str, np.ndarray]] = {}
    judgements: Dict = {}
    fitted: Dict[Tuple[int, int, str], Dict[str, Tuple[rbms.Fit, float]]] = {}
    for i, (seed, episodes, c, method) in enumerate(todo, 1):
        if seed not in logs:
            start = time.perf_counter()
            logs[seed] = collect(system, max(profile.episodes), seed)
            log(f"{system.name}: logged {max(profile.episodes)} episodes for seed {seed} "
                f"({time.perf_counter() - start:.1f} s)")
        arrays = first_episodes(logs[seed], episodes)
        data = rbms.Dataset.from_arrays(**arrays, domain=domains[c])
        cell = (seed, episodes, c)
        if cell not in fitted:
            # Every job of the cell still to run, fitted at once (todo keeps a cell's jobs together).
            fitted = {cell: fit_methods([m for (s, n, k, m) in todo if (s, n, k) == cell], domains[c], data, seed,
                                        profile, truths[c])}
        fit, seconds = fitted[cell][method]
        row = job_row(system, c, episodes, seed, method, profile, domains[c], data, fit, seconds, commit,
                      judgements)
        writer.writerow(row)
        f.flush()
        accepted = f" accepted={row['accepted']}" if row["accepted"] != "" else ""
        log(f"[{system.name} {i}/{len(todo)}] {c} {episodes} ep seed {seed} {method}: true "
            f"{row['true_return']:.1f} ± {row['true_se']:.1f}, MFMC {row['mfmc']:.1f}{accepted} ({row['seconds']:.1f} s)")


# ------------------------------------------------------------------ summary


def _mean_se(values: Sequence[float]) -> Tuple[float, float]:
    v = np.asarray(values, dtype=np.float64)
    return float(v.mean()), (float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan"))


def cells(rows: Iterable[Dict[str, str]]) -> Dict[Tuple[str, str, int], Dict[str, Dict[int, Dict[str, str]]]]:
    """(system, class, episodes) -> method -> seed -> row."""
    table: Dict[Tuple[str, str, int], Dict[str, Dict[int, Dict[str, str]]]] = {}
    for r in rows:
        key = (r["system"], r["model_class"], int(r["episodes"]))
        table.setdefault(key, {}).setdefault(r["method"], {})[int(r["seed"])] = r
    return table


def worse_than_ml(by_method, method: str, return_range: Tuple[float, float]) -> Optional[Tuple[float, float]]:
    """(the mean over seeds of method - ML, its SE) when the method trails
    ML by more than max(2 SE, 1 % of the return range), else None. The
    difference is paired by seed (both fitted on the same log); with one
    seed its SE is the rollouts' SE of the two returns."""
    ml, other = by_method.get("ml", {}), by_method.get(method, {})
    seeds = sorted(set(ml) & set(other))
    if not seeds:
        return None
    diffs = [float(other[s]["true_return"]) - float(ml[s]["true_return"]) for s in seeds]
    mean, se = _mean_se(diffs)
    if len(seeds) == 1:
        s = seeds[0]
        se = math.hypot(float(other[s]["true_se"]), float(ml[s]["true_se"]))
    tolerance = max(2 * se, 0.01 * (return_range[1] - return_range[0]))
    return (mean, se) if mean < -tolerance else None


def summary_table(rows: List[Dict[str, str]]) -> str:
    """Markdown: mean true return ± SE over seeds per (system, class,
    episodes) and method, and the methods that trail ML."""
    table = cells(rows)
    methods = [m for m in BASE_METHODS if any(m in v for v in table.values())]
    methods += sorted({m for v in table.values() for m in v} - set(methods))
    # The default's column names the rule the package applied under it.
    default_rules = sorted({r["rule"] for r in rows if r["method"] == "rbms-default" and r["rule"]})
    labels = [f"{m} ({', '.join(default_rules)})" if m == "rbms-default" and default_rules else m for m in methods]
    head = ["system", "class", "episodes", "seeds"] + labels + ["worse than ML"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (system, class_name, episodes), by_method in sorted(table.items()):
        return_range = SYSTEMS[system].return_range
        seeds = len(by_method.get("ml", {}))
        # A rule "accepts" ML's own fit when the search ends there; only another answer counts.
        ml_theta = {seed: r["theta"] for seed, r in by_method.get("ml", {}).items()}
        entries = []
        for m in methods:
            runs = by_method.get(m, {})
            if not runs:
                entries.append("")
                continue
            mean, se = _mean_se([float(r["true_return"]) for r in runs.values()])
            decided = {seed: r for seed, r in runs.items() if r["accepted"] != ""}
            moved = sum(r["accepted"] == "True" and r["theta"] != ml_theta.get(seed) for seed, r in decided.items())
            took = f" ({moved}/{len(decided)} acc.)" if decided else ""
            entries.append(f"{mean:.1f} ± {se:.1f}{took}" if not math.isnan(se) else f"{mean:.1f}{took}")
        flagged = []
        for m in methods:
            if m != "ml":
                gap = worse_than_ml(by_method, m, return_range)
                if gap:
                    flagged.append(f"{m} ({gap[0]:+.1f} ± {gap[1]:.1f})")
        mistake = SYSTEMS[system].classes[class_name].mistake if class_name in SYSTEMS[system].classes else ""
        label = f"{class_name} (wrong)" if mistake else class_name
        lines.append("| " + " | ".join([system, label, str(episodes), str(seeds)] + entries
                                       + ["; ".join(flagged)]) + " |")
    return "\n".join(lines) + "\n"


def summarise(out: Path, profile: Optional[str] = None, log=print, plots: bool = True) -> Optional[Path]:
    """Write ``summary.md`` (and, with matplotlib, ``plots/``) from the
    rows of ``out/runs.csv`` (of ``profile``, when given)."""
    rows = [r for r in read_rows(out / "runs.csv") if profile is None or r["profile"] == profile]
    if not rows:
        log("no finished jobs to summarise")
        return None
    commits = sorted({r["commit"] for r in rows})
    versions = sorted({r["rbms_version"] for r in rows})
    settings_path = out / SETTINGS_FILE
    settings = json.loads(settings_path.read_text()) if settings_path.exists() else {}
    settings_note = (f"Every fit with {', '.join(f'{k} = {v}' for k, v in sorted(settings.items()))} "
                     f"(else the package's defaults). " if settings else "")
    text = (f"# External battery ({profile or 'all profiles'})\n\n{settings_note}"
            f"Mean true return ± SE over seeds (for rbms methods, on how many seeds the rule took an "
            f"answer other than ML's fit). \"worse than ML\": the method's mean, paired by seed, trails "
            f"ML's by more than max(2 SE, 1 % of the task's return range). Commit {', '.join(commits)}; rbms "
            f"{', '.join(versions)}.\n\n" + summary_table(rows))
    path = out / "summary.md"
    path.write_text(text)
    log(f"wrote {path}")
    if plots:
        plot(rows, out / "plots", log)
    return path


def plot(rows: List[Dict[str, str]], directory: Path, log=print) -> None:
    """One figure per (system, class): true return against episodes, a
    line per method, error bars the SE over seeds."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log("matplotlib is not installed: no plots")
        return
    directory.mkdir(parents=True, exist_ok=True)
    table = cells(rows)
    for system, class_name in sorted({(s, c) for s, c, _ in table}):
        fig, ax = plt.subplots(figsize=(5, 3.5))
        sizes = sorted(n for s, c, n in table if (s, c) == (system, class_name))
        methods = sorted({m for n in sizes for m in table[(system, class_name, n)]})
        for m in methods:
            xs, ys, es = [], [], []
            for n in sizes:
                runs = table[(system, class_name, n)].get(m)
                if runs:
                    mean, se = _mean_se([float(r["true_return"]) for r in runs.values()])
                    xs.append(n), ys.append(mean), es.append(0.0 if math.isnan(se) else se)
            ax.errorbar(xs, ys, yerr=es, marker="o", capsize=3, label=m)
        ax.set_xscale("log")
        ax.set_xlabel("logged episodes")
        ax.set_ylabel("true return")
        ax.set_title(f"{system}, {class_name}")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(directory / f"{system}-{class_name}.png", dpi=100)
        plt.close(fig)
    log(f"wrote plots to {directory}")
