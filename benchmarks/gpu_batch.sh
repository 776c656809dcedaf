#!/usr/bin/env bash
# The GPU measurements of session 2 (2026-12-13), in parts that each fit one short call of the lent machine
# (the machine was taken back mid-call before: keep each under ~5 minutes and write as results come).
#   bash benchmarks/gpu_batch.sh speed|memory|channel|cylinder|cylinder1000|richardson|sphere|falling|accuracy|
#                                stability|re1000
# Run from the repo root on the device after the Warp wheel is in /tmp/warp-site; extra wheels in .whl/extra.
# Output: logs and JSON lines under $OUT (default /tmp/out).
set -uo pipefail
# shellcheck source=benchmarks/device_env.sh
source benchmarks/device_env.sh
case "${1:-}" in
speed)
    timeout 60 python3 -m warp_rsph.cli bench --device cuda:0 --kernels --dim 2 --cells 2048
    timeout 60 python3 -m warp_rsph.cli bench --device cuda:0 --kernels --dim 3 --cells 256
    for prec in float32 float64; do
        timeout 40 python3 -m warp_rsph.cli bench --device cuda:0 --precision $prec --dim 2 --cells 2048 \
            --neighbours lattice 2>&1 | tail -3
        timeout 60 python3 -m warp_rsph.cli bench --device cuda:0 --precision $prec --dim 3 --cells 256 \
            --neighbours lattice 2>&1 | tail -3
    done
    echo "== remeshing sums: atomic scatter against gather (deterministic)"
    timeout 60 python3 -m warp_rsph.cli bench --device cuda:0 --dim 2 --cells 2048 --neighbours lattice \
        --remesh-sums scatter gather 2>&1 | tail -4
    timeout 90 python3 -m warp_rsph.cli bench --device cuda:0 --dim 3 --cells 256 --neighbours lattice \
        --remesh-sums scatter gather 2>&1 | tail -4
    timeout 60 python3 benchmarks/compare_warp_sph.py --device cuda:0
    echo "== IB cost (2D cylinder 1536 x 768, 3D sphere)"
    timeout 60 python3 benchmarks/ib_cost.py --device cuda:0 --scene cylinder --cells 1536 768 --set time.dt=none \
        --integrator rk2
    timeout 60 python3 benchmarks/ib_cost.py --device cuda:0 --scene sphere --integrator rk2
    ;;
memory)
    python3 benchmarks/largest_lattice.py --device cuda:0 --cells 896 960 --timeout 90 --json "$OUT/largest.jsonl"
    ;;
channel)
    echo "== poiseuille (paper setup, t = 70)"
    timeout 100 python3 examples/poiseuille.py --device cuda:0 --cells 16 32 64 --t-end 70
    timeout 100 python3 benchmarks/determinism_gpu.py --device cuda:0 --runs 5 --steps 1000 \
        > "$OUT/determinism.md" 2>&1; tail -12 "$OUT/determinism.md"
    ;;
cylinder)
    fpb 170 --scene cylinder --set domain.cells=[576,288] --set time.dt=none --t-end 150 --average-from 100
    fpb 90 --scene cylinder --set fluid.reynolds=200 --t-end 150 --average-from 100
    ;;
cylinder1000)
    fpb 90 --scene cylinder --set fluid.reynolds=1000 --t-end 150 --average-from 100
    ;;
richardson)  # steady Re = 40: wall vorticity at h = 0.078, 0.052, 0.035 d (ratio 1.5)
    for nx in 384 576 864; do
        fpb 150 --scene cylinder --set fluid.reynolds=40 --set boundaries.perturbation=0.0 \
            --set domain.cells=[$nx,$((nx / 2))] --set time.dt=none --t-end 40 --average-from 30
    done
    ;;
sphere)
    fpb 240 --scene sphere --t-end 20 --average-from 14
    ;;
falling)
    for c in "[48,160,48]" "[96,320,96]"; do
        echo "== falling sphere $c"
        timeout 200 python3 examples/falling_sphere.py --device cuda:0 --set "domain.cells=$c" \
            --json "$OUT/falling.jsonl" 2>&1 | tail -1
    done
    ;;
accuracy)
    mkdir -p /tmp/ac-cyl
    timeout 280 python3 -m warp_rsph.cli study accuracy-cost --case cylinder --device cuda:0 --out /tmp/ac-cyl \
        2>&1 | tail -25
    cp -r /tmp/ac-cyl "$OUT/"
    ;;
stability)  # the quick hard cases first (each under a minute on an H200), then the long cylinder
    timeout 200 python3 benchmarks/stability_gpu.py --device cuda:0 --out "$OUT/stability-gpu.jsonl" \
        --cases long-periodic long-periodic-eq17 tg-mach0.5 pulse-mach0.4-strong disordered translating-body \
        float32-mach0.05 cylinder-impulsive-symmetric 2>&1 | grep "^|\|^warp"
    ;;
re1000)  # also the blockage check: the same Re = 100 cylinder in a box twice as wide (30 d across)
    fpb 90 --scene cylinder --set domain.length=[30.0,30.0] --set domain.cells=[384,384] \
        --set bodies.0.center=[8.0,15.0] --t-end 100 --average-from 60
    fpb 80 --scene cylinder --set fluid.reynolds=1000 --set domain.cells=[576,288] --set time.dt=none \
        --t-end 60 --average-from 40
    python3 benchmarks/largest_lattice.py --device cuda:0 --cells 896 960 --timeout 60 --json "$OUT/largest.jsonl"
    ;;
*) echo "unknown part $1"; exit 2 ;;
esac
