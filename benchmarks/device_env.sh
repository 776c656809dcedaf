# Sourced by the GPU batch scripts (benchmarks/gpu_*.sh) on the lent device, from the repo root, after the Warp
# wheel is in /tmp/warp-site: the extra wheels into /tmp/site, PYTHONPATH, $OUT, the card's name, and fpb (one
# examples/flow_past_body.py run, bounded by a timeout, appending to $OUT/validation.jsonl).
export PYTHONPATH=/tmp/warp-site:/tmp/site:$PWD PYTHONUNBUFFERED=1
[ -d /tmp/site/pydantic ] || python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site \
    .whl/extra/*.whl 2>&1 | tail -2
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader; date -u
fpb() { local t=$1; shift; echo "== fpb $*"; timeout "$t" python3 examples/flow_past_body.py --device cuda:0 \
    --json "$OUT/validation.jsonl" "$@" 2>&1 | tail -3; }
