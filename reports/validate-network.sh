#!/usr/bin/env bash
# Issue 5's acceptance study: ANDES time-domain simulation of each job's square wave at its bus
# against the network-response screen and the two-area screen, T_iter from 1 to 10 s, on
# cases/ieee39-network.yaml (needs advisor[network]). Each wave swings about the case's
# operating point, every site's mean draw added at its bus, which is also the point the network
# response is linearised about (issue 13). About 45 s per simulated period on one core, so
# about 25 minutes on two: not in CI (tests/test_network.py checks a few periods, and that the
# committed tables meet the 10 % acceptance bound; issue 13's 3 % at 25 MW on the last study).
set -euo pipefail
cd "$(dirname "$0")"
case=../cases/ieee39-network.yaml
# the main sweep: loads at buses 12 and 16
advisor validate "$case" --job frontier --job second \
  --periods 1,1.25,1.5,1.75,2,2.5,3,3.5,4,5,6,7,8,9,10 --workers 2 \
  --out ieee39-network-validation > ieee39-network-validation.txt
# held out: other buses (3, 24), other duties (0.7, 0.6) and periods off the main grid
advisor validate "$case" --job held-out-3 --job held-out-24 \
  --periods 1.1,1.56,2.2,3.2,4.7,6.5,8.5 --workers 2 \
  --out ieee39-network-held-out > ieee39-network-held-out.txt
# issue 13: a 25 MW wave at bus 21 beside a 150 000-GPU campus (121 MW mean at the bus)
advisor validate ieee39-network-bus21.yaml --job probe \
  --periods 1,1.5,2,2.5,3,4,5,6,8,10 --workers 2 \
  --out ieee39-network-bus21 > ieee39-network-bus21.txt
echo "network validation regenerated in $(pwd)"
