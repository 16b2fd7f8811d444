#!/usr/bin/env bash
# The sensitivity diagnostic (true system only) per cart-pole reading and wind.
B=${RBMS:-rbms}
set -e
spec=""
rlpy="--set force=10 --set pole_mass=0.1 --set cart_mass=1 --set pole_length=0.5 --set true_psidot_clip=2 --set true_x_clip=2.4 --set true_xdot_clip=6"
fine="--set true_substeps=20"
for reading in spec rlpy fine rlpyfine; do
  case $reading in spec) s="$spec";; rlpy) s="$rlpy";; fine) s="$fine";; rlpyfine) s="$rlpy $fine";; esac
  for f in ${WINDS:-0 0.3 1}; do
    echo "== $reading f=$f"
    $B sensitivity --domain cart-pole $s --set wind=$f --draws ${DRAWS:-40} --rollouts 10 --threshold 400 --quiet --json > $reading-f$f.json  # one JSON report per reading and wind
    python3 -c "
import json,sys; r=json.load(open('$reading-f$f.json')); t=r['true_system']
print('  quantiles', [round(q) for q in t['quantiles']], 'poor_share %.2f'%t['poor_share'], 'frac>=400 %.2f'%t['at_least'][1])"
  done
done
