#!/usr/bin/env bash
# All GPU measurements of a session in one call (see docs/performance.md). Run on the device machine from the
# repo root after the Warp wheel is installed in /tmp/warp-site; extra wheels in .whl/extra.
set -uo pipefail
export PYTHONPATH=/tmp/warp-site:/tmp/site:$PWD PYTHONUNBUFFERED=1
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/extra/*.whl 2>&1 | tail -2
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
date -u
python3 -m warp_rsph.cli info
echo "== tests on cuda:0"
python3 -m pytest -q -x tests -k "cuda" -p no:cacheprovider 2>&1 | tail -5
echo "== devices agree"
python3 benchmarks/compare_devices.py --cells 64 --t-end 0.2
echo "== bench"
python3 -m warp_rsph.cli bench --device cuda:0 ${BENCH_ARGS:-}
