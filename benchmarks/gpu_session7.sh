#!/usr/bin/env bash
# The GPU measurements of session 7 (2026-12-14): session 6's parts, with Re = 1000 now run with the body-masked
# filter; in parts that each fit one call of the lent machine (10 min).
#   bash benchmarks/gpu_session7.sh after|spherefine|swim88|re1000|re1000nofilter|mix|short|cyl|box30fine|sphere300|thin
# Run from the repo root on the device after the Warp wheel is in /tmp/warp-site; extra wheels in .whl/extra.
# Every run is bounded by --max-wall (the summary is still written) or a timeout well inside the call's limit.
set -uo pipefail
# shellcheck source=benchmarks/device_env.sh
source benchmarks/device_env.sh
re1000_peskin() {  # issue 3: Re = 1000 (h = 0.052 d) with Peskin's delta and the 4th-order filter of mass and
    # momentum every 100 steps masked by the level set (effects.filter_body_band = 2: it spares the forcing's band)
    fpb 300 --scene cylinder --set numerics.ib_kernel=peskin4 --set fluid.reynolds=1000 \
        --set "domain.cells=[576,288]" --set time.dt=none --set effects.filter_every=100 \
        --set effects.filter_body_band=2.0 --set effects.filter_order=4 --t-end 150 --average-from 100 --max-wall "${RE1000_WALL:-280}"
}
re1000_coarse() {  # issue 3: the same at h = 0.078 d (the scene's lattice), for the resolution trend (about 50 s)
    fpb 140 --scene cylinder --set numerics.ib_kernel=peskin4 --set fluid.reynolds=1000 --set time.dt=none \
        --set effects.filter_every=100 --set effects.filter_body_band=2.0 --set effects.filter_order=4 --t-end 150 \
        --average-from 100 --max-wall 125
}
box30_peskin() {  # issue 3: Re = 100 with Peskin's delta in the best St setup so far (30 d box, Mach 0.025: St
    # 0.1683 with M4')
    fpb 150 --scene cylinder --set numerics.ib_kernel=peskin4 --set "domain.length=[30.0,30.0]" \
        --set "domain.cells=[384,384]" --set "bodies.0.center=[8.0,15.0]" --set fluid.mach=0.025 \
        --set time.dt=5.0e-4 --t-end 100 --average-from 60 --max-wall 135
}
box30_peskin_fine() {  # issue 3: the in-band setup (Peskin's delta, 30 d box, Mach 0.025) at h = 0.0625 d (1.25 x
    # finer, dt in proportion), for the resolution trend; about 200 s on an H100. BOX30_WALL: the stepping budget in s;
    # BOX30_TEND: the end time (averaging from t = 60)
    fpb 290 --scene cylinder --set numerics.ib_kernel=peskin4 --set "domain.length=[30.0,30.0]" \
        --set "domain.cells=[480,480]" --set "bodies.0.center=[8.0,15.0]" --set fluid.mach=0.025 \
        --set time.dt=4.0e-4 --t-end "${BOX30_TEND:-100}" --average-from 60 --max-wall "${BOX30_WALL:-260}"
}
swim64() {  # issue 4: the 3D swimmer at h = 1/64 with ib_normalise, 7 cycles (5,520 steps took 119 s)
    timeout 200 python3 examples/swimmer.py --device cuda:0 --json "$OUT/fsi.jsonl" --scene swimmer-3d \
        --set "domain.cells=[192,128,128]" --t-end 7 --cycles 2 --max-wall 185 2>&1 | tail -2
}
filter_cost() {  # the remeshing filter's cost, plain and masked, on the cylinder lattice (a few seconds)
    timeout 120 python3 benchmarks/filter_cost.py --device cuda:0 --cells 576 288 --every 100 2>&1 | grep -v "^Module"
}
richardson_offwall() {  # issue 3: the steady Re = 40 cylinder at h = 0.078, 0.052, 0.035 d (ratio 1.5), the wall
    # vorticity at the wall and at d/4 and d/2 off it (flow_past_body records both; about 80 s of stepping on an H200)
    for nx in 384 576 864; do
        fpb 150 --scene cylinder --set fluid.reynolds=40 --set boundaries.perturbation=0.0 \
            --set "domain.cells=[$nx,$((nx / 2))]" --set time.dt=none --t-end 40 --average-from 30
    done
}
swim2d16() {  # issue 4: the 2D swimmer over 16 cycles (terminal speed; about 45 s)
    timeout 150 python3 examples/swimmer.py --device cuda:0 --json "$OUT/fsi.jsonl" --scene swimmer-2d \
        --t-end 16 --cycles 2 --max-wall 120 2>&1 | tail -2
}
case "${1:-}" in
after)  # what follows sphere300 on a warm machine: the off-wall Richardson study, swim64, the 16-cycle 2D swimmer
    richardson_offwall
    swim64
    swim2d16
    ;;
