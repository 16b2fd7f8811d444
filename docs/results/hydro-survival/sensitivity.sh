#!/usr/bin/env bash
# The sensitivity diagnostic on the hydrodynamic surrogate per survival reward b:
# 316 episodes of the poor hand-designed controllers (seed 1), 40 random models.
set -e
B=${RBMS:-rbms}  # the rbms binary
for b in 0 0.1 0.3 1; do
  $B collect --domain hydro-cart-pole --set survival_reward=$b --episodes 316 --seed 1 --out h316-b$b.csv > /dev/null
  $B sensitivity --domain hydro-cart-pole --set survival_reward=$b --data h316-b$b.csv \
    --draws 40 --rollouts 10 --quiet --json --csv draws-b$b.csv > sens-b$b.json
  echo "b=$b done"
done
