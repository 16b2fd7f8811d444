#!/usr/bin/env bash
# Fig. 4(a) under the RLPy 2013 reading (rlpy-fig4a.toml): writes
# fig4a-rlpy.{csv,png,svg} (profile `probe`, f <= 1) and fig4a-rlpy-high.csv
# (profile `probe-high`, f = 1.5 and 2) beside this script. 10,000 episodes
# per point: hours on a laptop. The store is kept in a temporary directory.
#   RBMS=path/to/rbms ./fig4a-rlpy.sh
set -euo pipefail
cd "$(dirname "$0")"
B=${RBMS:-rbms}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for profile in probe probe-high; do
  echo "== $profile" >&2
  "$B" experiment run rlpy-fig4a.toml --profile "$profile" --store "$work/runs.db" --quiet
  "$B" experiment report rlpy-fig4a.toml --profile "$profile" --store "$work/runs.db" --out "$work/$profile"
done
cp "$work/probe/fig4a-rlpy.csv" "$work/probe/fig4a-rlpy.png" "$work/probe/fig4a-rlpy.svg" .
# The high winds are a table only (their returns are off the figure's scale).
cp "$work/probe-high/fig4a-rlpy.csv" fig4a-rlpy-high.csv
echo "wrote fig4a-rlpy.{csv,png,svg} and fig4a-rlpy-high.csv in $(pwd)" >&2