swim88)  # issue 4: the 3D swimmer at h = 1/88 with the scene's ib_normalise, 7 cycles (2,300 steps took 110 s)
    # SWIM_WALL: the stepping budget in s (7 cycles are about 380 s on an H100); the summary is written either way
    timeout 585 python3 examples/swimmer.py --device cuda:0 --json "$OUT/fsi.jsonl" --scene swimmer-3d \
        --set "domain.cells=[264,176,176]" --t-end 7 --cycles 2 --max-wall "${SWIM_WALL:-540}" 2>&1 | tail -2
    ;;
mix)  # issue 3's two cylinder runs, then issue 4: the h = 1/64 swimmer with ib_normalise (0.286 was without)
    re1000_peskin
    box30_peskin
    swim64
    ;;
short)  # for a short budget: Re = 100 with Peskin's delta in the 30 d box, the h = 1/64 swimmer with ib_normalise
    box30_peskin
    swim64
    ;;
re1000)  # the filter's cost and Re = 1000 with the masked filter at both resolutions (about 3 min)
    filter_cost
    re1000_peskin
    re1000_coarse
    ;;
re1000nofilter)  # issue 3: Re = 1000 at h = 0.052 d with Peskin's delta and no filter: does it need one there? (~90 s)
    fpb 150 --scene cylinder --set numerics.ib_kernel=peskin4 --set fluid.reynolds=1000 \
        --set "domain.cells=[576,288]" --set time.dt=none --t-end 150 --average-from 100 --max-wall "${RE1000_WALL:-90}"
    ;;
box30fine)  # issue 3: the in-band cylinder setup 1.25 x finer (about 4 min)
    box30_peskin_fine
    ;;
cyl)  # issue 3's two cylinder runs only, for a short budget
    re1000_peskin
    box30_peskin
    ;;
sphere300)  # issue 3, Table 2: the periodic oblique wake of the sphere at Re = 300, St and CL over t = 55-95
    # SPHERE_WALL: the stepping budget in s (the strouhal() FFT needs about 3.3 periods, 25 time units, of window);
    # SPHERE_TEND, SPHERE_AVG: the end and the start of the averaging (17 ms per step of 3e-3 on an H100)
    fpb 595 --scene sphere --set fluid.reynolds=300 --set boundaries.perturbation=0.05 \
        --set boundaries.perturbation_until=10.0 --t-end "${SPHERE_TEND:-95}" --average-from "${SPHERE_AVG:-55}" \
        --max-wall "${SPHERE_WALL:-550}"
    ;;
spherefine)  # the sphere at Re = 300 at h = d/16 (240 x 160 x 160, 6.4M particles with the image layers) to t = 60, in legs of one call
    # each on the same warm machine (the checkpoint stays in /tmp between calls; about 1,060 s in all on an H100):
    # call it until the summary says t = 60 (the legs are lost if the machine is given back between calls).
    # SPHERE_WALL: the stepping budget of a leg in s; SPHERE_TEND is read by the first leg only
    ck=/tmp/sphere-fine/leg.h5; mkdir -p /tmp/sphere-fine
    if [ -f "$ck" ]; then
        fpb 595 --restart "$ck" --average-from "${SPHERE_AVG:-20}" --max-wall "${SPHERE_WALL:-530}" --checkpoint "$ck"
    else
        fpb 595 --scene sphere --set fluid.reynolds=300 --set "domain.cells=[240,160,160]" \
            --set boundaries.perturbation=0.05 --set boundaries.perturbation_until=10.0 --t-end "${SPHERE_TEND:-60}" \
            --average-from "${SPHERE_AVG:-20}" --max-wall "${SPHERE_WALL:-530}" --checkpoint "$ck"
    fi
    ;;
thin)  # the hard case thin-swimmer-3d (GPU only)
    timeout 200 python3 benchmarks/stability_gpu.py --device cuda:0 --out "$OUT/stability-gpu.jsonl" \
        --cases thin-swimmer-3d 2>&1 | grep "^|\|^warp\|rror"
    ;;
*) echo "unknown part $1"; exit 2 ;;
esac
date -u
