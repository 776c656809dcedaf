#!/usr/bin/env bash
# The GPU measurements of session 4 (2026-12-14), in parts that each fit one call of the lent machine (10 min).
#   bash benchmarks/gpu_session4.sh hard|swim3d|flows|swimdiag|swimnan|sphere300long|re1000filter
# Run from the repo root on the device after the Warp wheel is in /tmp/warp-site; extra wheels in .whl/extra.
# Every run is bounded by --max-wall (the summary is still written) or a timeout well inside the call's limit.
set -uo pipefail
# shellcheck source=benchmarks/device_env.sh
source benchmarks/device_env.sh
case "${1:-}" in
hard)  # issue 7: the hard cases not yet run on the GPU; the Poiseuille table with the wall reflection in float32
    timeout 330 python3 benchmarks/stability_gpu.py --device cuda:0 --out "$OUT/stability-gpu.jsonl" \
        --cases cylinder-re100 cylinder-impulsive-symmetric tg-mach0.3 pulse-mach0.4 low-re long-periodic-eq17 \
        float32-mach0.01 2>&1 | grep "^|\|^warp\|rror"
    echo "== poiseuille"
    timeout 150 python3 examples/poiseuille.py --device cuda:0 --cells 16 32 64 --t-end 70 2>&1 | tail -8
    ;;
swim3d)  # issue 4: the 3D swimmer at the finest lattice whose 7 cycles fit one 10-minute call: h = 1/88
    # (the h = 1/64 run stepped 3.1M particles at 1.46e8 particle-updates/s: 8.2M x 7590 steps ~ 425 s)
    timeout 585 python3 examples/swimmer.py --device cuda:0 --json "$OUT/fsi.jsonl" --scene swimmer-3d \
        --set "domain.cells=[264,176,176]" --t-end 7 --cycles 2 --max-wall 530 2>&1 | tail -2
    ;;
flows)  # issue 3: sphere Re = 300 (Table 2); the cylinder's St in the 30 d box at Mach 0.025 (half the scene's)
    fpb 400 --scene sphere --set fluid.reynolds=300 --set boundaries.perturbation=0.05 \
        --set boundaries.perturbation_until=10.0 --t-end 60 --average-from 38 --max-wall 280
    fpb 170 --scene cylinder --set "domain.length=[30.0,30.0]" --set "domain.cells=[384,384]" \
        --set "bodies.0.center=[8.0,15.0]" --set fluid.mach=0.025 --set time.dt=5.0e-4 --t-end 100 \
        --average-from 60 --max-wall 115
    ;;
swimdiag)  # the h = 1/88 swimmer blew up at t = 1.48 in float32: its force history every 10 steps, and float64
    for prec in float32 float64; do
        echo "== swimmer-3d h = 1/88 $prec"
        timeout 270 python3 -m warp_rsph.cli run swimmer-3d --device cuda:0 --out "$OUT/s88-$prec" --overwrite \
            --t-end 1.56 --precision $prec --quiet --set "domain.cells=[264,176,176]" \
            --set output.diagnostics_every=10 --set output.fields_every=none 2>&1 | tail -3
        rm -rf "$OUT/s88-$prec/checkpoints"
    done
    ;;
swimnan)  # where the h = 1/88 swimmer's non-finite values start (between steps 1510 and 1520)
    echo "== the pulses with the exact acoustic energy"
    timeout 60 python3 benchmarks/stability_gpu.py --device cuda:0 --out "$OUT/stability-gpu.jsonl" \
        --cases pulse-mach0.4 pulse-mach0.4-strong 2>&1 | grep "^|"
    timeout 60 python3 benchmarks/stability_gpu.py --device cuda:0 --out "$OUT/stability-gpu.jsonl" --precision float64 \
        --cases cylinder-impulsive-symmetric 2>&1 | grep "^| cyl"
    timeout ${DEBUG_TIMEOUT:-330} python3 benchmarks/debug_blowup.py --device cuda:0 --scene swimmer-3d \
        --set "domain.cells=[264,176,176]" --from-step 1508 --steps 14 2>&1 | grep -v "^Module\|^Warp\|^   \""
    ;;
sphere300long)  # Table 2 needs the periodic oblique wake: t = 95 (~545 s on an H100 at 17.2 ms/step), St and CL over
    # t = 55-95 (5 periods at St 0.134)
    fpb 595 --scene sphere --set fluid.reynolds=300 --set boundaries.perturbation=0.05 \
        --set boundaries.perturbation_until=10.0 --t-end 95 --average-from 55 --max-wall 550
    ;;
re1000filter)  # Re = 1000 with the density-only filter every 100 steps (stable on the CPU past the unfiltered
    # blow-up, docs/stability.md) at the paper's h = 0.052 d; and Re = 100 with the same filter (does it spoil it?)
    for re in 1000 100; do
        fpb 200 --scene cylinder --set fluid.reynolds=$re --set "domain.cells=[576,288]" --set time.dt=none \
            --set effects.filter_every=100 --set effects.filter_momentum=false --t-end 150 --average-from 100 \
            --max-wall 170
    done
    ;;
*) echo "unknown part $1"; exit 2 ;;
esac
date -u
