#!/usr/bin/env bash
# Regenerate every example report in reports/ from the packaged cases (one command:
# `bash reports/regenerate.sh` from the repository root, with advisor installed).
# tests/test_screen.py, tests/test_optimize.py and tests/test_report.py check the committed
# numbers are current.
set -euo pipefail
cd "$(dirname "$0")"
for c in ieee39 three-area; do
  advisor screen "$c" --format json > "$c-screen.json"
  advisor screen "$c" > "$c-screen.txt"
done
advisor screen fleet > fleet-screen.txt
advisor optimize fleet --format json > fleet-optimize.json
advisor optimize fleet > fleet-optimize.txt
advisor screen placement > placement-screen.txt
advisor optimize placement --format json > placement-optimize.json
advisor optimize placement > placement-optimize.txt
# exit code 1: the job conforms but is unsafe (it runs on resonance as declared)
advisor verify ../cases/telemetry/frontier-node.csv --case ieee39 --job frontier \
  --format json > ieee39-verify-node.json || [ $? -eq 1 ]
advisor verify ../cases/telemetry/frontier-node.csv --case ieee39 --job frontier \
  > ieee39-verify-node.txt || [ $? -eq 1 ]
advisor report ieee39 --out ieee39 > /dev/null
advisor report fleet --plan --out fleet > /dev/null
advisor report placement --plan --out placement > /dev/null
echo "reports regenerated in $(pwd)"
