#!/usr/bin/env bash
# GPU runs of the self-propelled swimmer (paper Sec. 5; docs/validation.md, "Moving and free bodies"), for one H100.
# Run on the device from the repo root; each run appends a JSON line (summary and swimmer history) to $OUT/fsi.jsonl
# and prints a one-line summary. The falling sphere is scripted elsewhere (gpu_validation*.sh).
#   (a) 2D swimmer at the paper's setup: 4 x 2, h = 1/128 (131,072 particles), RK4, Mach 0.1, 8 cycles
#       (estimate: ~15,200 steps at ~0.7 ms = ~11 s stepping + ~1 min compile and set-up; bounded at 150 s stepping)
#   (b) 3D swimmer, 3 x 2 x 2 at h = 1/80 (6.1 million particles), RK4, 3.5 cycles (estimate: ~3,450 steps at
#       ~50 ms = ~175 s stepping from 2.8e8 particle-updates/s per RK2 step, RK4 = 2 RK2, +15% for the IB and the
#       swimmer, + ~1 min compile and set-up; the stepping is bounded at 200 s, and the run reports what it reached)
# Total: about 5.5 minutes of GPU time (bounded by the timeouts at 10 minutes).
set -uo pipefail
export PYTHONPATH=/tmp/warp-site:/tmp/site:$PWD PYTHONUNBUFFERED=1
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/extra/*.whl 2>&1 | tail -2
OUT=${OUT:-/tmp/out}; J=$OUT/fsi.jsonl
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader; date -u
run() { local t=$1; shift; echo "== $*"; timeout "$t" python3 examples/swimmer.py --device cuda:0 --json "$J" "$@" 2>&1 | tail -1; }
run 270 --scene swimmer-2d --t-end 8 --cycles 2 --max-wall 150
run 330 --scene swimmer-3d --set domain.cells=[240,160,160] --t-end 3.5 --cycles 1 --max-wall 200
date -u
