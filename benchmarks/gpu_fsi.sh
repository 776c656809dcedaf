#!/usr/bin/env bash
# GPU runs of the self-propelled swimmer (paper Sec. 5; docs/validation.md, "Self-propelled swimmer at the paper's
# setup"), for one H100 or H200. Run on the device from the repo root after the Warp wheel is in /tmp/warp-site;
# each run appends a JSON line (summary and swimmer history) to $OUT/fsi.jsonl and prints a one-line summary.
# --max-wall stops the stepping and still writes the record; it is kept well below each `timeout`, which would
# kill the run before it writes anything.
#   (a) 2D swimmer at the paper's setup: 4 x 2, h = 1/128 (131,072 particles), RK4, Mach 0.1, 16 cycles for the
#       terminal speed (measured on an H200: 8 cycles = 15,207 steps in 20.1 s; 16 cycles ~ 40 s + set-up)
#   (b) 3D swimmer, 3 x 2 x 2 at h = 1/64 (3.1 million particles), RK4, 7 cycles (estimated ~6,000 steps at
#       ~25 ms = ~150 s from the 13.5M-particle step below scaled by particle count; stepping bounded at 200 s)
#   (c) the step time at 13.5 million particles (h = 1/104; measured 0.10 s per step on an H200, 77 steps)
# Total: about 5 minutes of GPU time with compilation.
set -uo pipefail
export PYTHONPATH=/tmp/warp-site:/tmp/site:$PWD PYTHONUNBUFFERED=1
[ -d /tmp/site/pydantic ] || python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site \
    .whl/extra/*.whl 2>&1 | tail -2
OUT=${OUT:-/tmp/out}; J=$OUT/fsi.jsonl
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader; date -u
run() { local t=$1; shift; echo "== $*"; timeout "$t" python3 examples/swimmer.py --device cuda:0 --json "$J" "$@" 2>&1 | tail -1; }
run 150 --scene swimmer-2d --t-end 16 --cycles 2 --max-wall 80
run 300 --scene swimmer-3d --set domain.cells=[192,128,128] --t-end 7 --cycles 2 --max-wall 200
run 90 --scene swimmer-3d --set domain.cells=[312,208,208] --t-end 0.06 --cycles 1
date -u
