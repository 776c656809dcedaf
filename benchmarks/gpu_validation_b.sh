#!/usr/bin/env bash
# GPU validation runs for the body scenes (docs/validation.md). Run on the device from the repo root;
# each run appends a JSON line (summary and Cd/Cl history) to $OUT/validation.jsonl.
set -uo pipefail
export PYTHONPATH=/tmp/warp-site:/tmp/site:$PWD PYTHONUNBUFFERED=1
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/extra/*.whl 2>&1 | tail -2
OUT=${OUT:-/tmp/out}; J=$OUT/validation.jsonl
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader; date -u
run() { local t=$1; shift; echo "== $*"; timeout "$t" python3 examples/flow_past_body.py --device cuda:0 --json "$J" "$@" 2>&1 | tail -1; }
run 150 --scene sphere --t-end 20 --average-from 14
run 100 --scene cylinder --set fluid.reynolds=200 --t-end 150 --average-from 100
run 140 --scene cylinder --set domain.cells=[576,288] --set time.dt=none --t-end 150 --average-from 100
