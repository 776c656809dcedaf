#!/usr/bin/env bash
# The GPU measurements of session 3 (2026-12-14), in parts that each fit one short call of the lent machine.
#   bash benchmarks/gpu_session3.sh cylinders|stability|fsi|sphere300|rest|sweeps
# Run from the repo root on the device after the Warp wheel is in /tmp/warp-site; extra wheels in .whl/extra.
# Every run is bounded by --max-wall (the summary is still written) well inside its `timeout`.
set -uo pipefail
# shellcheck source=benchmarks/device_env.sh
source benchmarks/device_env.sh
case "${1:-}" in
cylinders)  # blockage: Re = 100 in a box 30 d across (h = 0.078 d)
    fpb 150 --scene cylinder --set domain.length=[30.0,30.0] --set domain.cells=[384,384] \
        --set bodies.0.center=[8.0,15.0] --t-end 100 --average-from 60 --max-wall 110
    ;;
stability)
    timeout 330 python3 benchmarks/stability_gpu.py --device cuda:0 --out "$OUT/stability-gpu.jsonl" \
        --cases long-periodic long-periodic-eq17 tg-mach0.5 pulse-mach0.4-strong disordered translating-body \
        rotating-body fast-swimmer float32-mach0.05 cylinder-impulsive-symmetric cylinder-re1000 2>&1 \
        | grep "^|\|^warp"
    ;;
fsi)  # the 3D swimmer at h = 1/64 (3.1M particles) for as long as 180 s allow; the 13.5M-particle step
    for a in "--set domain.cells=[192,128,128] --t-end 7 --cycles 2 --max-wall 130" \
             "--set domain.cells=[312,208,208] --t-end 0.04 --cycles 1"; do
        echo "== swimmer-3d $a"
        # shellcheck disable=SC2086
        timeout 280 python3 examples/swimmer.py --device cuda:0 --json "$OUT/fsi.jsonl" --scene swimmer-3d $a \
            2>&1 | tail -1
    done
    ;;
sphere300)  # the perturbation breaks the symmetry; the oblique wake needs t ~ 40 to settle
    fpb 420 --scene sphere --set fluid.reynolds=300 --set boundaries.perturbation=0.05 \
        --set boundaries.perturbation_until=10.0 --t-end 60 --average-from 38 --max-wall 300
    ;;
rest)
    python3 benchmarks/largest_lattice.py --device cuda:0 --cells 896 960 --timeout 60 --json "$OUT/largest.jsonl"
    echo "== remeshing sums: atomic scatter against gather (deterministic)"
    timeout 60 python3 -m warp_rsph.cli bench --device cuda:0 --dim 2 --cells 2048 --neighbours lattice \
        --remesh-sums scatter gather 2>&1 | tail -4
    timeout 90 python3 -m warp_rsph.cli bench --device cuda:0 --dim 3 --cells 256 --neighbours lattice \
        --remesh-sums scatter gather 2>&1 | tail -4
    timeout 100 python3 benchmarks/determinism_gpu.py --device cuda:0 --runs 5 --steps 1000 \
        > "$OUT/determinism.md" 2>&1; tail -12 "$OUT/determinism.md"
    ;;
sweeps)
    mkdir -p /tmp/ac-cyl
    timeout 240 python3 -m warp_rsph.cli study accuracy-cost --case cylinder --device cuda:0 --out /tmp/ac-cyl \
        --sweeps time-step kernel-width 2>&1 | tail -25
    cp -r /tmp/ac-cyl "$OUT/"
    ;;
*) echo "unknown part $1"; exit 2 ;;
esac
date -u
