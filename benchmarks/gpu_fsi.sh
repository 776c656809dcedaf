#!/usr/bin/env bash
# GPU runs of the self-propelled swimmer (paper Sec. 5; docs/validation.md, "Moving and free bodies"), for one H100.
# Run on the device from the repo root; each run appends a JSON line (summary and swimmer history) to $OUT/fsi.jsonl
# and prints a one-line summary. The falling sphere is scripted elsewhere (gpu_validation*.sh).
#   (a) 2D swimmer at the paper's setup: 4 x 2, h = 1/128 (131,072 particles), RK4, Mach 0.1, 8 cycles
#       (estimate: ~15,200 steps at ~0.7 ms = ~11 s stepping + ~1 min compile and set-up; bounded at 150 s stepping)
#   (b) 3D swimmer, 3 x 2 x 2 at h = 1/64 (3.1 million particles), RK4, 4 cycles (estimate: ~3,500 steps at
#       ~25 ms from 2.8e8 particle-updates/s per RK2 step, RK4 = 2 RK2, +15% for the IB and the swimmer; the
#       stepping is bounded at 110 s, and the run reports what it reached). h = 1/80 (6.1 million) would need
#       ~4 minutes for 3.5 cycles: --set domain.cells=[240,160,160]
#   (c) the step time at 13.5 million particles (h = 1/104), a few steps, against the paper's 70 s per step
# Total: about 5 minutes of GPU time with compilation.
set -uo pipefail
export PYTHONPATH=/tmp/warp-site:/tmp/site:$PWD PYTHONUNBUFFERED=1
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/extra/*.whl 2>&1 | tail -2
OUT=${OUT:-/tmp/out}; J=$OUT/fsi.jsonl
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader; date -u
run() { local t=$1; shift; echo "== $*"; timeout "$t" python3 examples/swimmer.py --device cuda:0 --json "$J" "$@" 2>&1 | tail -1; }
run 100 --scene swimmer-2d --t-end 8 --cycles 2 --max-wall 50
# the paper's 3D step: 70 s for 13 million particles on 32 processors; ours at 13.5 million (h = 1/104), a few steps
run 60 --scene swimmer-3d --set domain.cells=[312,208,208] --t-end 0.02 --cycles 1
run 90 --scene swimmer-3d --set domain.cells=[192,128,128] --t-end 4 --cycles 1 --max-wall 40
date -u
