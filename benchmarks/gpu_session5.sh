#!/usr/bin/env bash
# The GPU measurements of session 5 (2026-12-14), in parts that each fit one call of the lent machine (10 min).
#   bash benchmarks/gpu_session5.sh swimprobe|swimspike|swim88short|peskin
# (the 7-cycle swimmer at h = 1/88 and the long sphere run are benchmarks/gpu_session4.sh swim3d / sphere300long).
# Run from the repo root on the device after the Warp wheel is in /tmp/warp-site; extra wheels in .whl/extra.
set -uo pipefail
# shellcheck source=benchmarks/device_env.sh
source benchmarks/device_env.sh
swimmer88() {  # the 3D swimmer at h = 1/88 to t = $1 with extra --set arguments, diagnostics every 10 steps
    local t_end=$1 name=$2; shift 2
    echo "== swimmer-3d h = 1/88 $*"
    timeout 170 python3 -m warp_rsph.cli run swimmer-3d --device cuda:0 --out "$OUT/$name" --overwrite \
        --t-end "$t_end" --quiet --set "domain.cells=[264,176,176]" --set output.diagnostics_every=10 \
        --set output.fields_every=none "$@" 2>&1 | tail -3
    rm -rf "${OUT:?}/$name/checkpoints"
}
debug88() {  # benchmarks/debug_blowup.py on the h = 1/88 swimmer without the normalisation, from step 1508
    timeout "${DEBUG_TIMEOUT:-300}" python3 benchmarks/debug_blowup.py --device cuda:0 --scene swimmer-3d \
        --set "domain.cells=[264,176,176]" --set numerics.ib_normalise=false --from-step 1508 "$@" 2>&1 \
        | grep -v "^Module\|^Warp\|^   \""
}
case "${1:-}" in
swimprobe)  # issue 4 (ran, docs/data/swimmer3d-h88-blowup-trace-h100-2026-12-14.log): where the h = 1/88 swimmer without the
    # normalisation first goes non-finite (step 1513), and the same lattice with twice the added mass
    debug88 --steps 14
    swimmer88 1.60 s88-am4 --set numerics.ib_normalise=false --set numerics.swimmer_added_mass=4.0
    ;;
swimspike)  # which launch of step 1511 makes the first fast particle (max |u| 0.73 -> 2.9), and where
    debug88 --steps 6 --spike 1.5
    ;;
swim88short)  # issue 4 (ran): the h = 1/88 swimmer with the scene's numerics.ib_normalise past t = 1.40 (110 s)
    timeout 160 python3 examples/swimmer.py --device cuda:0 --json "$OUT/fsi.jsonl" --scene swimmer-3d \
        --set "domain.cells=[264,176,176]" --t-end 7 --cycles 0.5 --max-wall 110 2>&1 | tail -2
    ;;
peskin)  # issue 3: the cylinder at Re = 100 (the scene) and Re = 1000 (h = 0.052 d, unstable with M4') with
    # Peskin's positive delta in the IB (numerics.ib_kernel = peskin4). On the CPU (h = 0.078 d) Re = 1000 lost the
    # near-wall mode with it but blew up at t = 22.98 in the near wake: here with the paper's density filter too
    fpb 110 --scene cylinder --set numerics.ib_kernel=peskin4 --t-end 150 --average-from 100 --max-wall 90
    fpb 260 --scene cylinder --set numerics.ib_kernel=peskin4 --set fluid.reynolds=1000 \
        --set "domain.cells=[576,288]" --set time.dt=none --set effects.filter_every=100 \
        --set effects.filter_momentum=false --t-end 150 --average-from 100 --max-wall 230
    ;;
*) echo "unknown part $1"; exit 2 ;;
esac
date -u
