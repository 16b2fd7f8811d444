"""python -m benchmarks.external --profile quick|full --out DIR [options]

Runs the battery's jobs not yet in DIR/runs.csv, appending a row as each
finishes, then writes DIR/summary.md and DIR/plots/. Interrupt and rerun
at will: finished jobs are skipped.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from .battery import PROFILES, check_rules, run, summarise
from .systems import SYSTEMS


def _names(text: str):
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise argparse.ArgumentTypeError(f"{', '.join(repeated)} given twice")
    return names


def _numbers(text: str):
    try:
        numbers = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    repeated = sorted({n for n in numbers if numbers.count(n) > 1})
    if repeated:
        raise argparse.ArgumentTypeError(f"{', '.join(map(str, repeated))} given twice")
    return numbers


def _setting(text: str):
    """``KEY=VALUE``, the value an integer, a number or else a string."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    for kind in (int, float):
        try:
            return key, kind(value)
        except ValueError:
            pass
    return key, value


def _narrowed(profile, field: str, given):
    """``profile`` with ``field`` (episodes or seeds) cut to ``given``, which
    must be among the profile's own: a shard of a profile writes rows that
    are the profile's, so shards share one store."""
    if given is None:
        return profile
    own = getattr(profile, field)
    extra = [v for v in given if v not in own]
    if extra or not given:
        raise ValueError(f"--{field} must name some of the {profile.name} profile's {field} "
                         f"({', '.join(map(str, own))}), got {', '.join(map(str, given)) or 'none'}")
    return dataclasses.replace(profile, **{field: tuple(v for v in own if v in given)})


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.external", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--profile", choices=sorted(PROFILES), default="quick")
    parser.add_argument("--out", type=Path, required=True, help="the resumable store: runs.csv, summary.md, plots/")
    parser.add_argument("--systems", type=_names, help=f"comma-separated, of {', '.join(SYSTEMS)} "
                        "(default: the profile's)")
    parser.add_argument("--classes", type=_names, help="comma-separated model class names (default: all)")
    parser.add_argument("--episodes", type=_numbers,
                        help="comma-separated data sizes, some of the profile's (default: all of them)")
    parser.add_argument("--seeds", type=_numbers, help="comma-separated seeds, some of the profile's (default: all)")
    parser.add_argument("--rules", type=_names, default=[],
                        help="extra RBMS accept rules to run besides always and the default, e.g. confident")
    parser.add_argument("--set", type=_setting, action="append", default=[], metavar="KEY=VALUE",
                        help="a keyword setting of every fit, e.g. coarsen=2 (repeatable; a store keeps one set of "
                        "settings, recorded in its settings.json)")
    parser.add_argument("--summary-only", action="store_true", help="rewrite the summary and plots; run nothing")
    args = parser.parse_args(argv)
    try:
        check_rules(args.rules)
    except ValueError as e:
        parser.error(f"--rules: {e}")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out}: not a folder (the store is a folder holding runs.csv)")
    if args.summary_only:
        try:
            return 0 if summarise(args.out, args.profile) else 1
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    try:
        profile = _narrowed(_narrowed(PROFILES[args.profile], "episodes", args.episodes), "seeds", args.seeds)
        profile = dataclasses.replace(profile, settings=tuple(args.set))
        run(profile, args.out, systems=args.systems, classes=args.classes, rules=args.rules,
            log=lambda line: print(line, flush=True))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
