#!/usr/bin/env bash
# The sensitivity diagnostic (true system only, no data) per cart-pole
# reading and wind: writes sensitivity.csv beside this script, one row per
# reading and wind (40 random models over the class's box, 10 rollouts
# each, seed 1; poor_share, quantiles and the fraction of draws >= 400 from
# each run's --json report, which is kept in a temporary directory only).
#   RBMS=path/to/rbms DRAWS=40 WINDS="0 0.3 1" ./sensitivity.sh
set -euo pipefail
cd "$(dirname "$0")"
B=${RBMS:-rbms}
draws=${DRAWS:-40}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
spec=""
rlpy="--set force=10 --set pole_mass=0.1 --set cart_mass=1 --set pole_length=0.5 --set true_psidot_clip=2 --set true_x_clip=2.4 --set true_xdot_clip=6"
fine="--set true_substeps=20"
for reading in spec fine rlpy rlpyfine; do
  case $reading in spec) s="$spec";; rlpy) s="$rlpy";; fine) s="$fine";; rlpyfine) s="$rlpy $fine";; esac
  for f in ${WINDS:-0 0.3 1}; do
    echo "== $reading f=$f" >&2
    # shellcheck disable=SC2086 # $s is a list of flags
    $B sensitivity --domain cart-pole $s --set wind="$f" --draws "$draws" --rollouts 10 \
      --threshold 400 --quiet --json > "$work/$reading-f$f.json"
  done
done
python3 - "$work" "$draws" ${WINDS:-0 0.3 1} > sensitivity.csv <<'PY'
import json, sys
work, draws, winds = sys.argv[1], sys.argv[2], sys.argv[3:]
print("reading,wind,draws,fraction_at_least_400,poor_share,q10,median,max")
for reading in ["spec", "fine", "rlpy", "rlpyfine"]:
    for f in winds:
        t = json.load(open(f"{work}/{reading}-f{f}.json"))["true_system"]
        q = t["quantiles"]  # min, 10 %, 25 %, 50 %, 75 %, 90 %, max
        print(",".join(map(str, [reading, f, draws, t["at_least"][1], t["poor_share"], q[1], q[3], q[6]])))
PY
echo "wrote $(pwd)/sensitivity.csv" >&2
