"""python -m benchmarks.external --profile quick|full --out DIR [options]

Runs the battery's jobs not yet in DIR/runs.csv, appending a row as each
finishes, then writes DIR/summary.md and DIR/plots/. Interrupt and rerun
at will: finished jobs are skipped.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .battery import PROFILES, run, summarise
from .systems import SYSTEMS


def _names(text: str):
    return [t for t in text.split(",") if t]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.external", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--profile", choices=sorted(PROFILES), default="quick")
    parser.add_argument("--out", type=Path, required=True, help="the resumable store: runs.csv, summary.md, plots/")
    parser.add_argument("--systems", type=_names, help=f"comma-separated, of {', '.join(SYSTEMS)} "
                        "(default: the profile's)")
    parser.add_argument("--classes", type=_names, help="comma-separated model class names (default: all)")
    parser.add_argument("--rules", type=_names, default=[],
                        help="extra RBMS accept rules to run besides always and the default, e.g. confident")
    parser.add_argument("--summary-only", action="store_true", help="rewrite the summary and plots; run nothing")
    args = parser.parse_args(argv)
    if args.summary_only:
        return 0 if summarise(args.out, args.profile) else 1
    try:
        run(PROFILES[args.profile], args.out, systems=args.systems, classes=args.classes, rules=args.rules,
            log=lambda line: print(line, flush=True))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
