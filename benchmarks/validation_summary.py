"""The derived numbers of docs/validation.md, recomputed from the raw runs in docs/data/, and its convergence plots.

    python benchmarks/validation_summary.py                       # the tables' values and errors
    python benchmarks/validation_summary.py --plots docs/images   # also convergence.png and convergence-series.png

Every value is read from a summary line of examples/flow_past_body.py, examples/swimmer.py or
examples/falling_sphere.py (``--json``) or a row of ``warp-rsph study accuracy-cost``; St is recomputed from the
stored lift history with ``warp_rsph.diagnostics.strouhal`` over the run's averaging window, orders with
``richardson_order``. Errors are relative to the named reference (``REFERENCES``).
"""

import argparse
import json
from pathlib import Path

import numpy as np

from warp_rsph.diagnostics import richardson_extrapolate, richardson_order, strouhal, surface_drag

DATA = Path(__file__).resolve().parent.parent / "docs" / "data"

# (value, who): unbounded-flow references
REFERENCES = {
    "cd_re10": (2.846, "Dennis & Chang 1970"), "cd_re20": (2.045, "Dennis & Chang 1970"),
    "cd_re40": (1.522, "Dennis & Chang 1970"), "cd_re100": (1.33, "Park 1998"), "st_re100": (0.164, "Williamson"),
    "cd_re200": (1.34, "Henderson 1995"), "st_re200": (0.20, "Williamson 1996"),
    "cd_re1000": (1.5, "2D computations of the paper's Fig. 6, about"),
    "sphere_cd_re100": (1.087, "Johnson & Patel 1999"), "sphere_cd_re300": (0.66, "Johnson & Patel 1999"),
    "sphere_cl_re300": (0.069, "Johnson & Patel 1999"), "sphere_st_re300": (0.137, "Johnson & Patel 1999"),
    "falling_u": (1.00, "the reference the paper compares with"), "swimmer2d_u": (0.54, "the paper, after 7 cycles"),
    "swimmer3d_u": (0.402, "Kern & Koumoutsakos 2006"),
}  # fmt: skip

CYLINDER_RE100 = [  # (label, file): the Re = 100 runs, coarse to fine within each setup
    ("15 d box, M4', Mach 0.05", "cylinder-re100-h0.078-h200-2026-12-13.jsonl"),
    ("15 d box, M4', Mach 0.05", "cylinder-re100-h0.052-h200-2026-12-13.jsonl"),
    ("30 d box, M4', Mach 0.05", "cylinder-re100-box30-h0.078-h100-2026-12-14.jsonl"),
    ("30 d box, M4', Mach 0.025", "cylinder-re100-box30-mach0.025-h0.078-h100-2026-12-14.jsonl"),
    ("30 d box, Peskin, Mach 0.025", "cylinder-re100-box30-peskin-h0.078-h100-2026-12-14.jsonl"),
    ("30 d box, Peskin, Mach 0.025", "cylinder-re100-box30-peskin-h0.0625-h200-2026-12-14.jsonl"),
]


def runs(name: str) -> list[dict]:
    return [json.loads(line) for line in (DATA / name).read_text().splitlines() if line.strip()]


def err(value: float, key: str) -> str:
    ref, _ = REFERENCES[key]
    return f"{100.0 * (value / ref - 1.0):+.1f}%"


def card(r: dict) -> str:
    return r["device"].split("(")[-1].rstrip(")").replace("NVIDIA ", "").replace(" 80GB HBM3", "")


def st_of(r: dict) -> float:
    """St over the run's averaging window (t >= 100 for runs to t = 150, t >= 60 for runs to t = 100)."""
    h = r["history"]
    t, cl = np.asarray(h["time"]), np.asarray(h["cl"])
    sel = t >= (100.0 if r["t_end"] >= 149.0 else 60.0)
    return strouhal(t[sel], cl[sel], 1.0, 1.0)


def cylinder_tables(say) -> dict:
    say("## cylinder, steady (Re 10, 20, 40; 15 d box, h = 0.078 d, t = 40-50)")
    for r in runs("cylinder-re10-20-40-h0.078-h200-2026-12-13.jsonl"):
        re = int(r["reynolds"])
        say(f"Re {re}: Cd {r['cd_mean']:.3f} ({err(r['cd_mean'], f'cd_re{re}')}), {r['particles']:,} particles, "
            f"{r['wall_s']:.1f} s, {card(r)}")
    rich = runs("cylinder-re40-richardson-h200-2026-12-13.jsonl")
    off = runs("cylinder-re40-richardson-offwall-h100-2026-12-14.jsonl")
    say("## cylinder Re 40 at h = 0.078, 0.052, 0.035 d (ratio 1.5)")
    for r, o in zip(rich, off, strict=True):
        say(f"h {r['h_over_d']:.4f}: Cd {r['cd_mean']:.4f} ({err(r['cd_mean'], 'cd_re40')}), wall vorticity "
            f"{r['wall_vorticity_rms']:.3f}, at d/4 {o['vorticity_rms_off_wall']['0.25d']:.4f}, at d/2 "
            f"{o['vorticity_rms_off_wall']['0.5d']:.4f}; {r['particles']:,} particles, {r['steps']:,} steps, "
            f"{r['wall_s']:.1f} s {card(r)}, {o['wall_s']:.1f} s {card(o)}")
    orders = {"wall": [r["wall_vorticity_rms"] for r in rich],
              "0.25d": [o["vorticity_rms_off_wall"]["0.25d"] for o in off],
              "0.5d": [o["vorticity_rms_off_wall"]["0.5d"] for o in off], "cd": [r["cd_mean"] for r in rich]}
    for k, v in orders.items():
        p = richardson_order(*v, 1.5)
        ext = f", extrapolated {richardson_extrapolate(v[1], v[2], 1.5, p):.4f}" if np.isfinite(p) else ""
        say(f"Richardson order of {k}: {p:.2f}{ext}; finest two differ by {abs(v[2] / v[1] - 1) * 100:.2f}%")
    say("## cylinder Re 100 (t = 100-150 in the 15 d box, 60-100 in the 30 d box)")
    rows = []
    for label, f in CYLINDER_RE100:
        r = runs(f)[0]
        st = st_of(r)
        rows.append((label, r["h_over_d"], r["cd_mean"], st))
        say(f"{label}, h {r['h_over_d']:.4f}: Cd {r['cd_mean']:.3f} ({err(r['cd_mean'], 'cd_re100')}), St {st:.4f} "
            f"({err(st, 'st_re100')}), C_L amplitude {r['cl_amplitude']:.3f}; {r['particles']:,} particles, "
            f"{r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}")
    r = runs("cylinder-re200-h0.078-h200-2026-12-13.jsonl")[0]
    say(f"Re 200: Cd {r['cd_mean']:.3f} ({err(r['cd_mean'], 'cd_re200')}), St {st_of(r):.4f} "
        f"({err(st_of(r), 'st_re200')}), C_L amplitude {r['cl_amplitude']:.3f}, {r['wall_s']:.1f} s, {card(r)}")
    for r in runs("cylinder-re1000-peskin-masked-filter-h100-2026-12-14.jsonl"):
        say(f"Re 1000, Peskin, masked filter, h {r['h_over_d']:.4f}: Cd {r['cd_mean']:.3f} "
            f"({err(r['cd_mean'], 'cd_re1000')}), St {st_of(r):.4f}, {r['particles']:,} particles, "
            f"{r['wall_s']:.1f} s, {card(r)}")
    return {"re100": rows, "re40": orders, "re40_h": [r["h_over_d"] for r in rich]}


def observed_order(values: list[float], spacings: list[float]) -> tuple[float, float, float]:
    """(order p, extrapolated value, its uncertainty) of a quantity at three spacings, coarse to fine, of any
    ratios: p solves (q1 - q2) / (q2 - q3) = (h1^p - h2^p) / (h2^p - h3^p) (bisection on 0.05-8); the estimate is
    q3 + (q3 - q2) h3^p / (h2^p - h3^p); the uncertainty is Roache's grid convergence index of the finest pair,
    1.25 |q3 - q2| / ((h2 / h3)^p - 1). NaNs when the differences change sign or do not shrink (no asymptotic
    range)."""
    (q1, q2, q3), (h1, h2, h3) = values, spacings
    d1, d2 = q1 - q2, q2 - q3
    nan = (float("nan"),) * 3
    if d2 == 0.0 or d1 * d2 <= 0.0:
        return nan

    def gap(p: float) -> float:
        return (h1**p - h2**p) / (h2**p - h3**p) - d1 / d2

    lo, hi = 0.05, 8.0
    if gap(lo) * gap(hi) > 0.0:
        return nan
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(lo) * gap(mid) > 0.0 else (lo, mid)
    order = 0.5 * (lo + hi)
    ratio = (h2 / h3) ** order
    return order, q3 + (q3 - q2) / (ratio - 1.0), 1.25 * abs(q3 - q2) / (ratio - 1.0)


DOMAIN = "cylinder-domain-re20-re100-h0.078-h200-2026-12-23.jsonl"
CONVERGENCE = "cylinder-re20-re100-inlet16-convergence-h200-2026-12-23.jsonl"


def st_from(r: dict, since: float) -> float:
    h = r["history"]
    t, cl = np.asarray(h["time"]), np.asarray(h["cl"])
    return strouhal(t[t >= since], cl[t >= since], 1.0, 1.0)


def cylinder_domain_and_convergence(say) -> dict:
    """The domain study (h = 0.078 d) and the three-resolution series in the 30 d box with a 16 d inlet."""
    say("## cylinder domain study, h = 0.078 d (Re 20: t = 40-50; Re 100: t = 60-100)")
    dom = {r["case"]: r for r in runs(DOMAIN)}
    for name, r in dom.items():
        st = f", St {st_from(r, 60.0):.4f}, C_L amplitude {r['cl_amplitude']:.4f}" if r["reynolds"] > 50 else ""
        say(f"{name}: Cd {r['cd_mean']:.4f}{st}; {r['particles']:,} particles, {r['steps']:,} steps, "
            f"{r['wall_s']:.1f} s, {card(r)}")
    for re in (20, 100):
        base = dom[f"cylinder-re{re}-box30-inlet8-h0.078"]
        for other in (f"cylinder-re{re}-box15-inlet8-h0.078", f"cylinder-re{re}-box60-inlet8-h0.078",
                      f"cylinder-re{re}-box30-inlet16-h0.078"):  # fmt: skip
            r = dom[other]
            say(f"Re {re}, {other.split('-')[2]} {other.split('-')[3]} against box30 inlet8: Cd "
                f"{100 * (r['cd_mean'] / base['cd_mean'] - 1):+.2f}%"
                + (f", St {100 * (st_from(r, 60.0) / st_from(base, 60.0) - 1):+.2f}%, C_L amplitude "
                   f"{100 * (r['cl_amplitude'] / base['cl_amplitude'] - 1):+.2f}%" if re == 100 else ""))
    say("## cylinder, 30 d box, inlet 16 d, h = 0.078 / 0.052 / 0.039 d (Re 20: t = 30-40; Re 100: t = 50-80)")
    conv = {r["case"]: r for r in runs(CONVERGENCE)}
    series = {}
    for re in (20, 100):
        for coupling in ("direct-forcing", "ghost"):
            rs = [conv[f"cylinder-re{re}-{coupling}-box30-inlet16-h{h}"] for h in ("0.078", "0.052", "0.039")]
            hs = [r["h_over_d"] for r in rs]
            quantities = {"Cd": [r["cd_mean"] for r in rs]}
            if re == 100:
                quantities["St"] = [st_from(r, 50.0) for r in rs]
                quantities["C_L amplitude"] = [r["cl_amplitude"] for r in rs]
            for r in rs:
                say(f"Re {re} {coupling} h {r['h_over_d']:.4f}: Cd {r['cd_mean']:.4f}"
                    + (f", St {st_from(r, 50.0):.4f}, C_L amplitude {r['cl_amplitude']:.4f}" if re == 100 else "")
                    + f"; {r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}")
            for q, v in quantities.items():
                say(f"  {q}: {series_text(v, hs)}")
                series[(re, coupling, q)] = (hs, v)
    return series

GHOST_CV = "cylinder-ghost-cv-re20-re100-inlet16-convergence-h200-2026-12-23.jsonl"
# the same series with Lambda_{4,2} remeshing, ghost_remesh and the cubic fit (docs/method.md, "Which configuration")
GHOST_LAMBDA42_CV = "cylinder-re20-re100-ghost-lambda42-cv-box30-inlet16-h100-2026-12-25.jsonl"
INLET32 = "cylinder-domain-inlet32-re20-re100-h0.078-h200-2026-12-23.jsonl"
RE40_INLET16 = "cylinder-re40-inlet16-convergence-h200-2026-12-23.jsonl"
SPHERE_RE100 = "sphere-re100-h8-h12-h16-h200-2026-12-23.jsonl"
SWIMMER2D_SERIES = "swimmer2d-h64-h128-h192-8cycles-h200-2026-12-23.jsonl"


def window_means(r: dict, windows: tuple) -> list[tuple[float, float, float]]:
    """(mean Cd, largest C_L, St) of a run's history over each (t0, t1) window: whether a run was stationary."""
    h = r["history"]
    t, cd, cl = (np.asarray(h[k]) for k in ("time", "cd", "cl"))
    out = []
    for t0, t1 in windows:
        s = (t >= t0) & (t < t1)
        out.append((float(cd[s].mean()), float(cl[s].max()), strouhal(t[s], cl[s], 1.0, 1.0)))
    return out


def series_text(values: list[float], spacings: list[float]) -> str:
    """The observed order, estimate and grid index of three values (or why there is none), and the finest two's gap."""
    p, ext, gci = observed_order(values, spacings)
    rich = "no asymptotic range" if not np.isfinite(p) else f"order {p:.2f}, extrapolated {ext:.4f} +- {gci:.4f}"
    return f"{rich}; the two finest differ by {100 * abs(values[2] / values[1] - 1):.2f}%"


def say_series(say, label: str, values: list[float], spacings: list[float]) -> None:
    say(f"  {label}: {', '.join(f'{x:.4f}' for x in values)}; {series_text(values, spacings)}")


def inlet_and_body_series(say) -> None:
    """The 32 d inlet, the control-volume ghost force, Re 40 in the 30 d box, the sphere and the 2D swimmer series."""
    say("## cylinder, inlet 32 d against 16 d (30 d box, h = 0.078 d)")
    dom = {r["case"]: r for r in runs(DOMAIN)}
    far = {r["case"]: r for r in runs(INLET32)}
    r20, r20_16 = far["cylinder-re20-box30-inlet32-h0.078"], dom["cylinder-re20-box30-inlet16-h0.078"]
    (a, _, _), (b, _, _) = window_means(r20, ((30.0, 40.0), (40.0, 50.0)))
    say(f"Re 20: Cd {r20['cd_mean']:.4f} (t = 40-50; t = 30-40: {a:.4f}, 40-50: {b:.4f}), against 16 d "
        f"{100 * (r20['cd_mean'] / r20_16['cd_mean'] - 1):+.2f}%; {r20['particles']:,} particles, {card(r20)}")
    r100, r100_16 = far["cylinder-re100-box30-inlet32-h0.078"], dom["cylinder-re100-box30-inlet16-h0.078"]
    windows = ((40.0, 60.0), (60.0, 80.0), (80.0, 100.0))
    for name, r in (("32 d", r100), ("16 d", r100_16)):
        w = window_means(r, windows)
        say(f"Re 100, inlet {name}: " + "; ".join(f"t = {t0:.0f}-{t1:.0f}: Cd {cd:.4f}, C_L max {cl:.4f}, St {st:.4f}"
                                                  for (t0, t1), (cd, cl, st) in zip(windows, w, strict=True)))
    (cd32, cl32, st32), (cd16, cl16, st16) = window_means(r100, windows)[2], window_means(r100_16, windows)[2]
    say(f"Re 100, t = 80-100, 32 d against 16 d: Cd {100 * (cd32 / cd16 - 1):+.2f}%, C_L max "
        f"{100 * (cl32 / cl16 - 1):+.2f}%, St {100 * (st32 / st16 - 1):+.2f}%")
    say("## cylinder, ghost coupling with the control-volume force (30 d box, 16 d inlet)")
    cv = {r["case"]: r for r in runs(GHOST_CV)}
    cv.update({r["case"]: r for r in runs(GHOST_LAMBDA42_CV)})
    for variant in ("ghost-cv", "ghost-lambda42-cv"):
        if variant != "ghost-cv":
            say(f"## the same with Lambda_{{4,2}} remeshing, ghost_remesh and the cubic fit ({variant})")
        for re in (20, 100):
            rs = [cv[f"cylinder-re{re}-{variant}-box30-inlet16-h{h}"] for h in ("0.078", "0.052", "0.039")]
            hs = [r["h_over_d"] for r in rs]
            for r in rs:
                legs = f"{r['legs']} leg(s)" if "legs" in r else f"{r['runs_sharing_card']} runs sharing the card"
                say(f"Re {re} h {r['h_over_d']:.4f}: {r['particles']:,} particles, {r['steps']:,} steps, "
                    f"{r['wall_s']:.1f} s, {legs}, {card(r)}")
            say_series(say, f"Re {re} Cd", [r["cd_mean"] for r in rs], hs)
            if re == 100:
                say_series(say, "Re 100 St", [st_from(r, 50.0) for r in rs], hs)
                say_series(say, "Re 100 C_L amplitude", [r["cl_amplitude"] for r in rs], hs)
    say("## cylinder Re 40, direct forcing, 30 d box, 16 d inlet (t = 30-40)")
    rs = runs(RE40_INLET16)
    hs = [r["h_over_d"] for r in rs]
    for r in rs:
        say(f"h {r['h_over_d']:.4f}: Cd {r['cd_mean']:.4f} ({err(r['cd_mean'], 'cd_re40')}); {r['particles']:,} "
            f"particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}")
    say_series(say, "Cd", [r["cd_mean"] for r in rs], hs)
    say_series(say, "RMS wall vorticity", [r["wall_vorticity_rms"] for r in rs], hs)
    for k in ("0.25d", "0.5d"):
        say_series(say, f"RMS vorticity {k} off the wall", [r["vorticity_rms_off_wall"][k] for r in rs], hs)
    say("## sphere Re 100, h = d/8, d/12, d/16 (t = 14-20)")
    rs = runs(SPHERE_RE100)
    for r in rs:
        say(f"h d/{1 / r['h_over_d']:.0f}: Cd {r['cd_mean']:.4f} ({err(r['cd_mean'], 'sphere_cd_re100')}); "
            f"{r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}")
    say_series(say, "Cd", [r["cd_mean"] for r in rs], [r["h_over_d"] for r in rs])
    say("## 2D swimmer, h = 1/64, 1/128, 1/192, forward speed over cycles 7-8")
    rs = runs(SWIMMER2D_SERIES)
    for r in rs:
        say(f"h 1/{1 / r['h']:.0f}: U {r['forward_velocity']:.4f} ({err(r['forward_velocity'], 'swimmer2d_u')}), "
            f"{r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}")
    say_series(say, "U", [r["forward_velocity"] for r in rs], [r["h"] for r in rs])
    r = runs("falling-sphere-h8-h200-2026-12-23.jsonl")[0]
    u = abs(r["velocity_end"])
    say(f"## falling sphere h 1/8, repeated: U(10) {u:.4f} ({err(u, 'falling_u')}), {r['wall_s']:.1f} s, {card(r)}")


SPHERE_DOMAIN = "sphere-re100-domain-inlet8-box15-h8-h100-2026-12-23.jsonl"
INLET32_T150 = "cylinder-re100-box30-inlet32-t150-h0.078-h100-2026-12-23.jsonl"
FALLING_T20 = "falling-sphere-h16-t20-h100-2026-12-23.jsonl"
SWIMMER3D_H88 = ("swimmer3d-h88-7cycles-h200-2026-12-14.jsonl", "swimmer3d-h88-h100-2026-12-23.jsonl")
ACCURACY_COST_BOX30 = "cylinder-box30-accuracy-cost-h100-2026-12-23.jsonl"


def per_cycle_speed(r: dict, period: float = 1.0) -> list[float]:
    """The swimmer's mean forward speed (-u_x) over the stored records of each period [k T, (k + 1) T)."""
    t = np.asarray(r["history"]["time"])
    u = -np.asarray(r["history"]["velocity"])[:, 0]
    return [float(u[(t >= k * period) & (t < (k + 1) * period)].mean()) for k in range(int(round(t[-1] / period)))]


def domain_and_long_runs(say) -> None:
    """The sphere's inlet and box at d/8, the cylinder's 32 d inlet to t = 150, the falling sphere to t = 20 and the
    3D swimmer at h = L/88 repeated (NVIDIA H100, 2026-12-23, runs sharing the card)."""
    say("## sphere Re 100, h = d/8: inlet 8 d (19 x 10 x 10) and box 15 d (15 x 15 x 15) against the scene's domain "
        "(15 x 10 x 10, inlet 4 d), t = 14-20")
    base = runs(SPHERE_RE100)[0]
    fine = runs(SPHERE_RE100)[2]
    dom = {r["case"]: r for r in runs(SPHERE_DOMAIN)}
    effect = {}
    for name, r in {"scene's domain": base, **dom}.items():
        effect[name] = r["cd_mean"] / base["cd_mean"] - 1.0
        (a, _, _), (b, _, _) = window_means(r, ((14.0, 17.0), (17.0, 20.001)))
        say(f"{name}: Cd {r['cd_mean']:.4f} ({100 * effect[name]:+.2f}% against the scene's domain; t = 14-17: "
            f"{a:.4f}, 17-20: {b:.4f}); {r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, "
            f"{card(r)}" + (f", {r['jobs']} runs sharing the card" if "jobs" in r else ""))
    inlet = 1.0 + effect["sphere-re100-inlet8-h8"]
    both = inlet * (1.0 + effect["sphere-re100-box15-h8"])
    say(f"estimate (the d/8 relative effect taken as independent of h): d/16 {fine['cd_mean']:.4f} with the 8 d "
        f"inlet {fine['cd_mean'] * inlet:.4f} ({err(fine['cd_mean'] * inlet, 'sphere_cd_re100')}); with the 15 d box "
        f"too {fine['cd_mean'] * both:.4f} ({err(fine['cd_mean'] * both, 'sphere_cd_re100')})")

    say("## cylinder Re 100, 30 d box, inlet 32 d, h = 0.078 d, to t = 150")
    r = runs(INLET32_T150)[0]
    old = {x["case"]: x for x in runs(INLET32)}["cylinder-re100-box30-inlet32-h0.078"]
    r16 = {x["case"]: x for x in runs(DOMAIN)}["cylinder-re100-box30-inlet16-h0.078"]
    say(f"summary (t = 100-150): Cd {r['cd_mean']:.4f}, St {st_from(r, 100.0):.4f}, C_L amplitude "
        f"{r['cl_amplitude']:.4f}; {r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, "
        f"{card(r)}, {r['jobs']} runs sharing the card")
    windows = ((40.0, 60.0), (60.0, 80.0), (80.0, 100.0), (90.0, 120.0), (120.0, 150.001))
    say("windows: " + "; ".join(f"t = {t0:.0f}-{t1:.0f}: Cd {cd:.4f}, C_L max {cl:.4f}, St {st:.4f}"
                                for (t0, t1), (cd, cl, st) in zip(windows, window_means(r, windows), strict=True)))
    n = len(old["history"]["time"])
    dcd = np.abs(np.subtract(r["history"]["cd"][:n], old["history"]["cd"])).max()
    dcl = np.abs(np.subtract(r["history"]["cl"][:n], old["history"]["cl"])).max()
    say(f"against the run to t = 100 ({card(old)}) over its {n} records: largest |dCd| {dcd:.1e}, |dC_L| {dcl:.1e}")
    st32, st16 = st_from(r, 100.0), st_from(r16, 60.0)
    shift = {"Cd": r["cd_mean"] / r16["cd_mean"], "St": st32 / st16, "C_L": r["cl_amplitude"] / r16["cl_amplitude"]}
    say(f"inlet 16 d -> 32 d (16 d: t = 60-100, Cd {r16['cd_mean']:.4f}, St {st16:.4f}, C_L amplitude "
        f"{r16['cl_amplitude']:.4f}): " + ", ".join(f"{k} {100 * (v - 1):+.2f}%" for k, v in shift.items()))
    conv = {x["case"]: x for x in runs(CONVERGENCE)}["cylinder-re100-direct-forcing-box30-inlet16-h0.039"]
    est = {"Cd": conv["cd_mean"] * shift["Cd"], "St": st_from(conv, 50.0) * shift["St"],
           "C_L": conv["cl_amplitude"] * shift["C_L"]}
    say(f"estimate (the h = 0.078 d shift taken as independent of h) of h = 0.039 d with a 32 d inlet: Cd "
        f"{est['Cd']:.4f} ({err(est['Cd'], 'cd_re100')}), St {est['St']:.4f} ({err(est['St'], 'st_re100')}), "
        f"C_L amplitude {est['C_L']:.4f}")

    say("## falling sphere h 1/16 to t = 20")
    r = runs(FALLING_T20)[0]
    t, u = np.asarray(r["history"]["time"]), np.abs(np.asarray(r["history"]["velocity"]))
    at = {k: abs(v) for k, v in r["velocity_at"].items()}
    u20 = abs(r["velocity_end"])
    say(f"U(2, 4, 6, 8, 10) {', '.join(f'{v:.3f}' for v in at.values())}; U(20) {u20:.4f} ({err(u20, 'falling_u')}; "
        f"{100 * (0.97 - u20):.1f} points short of the 3% band); {r['particles']:,} particles, {r['steps']:,} steps, "
        f"{r['wall_s']:.1f} s, {card(r)}, {r['jobs']} runs sharing the card")

    def u_at(x: float) -> float:
        return float(u[np.argmin(np.abs(t - x))])

    say("rise: " + ", ".join(f"t = {a}-{b}: {u_at(b) - u_at(a):+.4f}" for a, b in ((10, 15), (15, 20), (18, 20))))
    last = t >= 15.0 - 1e-9
    late = t >= 10.0 - 1e-9
    say(f"largest fall between consecutive records after t = 10: {-np.diff(u[late]).min():.1e}")
    say(f"least-squares slope over t = 15-20: {np.polyfit(t[last], u[last], 1)[0]:.2e} per time unit; fallen "
        f"{np.trapezoid(u, t):.1f} d by t = 20 (box 20 d long); mass drift {r['mass_drift']:.1e}, lateral speed "
        f"{r['max_lateral_velocity'] / u20 * 100:.2f}% of U(20)")
    old = [x for x in runs("falling-sphere-h8-h16-h200-2026-12-13.jsonl") if x["h"] == r["h"]][0]
    n = len(old["history"]["time"])
    du = np.abs(u[:n] - np.abs(old["history"]["velocity"])).max()
    say(f"against the run to t = 10 ({card(old)}): largest |dU| {du:.1e} over its {n} records")
    # the drag at t = 20 from the sphere's equation of motion: weight less buoyancy less (m + added mass) dU/dt
    d, rho_s, g, nu = 1.0, 1.041, 20.0, 0.01  # the falling-sphere scene
    vol, area = np.pi * d**3 / 6.0, np.pi * d**2 / 4.0
    slope = np.polyfit(t[last], u[last], 1)[0]
    drag = (rho_s - 1.0) * vol * g - (rho_s + 0.5) * vol * slope
    cd_eff = drag / (0.5 * u20**2 * area)
    re20 = u20 * d / nu
    cd_sn = 24.0 / re20 * (1.0 + 0.15 * re20**0.687)
    fixed = [x for x in runs(SPHERE_RE100) if x["h_over_d"] == r["h"]][0]
    cd_sn100 = 24.0 / 100.0 * (1.0 + 0.15 * 100.0**0.687)
    say(f"drag at t = 20 from the force balance (net weight {(rho_s - 1.0) * vol * g:.4f}, less (m + added mass) "
        f"dU/dt {(rho_s + 0.5) * vol * slope:.1e}): {drag:.4f}, Cd {cd_eff:.4f} at Re {re20:.1f}; Schiller & Naumann "
        f"there {cd_sn:.4f}: {100 * (cd_eff / cd_sn - 1):+.1f}%; the fixed sphere at the same d/h = {1 / r['h']:.0f}, "
        f"Re 100: {fixed['cd_mean']:.4f}, {100 * (fixed['cd_mean'] / cd_sn100 - 1):+.1f}% against Schiller & "
        f"Naumann's {cd_sn100:.4f}")

    say("## 3D swimmer h = L/88, t = 5-7 (cycles 6-7)")
    rs = [runs(f)[0] for f in SWIMMER3D_H88]
    for r in rs:
        say(f"{card(r)}: U {r['forward_velocity']:.4f} ({err(r['forward_velocity'], 'swimmer3d_u')}), A "
            f"{r['tail_beat_amplitude']:.4f}, mass drift {r['mass_drift']:.2e}, non-finite {r['nonfinite']}, "
            f"{r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s"
            + (f", {r['jobs']} runs sharing the card" if "jobs" in r else "")
            + "; per cycle " + ", ".join(f"{v:.3f}" for v in per_cycle_speed(r)))
    say(f"U: the repeat against the first {100 * (rs[1]['forward_velocity'] / rs[0]['forward_velocity'] - 1):+.3f}%")


# the falling sphere to t = 20, one setup change per run at h = 1/8, and the ghost coupling at h = 1/16 (docs/data)
FALLING_VARIANTS = ("falling-sphere-h8-t20-variants-h200-2026-12-24.jsonl",
                    "falling-sphere-h16-t20-ghost-h200-2026-12-24.jsonl",
                    "falling-sphere-h8-h12-h16-t20-body-rate-depth0.5-h200-2026-12-24.jsonl",
                    "falling-sphere-h8-h12-h16-t20-volume-rate-depth0.5-h100-2026-12-24.jsonl",
                    "falling-sphere-h32-t20-h200-2026-12-24.jsonl",
                    "falling-sphere-h24-t20-h100-2026-12-25.jsonl")


def falling_variants(say) -> None:
    """Each variant's U(20), its drag from the equation of motion (as for h = 1/16 above), and that drag's Cd with
    the speed relative to the fluid ahead of the sphere (which rises in the periodic box)."""
    say("## falling sphere to t = 20: one change of the setup per run (h = 1/8), the ghost coupling at h = 1/16, "
        "the body rate and the interior depth 0.5 with the retraction 0.1 at h = 1/8, 1/12, 1/16")
    d, nu, g = 1.0, 0.01, 20.0
    vol, area = np.pi * d**3 / 6.0, np.pi * d**2 / 4.0
    for r in [r for name in FALLING_VARIANTS for r in runs(name)]:
        if r["case"].endswith("-towed"):  # a prescribed speed: the drag is measured, not the equation of motion's
            u, drag = abs(r["velocity_end"]), r["drag_last_quarter"]
            re = u * d / nu
            cd, cd_sn = drag / (0.5 * u**2 * area), 24.0 / re * (1.0 + 0.15 * re**0.687)
            say(f"{r['case']}: towed at U {u:.4f}; drag over t = 15-20 {drag:.4f}: Cd {cd:.4f} (Re {re:.1f}; "
                f"Schiller & Naumann {cd_sn:.4f}: {100 * (cd / cd_sn - 1):+.1f}%); fluid ahead "
                f"{-r['fluid_velocity_ahead']:+.4f}; {r['wall_s']:.1f} s, {card(r)}")
            continue
        t, u = np.asarray(r["history"]["time"]), np.abs(np.asarray(r["history"]["velocity"]))
        late = t >= 15.0 - 1e-9
        slope = np.polyfit(t[late], u[late], 1)[0]
        rho_s = 1.041
        drag = (rho_s - 1.0) * vol * g - (rho_s + 0.5) * vol * slope
        u20 = abs(r["velocity_end"])
        rel = r.get("relative_velocity_end", float("nan"))
        cd, cd_rel = drag / (0.5 * u20**2 * area), drag / (0.5 * rel**2 * area)
        re = rel * d / nu
        cd_sn = 24.0 / re * (1.0 + 0.15 * re**0.687)
        say(f"{r['case']}: U(20) {u20:.4f} ({err(u20, 'falling_u')}), slope t = 15-20 {slope:.1e}; fluid ahead "
            f"{-r.get('fluid_velocity_ahead', float('nan')):+.4f} (rising +), relative speed {rel:.4f}; "
            f"drag {drag:.4f}: "
            f"Cd {cd:.4f} with U, {cd_rel:.4f} with the relative speed (Re {re:.1f}; Schiller & Naumann {cd_sn:.4f}: "
            f"{100 * (cd_rel / cd_sn - 1):+.1f}%); drag at the end {r.get('drag_end', float('nan')):.4f}; "
            f"{r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}"
            + (f", {r['runs_sharing_card']} runs sharing the card" if r.get("runs_sharing_card", 1) > 1 else ""))


SPHERE_GHOST = "sphere-re100-ghost-h8-h12-h200-2026-12-24.jsonl"  # the fixed sphere with the ghost coupling
SPHERE_BOX6 = "sphere-re100-box6-h8-h200-2026-12-24.jsonl"  # the fixed sphere in the falling sphere's 6 d box


def sphere_ghost_and_box6(say) -> None:
    """The fixed sphere at Re 100 with the ghost coupling (surface-stress force) at h = d/8 and d/12, and with the
    direct forcing in a 6 d x 6 d cross-section (the falling sphere's) at d/8."""
    say("## sphere Re 100: the ghost coupling, and the 6 d box")
    for r in runs(SPHERE_GHOST) + runs(SPHERE_BOX6):
        cd = r["cd_mean"]
        say(f"{r['case']}: Cd {cd:.4f} ({err(cd, 'sphere_cd_re100')}), h = d/{1 / r['h_over_d']:.0f}, "
            f"{r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}"
            + (f", {r['runs_sharing_card']} runs sharing the card" if r.get("runs_sharing_card", 1) > 1 else ""))


DEPTH_INLET16 = ("cylinder-re20-depth1-retraction0.1-box30-inlet16-h200-2026-12-24.jsonl",
                 "cylinder-re100-depth1-retraction0.1-box30-inlet16-h200-2026-12-24.jsonl")
DEPTH_INLET32 = "cylinder-re20-re100-depth1-retraction0.1-box30-inlet32-h200-2026-12-24.jsonl"
SPHERE_DEPTH = "sphere-re100-interior-depth-h8-h12-h200-2026-12-24.jsonl"
SPHERE_RETRACTION_CV = "sphere-re100-retraction0.05-ghost-cv-h8-h12-h200-2026-12-24.jsonl"


def interior_depth_series(say) -> None:
    """The direct forcing with its interior forcing beyond 1 h and its points 0.1 h inside (numerics.ib_interior_depth
    = 1, numerics.ib_retraction = 0.1): the cylinder at Re 20 / 100 over three resolutions with the 16 d and the 32 d
    inlet, the sphere at Re 100; the sphere with the retraction alone and the ghost coupling's control volume."""
    say("## cylinder, direct forcing, interior forcing beyond 1 h, points 0.1 h inside (30 d box)")
    rows = [r for f in DEPTH_INLET16 for r in runs(f)] + runs(DEPTH_INLET32)
    by = {r["case"]: r for r in rows}
    for inlet in (16, 32):
        for re in (20, 100):
            stem = f"cylinder-re{re}-depth1-retraction0.1-box30-inlet{inlet}-h"
            names = [stem + h for h in ("0.078", "0.052", "0.039")]
            rs = [by[n] for n in names if n in by]
            for r in rs:
                extra = (f", St {st_from(r, 50.0):.4f}, C_L amplitude {r['cl_amplitude']:.4f}, Cd std {r['cd_std']:.4f}"
                         if re == 100 else f", Cd std {r['cd_std']:.5f}")
                say(f"Re {re} inlet {inlet} d h {r['h_over_d']:.4f}: Cd {r['cd_mean']:.4f} "
                    f"({err(r['cd_mean'], 'cd_re20') if re == 20 else 'band 1.31-1.35'}){extra}; {r['particles']:,} "
                    f"particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}, {r['runs_sharing_card']} runs "
                    "sharing the card")
            if len(rs) == 3:
                hs = [r["h_over_d"] for r in rs]
                say_series(say, f"Re {re} inlet {inlet} d Cd", [r["cd_mean"] for r in rs], hs)
                if re == 100:
                    say_series(say, f"Re {re} inlet {inlet} d St", [st_from(r, 50.0) for r in rs], hs)
                    say_series(say, f"Re {re} inlet {inlet} d C_L amplitude", [r["cl_amplitude"] for r in rs], hs)
    say("## sphere Re 100 (t = 14-20): the interior depth, the retraction, the ghost control volume")
    for r in runs(SPHERE_DEPTH) + runs(SPHERE_RETRACTION_CV):
        if "blow_up" in r:
            say(f"{r['case']}: {r['blow_up']}")
            continue
        say(f"{r['case']}: Cd {r['cd_mean']:.4f} ({err(r['cd_mean'], 'sphere_cd_re100')}), h = d/"
            f"{1 / r['h_over_d']:.0f}, {r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, "
            f"{card(r)}" + (f", {r['runs_sharing_card']} runs sharing the card" if r["runs_sharing_card"] > 1
                            else ", alone on the card"))


INLET64 = ("cylinder-re20-depth1-retraction0.1-box30-inlet64-h0.052-h100-2026-12-24.jsonl",
           "cylinder-re20-depth1-retraction0.1-box30-inlet64-h0.078-h0.039-h100-2026-12-24.jsonl")
T130 = "cylinder-re100-depth1-retraction0.1-box30-inlet16-inlet32-t130-h100-2026-12-24.jsonl"
FALLING_DEFAULTS = "falling-sphere-h8-t20-defaults-h100-2026-12-24.jsonl"


def inlet64_and_long_depth_runs(say) -> None:
    """The Re 20 cylinder with the 64 d inlet over three resolutions, the Re 100 depth-1 runs to t = 130 (their drag
    drift, window by window) and the falling sphere with the volume rate alone."""
    say("## cylinder Re 20, interior forcing beyond 1 h, points 0.1 h inside, 30 d box, 64 d inlet (t = 30-40)")
    rs = sorted((r for f in INLET64 for r in runs(f)), key=lambda r: -r["h_over_d"])
    for r in rs:
        say(f"h {r['h_over_d']:.4f}: Cd {r['cd_mean']:.4f} ({err(r['cd_mean'], 'cd_re20')}); {r['particles']:,} "
            f"particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}, {r['card_shared_with']} sharing")
    say_series(say, "Cd", [r["cd_mean"] for r in rs], [r["h_over_d"] for r in rs])
    say("## cylinder Re 100, interior forcing beyond 1 h, to t = 130: Cd, largest C_L, St by window")
    windows = ((50, 80), (50, 60), (60, 70), (70, 80), (80, 90), (90, 100), (100, 110), (110, 120), (120, 130),
               (90, 130))  # fmt: skip
    for r in runs(T130):
        say(f"{r['case']} ({r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}):")
        for (t0, t1), (cd, cl, st) in zip(windows, window_means(r, windows), strict=True):
            say(f"  t = {t0}-{t1}: Cd {cd:.4f}, largest C_L {cl:.4f}, St {st:.4f}")
        h = r["history"]
        t, cd = np.asarray(h["time"]), np.asarray(h["cd"])
        sel = (t >= 50.0) & (t <= 130.0)
        say(f"  Cd slope over t = 50-130: {np.polyfit(t[sel], cd[sel], 1)[0]:+.5f} per time unit")
    for r in runs(FALLING_DEFAULTS):
        say(f"{r['case']}: U(20) {r['velocity_end']:.4f}, {r['particles']:,} particles, {r['steps']:,} steps, "
            f"{r['wall_s']:.1f} s, {card(r)}, {r['card_shared_with']} sharing")


BOX60_RE20 = "cylinder-re20-depth1-retraction0.1-box60-inlet64-h0.078-h0.039-h200-2026-12-24.jsonl"
BOX60_RE100 = "cylinder-re100-box60-inlet32-t150-h0.078-h200-h0.052-h100-2026-12-24.jsonl"
SWIMMER_FINE = "swimmer2d-h256-h200-h320-h100-8cycles-2026-12-24.jsonl"
RE40_REPEAT = "cylinder-re40-direct-forcing-box30-inlet16-repeat-h100-2026-12-24.jsonl"


def far_boundaries(say) -> None:
    """The Re 20 series in the 60 d box (64 d inlet), Re 100 in the 60 d box (32 d inlet) and the 2D swimmer's finest
    lattices, with the coarser swimmer series."""
    say("## cylinder Re 20, interior forcing beyond 1 h, points 0.1 h inside, 60 d box, 64 d inlet (t = 30-40)")
    rs = runs(BOX60_RE20)
    base = sorted((r for f in INLET64 for r in runs(f)), key=lambda r: -r["h_over_d"])
    for r, b in zip(rs, base, strict=True):
        say(f"h {r['h_over_d']:.4f}: Cd {r['cd_mean']:.4f} ({err(r['cd_mean'], 'cd_re20')}, "
            f"{100.0 * (r['cd_mean'] / 2.05 - 1.0):+.2f}% from 2.05), against the 30 d box "
            f"{100.0 * (r['cd_mean'] / b['cd_mean'] - 1.0):+.2f}%; {r['particles']:,} particles, {r['steps']:,} "
            f"steps, {r['wall_s']:.1f} s, {card(r)}, {r['card_shared_with']} sharing")
    say_series(say, "Cd", [r["cd_mean"] for r in rs], [r["h_over_d"] for r in rs])
    say("## cylinder Re 100, the scene's forcing, 60 d box, 32 d inlet (t = 100-150)")
    for r in runs(BOX60_RE100):
        say(f"h {r['h_over_d']:.4f}: Cd {r['cd_mean']:.4f} ({err(r['cd_mean'], 'cd_re100')}), St {st_of(r):.4f} "
            f"({err(st_of(r), 'st_re100')}), C_L amplitude {r['cl_amplitude']:.4f}; {r['particles']:,} particles, "
            f"{r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}")
    say("## 2D swimmer, forward speed over cycles 7-8")
    sw = runs("swimmer2d-h64-h128-h192-8cycles-h200-2026-12-23.jsonl")[1:] + runs(SWIMMER_FINE)
    for r in sw:
        say(f"h 1/{1.0 / r['h']:.0f}: U {r['forward_velocity']:.4f} ({err(r['forward_velocity'], 'swimmer2d_u')}), "
            f"{r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}; per cycle "
            + ", ".join(f"{u:.4f}" for u in per_cycle_speed(r)))
    say_series(say, "U (h = 1/192, 1/256, 1/320)", [r["forward_velocity"] for r in sw[1:]], [r["h"] for r in sw[1:]])


def wall_fields_drag(say) -> None:
    """How much of the drag the direct forcing exchanges the wall fields it leaves carry: C_Dp from cp and C_Df from
    the wall vorticity (the fit at the wall, and the value at the points) against the run's Cd."""
    say("## the drag of the wall fields (warp_rsph.diagnostics.surface_drag) against the IB's Cd")
    for r in runs(BOX60_RE20) + runs(RE40_REPEAT):
        s = r["surface"]
        cdp, cdf = surface_drag(s["angle_deg"], s["cp"], s["vorticity_fit"], r["reynolds"])
        _, cdf_points = surface_drag(s["angle_deg"], s["cp"], s["vorticity"], r["reynolds"])
        say(f"{r['case']}: Cd {r['cd_mean']:.4f}; C_Dp {cdp:.4f}, C_Df {cdf:.4f} (fit; at the points "
            f"{cdf_points:.4f}); C_Dp + C_Df {cdp + cdf:.4f} = {100.0 * (cdp + cdf) / r['cd_mean']:.1f}% of Cd; wall "
            f"vorticity RMS: fit {r['wall_vorticity_fit_rms']:.4f}, at the points {r['wall_vorticity_rms']:.4f}")
    for key in ("wall_vorticity_fit_rms", "wall_vorticity_rms"):
        for label, f in (("Re 20, 60 d box", BOX60_RE20), ("Re 40, direct forcing", RE40_REPEAT)):
            rs = runs(f)
            say_series(say, f"{label}: {key}", [r[key] for r in rs], [r["h_over_d"] for r in rs])


GHOST_BODY_CV = "cylinder-re100-ghost-lambda42-body-cv-box30-inlet16-h200-2026-12-25.jsonl"
SPHERE_RE300 = ("sphere-re300-h12-h100-2026-12-14.jsonl", "sphere-re300-h16-h200-2026-12-25.jsonl")


def body_displacement_and_sphere300(say) -> None:
    """The configuration with its carried ghosts displaced by the body (two resolutions) against the configuration's
    same h, and the Re = 300 sphere at d/12 and d/16: Cd, the mean lift's magnitude and the lift's range per 20 d/U."""
    say("## cylinder Re 100, Lambda_{4,2}, ghost_remesh displaced by the body, cubic fit, control volume (t = 50-80)")
    ref = {round(r["h_over_d"], 4): r for r in runs(GHOST_LAMBDA42_CV) if r["reynolds"] == 100.0}
    for r in runs(GHOST_BODY_CV):
        c = ref[round(r["h_over_d"], 4)]
        say(f"h {r['h_over_d']:.4f}: Cd {r['cd_mean']:.4f} (the configuration {c['cd_mean']:.4f}, "
            f"{100.0 * (r['cd_mean'] / c['cd_mean'] - 1.0):+.1f}%), St {r['strouhal']:.4f} ({c['strouhal']:.4f}), "
            f"C_L amplitude {r['cl_amplitude']:.4f} ({c['cl_amplitude']:.4f}); {card(r)}, {r['steps']:,} steps")
    say("## sphere Re 300, the paper's forcing: the mean over the run's window, the lift's range per 20 d/U")
    for f in SPHERE_RE300:
        r = runs(f)[-1]
        h = r["history"]
        t, cy = np.asarray(h["time"]), np.asarray(h["cl"])
        ranges = [np.ptp(cy[(t >= a) & (t < a + 20.0)]) for a in np.arange(20.0, t[-1] - 19.99, 20.0)]
        say(f"h/d {r['h_over_d']:.4f}: Cd {r['cd_mean']:.4f} ({100.0 * (r['cd_mean'] / 0.66 - 1.0):+.1f}% from "
            f"0.66), mean lift {r['cl_mean']:.4f} ({100.0 * (r['cl_mean'] / 0.069 - 1.0):+.0f}% from 0.069), largest "
            f"peak St {r['strouhal']:.4f}; C_y range per 20 d/U from t = 20: {', '.join(f'{x:.4f}' for x in ranges)}; "
            f"{r['particles']:,} particles, {r['steps']:,} steps, {card(r)}")


RE40_SECOND_ORDER = "cylinder-re40-second-order-box30-inlet16-h200-2026-12-25.jsonl"
BOX60_SECOND_ORDER = "cylinder-re100-ghost-lambda42-cv-box60-inlet32-t150-h0.078-h200-2026-12-25.jsonl"
SPHERE_SECOND_ORDER = "sphere-re100-second-order-h8-h12-h200-2026-12-25.jsonl"


def second_order_series(say) -> None:
    """numerics.second_order_coupling at Re = 40 (three resolutions: the wall vorticity, Cd, off the wall), its
    Re = 100 run in the 60 d box with the 32 d inlet against the 30 d box at h = 0.078 d, and the sphere runs."""
    say("## cylinder Re 40, numerics.second_order_coupling, 30 d box, 16 d inlet (t = 30-40)")
    rs = runs(RE40_SECOND_ORDER)
    hs = [r["h_over_d"] for r in rs]
    for label, values in (("wall fit RMS", [r["wall_vorticity_fit_rms"] for r in rs]),
                          ("RMS at the points", [r["wall_vorticity_rms"] for r in rs]),
                          ("d/4", [r["vorticity_rms_off_wall"]["0.25d"] for r in rs]),
                          ("d/2", [r["vorticity_rms_off_wall"]["0.5d"] for r in rs]),
                          ("Cd, control volume", [r["cd_mean"] for r in rs]),
                          ("Cd, last step's cubic fit", [r["cd_last_step_stress_fits"]["cubic_3.5h"] for r in rs])):
        say_series(say, label, values, hs)
    say("  " + "; ".join(f"{r['particles']:,} particles, {r['steps']:,} steps, {r['wall_s']:.1f} s" for r in rs))
    say("## cylinder Re 100, numerics.second_order_coupling: the 60 d box, 32 d inlet (t = 100-150) against the "
        "30 d box, 16 d inlet (t = 50-80), h = 0.078 d")
    b60 = runs(BOX60_SECOND_ORDER)[-1]
    b30 = {round(r["h_over_d"], 4): r for r in runs(GHOST_LAMBDA42_CV) if r["reynolds"] == 100.0}[0.0781]
    for key in ("cd_mean", "strouhal", "cl_amplitude"):
        say(f"  {key}: {b60[key]:.4f} against {b30[key]:.4f} ({100.0 * (b60[key] / b30[key] - 1.0):+.2f}%)")
    for w in ((80.0, 110.0), (110.0, 150.0)):
        cd, _, st = window_means(b60, [w])[0]
        say(f"  t = {w[0]:g}-{w[1]:g}: Cd {cd:.4f}, St {st:.4f}")
    say(f"  {b60['particles']:,} particles, {b60['steps']:,} steps, {b60['wall_s']:.1f} s, {card(b60)}")
    say("## sphere Re 100: numerics.second_order_coupling and its variants (t to 20)")
    for r in runs(SPHERE_SECOND_ORDER):
        if "blow_up_t" in r:
            x = np.asarray(r["last_good_fastest_at"]) - np.asarray([4.0, 5.0, 5.0])  # the scene's sphere, d = 1
            h = 1.0 / (8 if r["case"].endswith("-h8") else 12)
            say(f"  {r['case']}: blew up at t = {r['blow_up_t']:.3g} (step {r['blow_up_step']}); the last good "
                f"state's fastest |u| {r['last_good_fastest_speed']:.3g}, {(0.5 - np.linalg.norm(x)) / h:.2f} h "
                f"inside the surface")
        else:
            say(f"  {r['case']}: held, Cd {r['cd_mean']:.4f} ({100.0 * (r['cd_mean'] / 1.087 - 1.0):+.1f}% from "
                f"1.087), {r['particles']:,} particles, {r['wall_s']:.1f} s")


def accuracy_cost_box30(say) -> None:
    """The accuracy-cost sweep of the cylinder in the 30 d box with the 16 d inlet (docs/accuracy-cost.md): each
    row's Cd and St errors against the unbounded references and against the series' finest run, its cost against the
    baseline, the Pareto front, and the rows that repeat runs of the convergence series."""
    from warp_rsph.study import cylinder_box30_configs, pareto_front

    label = {c.key: ("baseline" if "baseline" in c.sweeps else "; ".join(f"{s}: {c.values[s]}" for s in c.sweeps))
             for c in cylinder_box30_configs()}  # fmt: skip
    rows = runs(ACCURACY_COST_BOX30)
    base = next(r for r in rows if label[r["key"]] == "baseline")
    conv = {x["case"]: x for x in runs(CONVERGENCE)}
    finest = conv["cylinder-re100-direct-forcing-box30-inlet16-h0.039"]
    fcd, fst = finest["cd_mean"], st_from(finest, 50.0)
    front = {rows[i]["key"] for i in pareto_front([(r["wall_s"], r["error"]) for r in rows])}
    say(f"## cylinder Re 100, 30 d box, 16 d inlet, accuracy against cost ({card(base)}, t = 80, Cd and St over "
        f"t = 50-80); against the series' finest (h = 0.039 d: Cd {fcd:.4f}, St {fst:.4f})")
    for r in rows:
        say(f"{label[r['key']]}: Cd {r['cd']:.4f} ({err(r['cd'], 'cd_re100')}), St {r['strouhal']:.4f} "
            f"({err(r['strouhal'], 'st_re100')}), error {100 * r['error']:.2f}%; against the finest Cd "
            f"{100 * (r['cd'] / fcd - 1):+.2f}%, St {100 * (r['strouhal'] / fst - 1):+.2f}%; {r['wall_s']:.2f} s "
            f"({r['wall_s'] / base['wall_s']:.2f}x the baseline), {1e3 * r['wall_s'] / r['steps']:.2f} ms/step"
            + (", on the front" if r["key"] in front else ""))
    # Mach and dt change together in the Mach sweep: the time-step sweep's straight line (Mach 0.05) at each Mach
    # row's dt is what dt alone would give it
    steps = [r for r in rows if label[r["key"]] == "baseline" or label[r["key"]].startswith("time-step")]
    x = np.array([r["dt"] for r in steps])
    fits = {q: np.polyfit(x, np.array([r[q] for r in steps]), 1) for q in ("cd", "strouhal")}
    say(f"time-step sweep, straight lines in dt (Mach 0.05): Cd {fits['cd'][1]:.4f} {fits['cd'][0]:+.2f} dt, St "
        f"{fits['strouhal'][1]:.5f} {fits['strouhal'][0]:+.3f} dt")
    for r in (x for x in rows if label[x["key"]].startswith("mach")):
        pcd, pst = (np.polyval(fits[q], r["dt"]) for q in ("cd", "strouhal"))
        say(f"{label[r['key']]} (dt {r['dt']:g}): Cd {r['cd']:.4f}, the dt line {pcd:.4f} "
            f"({100 * (r['cd'] / pcd - 1):+.2f}%); St {r['strouhal']:.5f}, the dt line {pst:.5f} "
            f"({100 * (r['strouhal'] / pst - 1):+.2f}%)")
    for cells, h in (((486, 384), "0.078"), ((729, 576), "0.052")):
        names = ("baseline", f"resolution: {cells[0]}x{cells[1]}")
        r = next(x for x in rows if tuple(x["cells"]) == cells and label[x["key"]] in names)
        c = conv[f"cylinder-re100-direct-forcing-box30-inlet16-h{h}"]
        say(f"{cells[0]}x{cells[1]} ({card(r)}) against the series' h = {h} d run ({card(c)}): Cd "
            f"{r['cd']:.6f} / {c['cd_mean']:.6f}, St {r['strouhal']:.6f} / {st_from(c, 50.0):.6f}")


def body_tables(say) -> dict:
    r = runs("sphere-re100-h12-h200-2026-12-13.jsonl")[0]
    say(f"## sphere Re 100, h = d/12: Cd {r['cd_mean']:.3f} ({err(r['cd_mean'], 'sphere_cd_re100')}), "
        f"{r['particles']:,} particles, {r['wall_s']:.1f} s, {card(r)}")
    r = runs("sphere-re300-h12-h100-2026-12-14.jsonl")[0]
    say(f"## sphere Re 300, h = d/12, t = 55-95: Cd {r['cd_mean']:.3f} ({err(r['cd_mean'], 'sphere_cd_re300')}), "
        f"mean lift {r['cl_mean']:.3f} ({err(r['cl_mean'], 'sphere_cl_re300')}), dominant St {r['strouhal']:.3f}; "
        f"{r['wall_s']:.1f} s, {card(r)} (spectrum: benchmarks/lift_spectrum.py)")
    say("## falling sphere, U(t = 10)")
    falling = runs("falling-sphere-h8-h16-h200-2026-12-13.jsonl")
    for r in falling:
        u = -r["velocity_end"]
        say(f"h 1/{1 / r['h']:.0f}: U(10) {u:.3f} ({err(u, 'falling_u')}), {r['particles']:,} particles, "
            f"{r['wall_s']:.1f} s, {card(r)}")
    say("## swimmers: mean forward speed over the last two cycles")
    swim = {}
    for f, key in [("swimmer2d-h128-8cycles-h200-2026-12-13.jsonl", "swimmer2d_u"),
                   ("swimmer2d-h128-16cycles-h100-2026-12-14.jsonl", "swimmer2d_u"),
                   ("swimmer3d-h64-h100-2026-12-14.jsonl", "swimmer3d_u"),
                   ("swimmer3d-h64-normalised-h100-2026-12-14.jsonl", "swimmer3d_u"),
                   ("swimmer3d-h88-7cycles-h200-2026-12-14.jsonl", "swimmer3d_u")]:
        r = runs(f)[0]
        swim[f] = (r["h"], r["forward_velocity"])
        say(f"{r['scene']} h 1/{1 / r['h']:.0f}, t = {r['t_end']:.0f}: U {r['forward_velocity']:.3f} "
            f"({err(r['forward_velocity'], key)}), A {r['tail_beat_amplitude']:.3f}, {r['particles']:,} particles, "
            f"{r['steps']:,} steps, {r['wall_s']:.1f} s, {card(r)}")
    return {"falling": [(r["h"], -r["velocity_end"]) for r in falling], "swim": swim}


def plot(cyl: dict, bodies: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    h40 = cyl["re40_h"]
    a = ax[0]
    for k, mark in (("wall", "o-"), ("0.25d", "s-"), ("0.5d", "^-")):
        a.plot(h40, cyl["re40"][k], mark, label=f"RMS vorticity, {'at the wall' if k == 'wall' else k + ' off it'}")
    a.set_xlabel("h / d")
    a.set_title("cylinder Re = 40: surface vorticity (d/U)")
    a.legend(fontsize=8)
    a = ax[1]
    a.plot(h40, cyl["re40"]["cd"], "o-", label="Cd, Re = 40")
    a.axhline(REFERENCES["cd_re40"][0], color="k", ls="--", lw=1, label="Dennis & Chang 1970")
    for label in dict.fromkeys(lab for lab, *_ in cyl["re100"]):
        pts = [(h, cd) for lab, h, cd, _ in cyl["re100"] if lab == label]
        a.plot(*zip(*pts, strict=True), "s-", label=f"Cd, Re = 100, {label}")
    a.axhline(REFERENCES["cd_re100"][0], color="grey", ls=":", lw=1, label="Park 1998 (Re = 100)")
    a.set_xlabel("h / d")
    a.set_title("cylinder drag")
    a.legend(fontsize=7)
    a = ax[2]
    for label in dict.fromkeys(lab for lab, *_ in cyl["re100"]):
        pts = [(h, st) for lab, h, _, st in cyl["re100"] if lab == label]
        a.plot(*zip(*pts, strict=True), "s-", label=label)
    a.axhline(REFERENCES["st_re100"][0], color="k", ls="--", lw=1, label="Williamson")
    a.set_xlabel("h / d")
    a.set_title("cylinder Re = 100: St")
    a.legend(fontsize=8)
    for a in ax:
        a.invert_xaxis()
        a.grid(alpha=0.3)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "convergence.png", dpi=110)
    print(f"wrote {out / 'convergence.png'}")


def plot_series(out: Path) -> None:
    """docs/images/convergence-series.png: the three-resolution series of 2026-12-23 (the cylinder in the 30 d box with
    the 16 d inlet, each coupling and force measure; the sphere; the 2D swimmer), against the references."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conv = {r["case"]: r for r in runs(CONVERGENCE)}
    conv.update({r["case"]: r for r in runs(GHOST_CV)})
    hs = ("0.078", "0.052", "0.039")
    couplings = (("direct-forcing", "direct forcing", "o-"), ("ghost", "ghost, surface force", "s--"),
                 ("ghost-cv", "ghost, control volume", "^:"))  # fmt: skip

    def series(re, coupling, value):
        rs = [conv[f"cylinder-re{re}-{coupling}-box30-inlet16-h{h}"] for h in hs]
        return [r["h_over_d"] for r in rs], [value(r) for r in rs]

    fig, ax = plt.subplots(1, 5, figsize=(21, 4))
    a = ax[0]
    for coupling, label, mark in couplings:
        a.plot(*series(20, coupling, lambda r: r["cd_mean"] / REFERENCES["cd_re20"][0]), mark, label=f"Re 20, {label}")
    r40 = runs(RE40_INLET16)
    a.plot([r["h_over_d"] for r in r40], [r["cd_mean"] / REFERENCES["cd_re40"][0] for r in r40], "D-",
           label="Re 40, direct forcing")  # fmt: skip
    a.axhline(1.0, color="k", ls="--", lw=1, label="Dennis & Chang 1970")
    a.axhspan(0.98, 1.02, color="grey", alpha=0.15, label="2%")
    a.set_title("cylinder, steady: Cd / reference")
    a = ax[1]
    for coupling, label, mark in couplings:
        a.plot(*series(100, coupling, lambda r: r["cd_mean"]), mark, label=label)
    a.axhspan(1.31, 1.35, color="grey", alpha=0.2, label="1.31-1.35 (unbounded)")
    a.set_title("cylinder Re = 100: Cd")
    a = ax[2]
    for coupling, label, mark in couplings:
        a.plot(*series(100, coupling, lambda r: st_from(r, 50.0)), mark, label=label)
    a.axhspan(0.162, 0.166, color="grey", alpha=0.2, label="0.162-0.166")
    a.axhline(REFERENCES["st_re100"][0], color="k", ls="--", lw=1, label="Williamson")
    a.set_title("cylinder Re = 100: St")
    a = ax[3]
    sp = runs(SPHERE_RE100)
    a.plot([r["h_over_d"] for r in sp], [r["cd_mean"] for r in sp], "o-", label="Cd, direct forcing")
    a.axhline(REFERENCES["sphere_cd_re100"][0], color="k", ls="--", lw=1, label="Johnson & Patel 1999")
    a.axhspan(0.98 * 1.087, 1.02 * 1.087, color="grey", alpha=0.15, label="2%")
    a.set_title("sphere Re = 100: Cd")
    a = ax[4]
    sw = runs(SWIMMER2D_SERIES)
    a.plot([r["h"] for r in sw], [r["forward_velocity"] for r in sw], "s-", label="U, cycles 7-8")
    a.axhline(REFERENCES["swimmer2d_u"][0], color="k", ls="--", lw=1, label="the paper, after 7 cycles")
    a.set_title("2D swimmer: forward speed (L/T)")
    for i, a in enumerate(ax):
        a.set_xlabel("h / L" if i == 4 else "h / d")
        a.invert_xaxis()
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle("three resolutions, NVIDIA H200, float32, 2026-12-23 (docs/validation.md)", fontsize=10)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "convergence-series.png", dpi=110)
    print(f"wrote {out / 'convergence-series.png'}")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--plots", default=None, help="folder for convergence.png (needs matplotlib)")
    args = p.parse_args()
    cyl = cylinder_tables(print)
    cylinder_domain_and_convergence(print)
    inlet_and_body_series(print)
    domain_and_long_runs(print)
    falling_variants(print)
    sphere_ghost_and_box6(print)
    interior_depth_series(print)
    inlet64_and_long_depth_runs(print)
    accuracy_cost_box30(print)
    far_boundaries(print)
    wall_fields_drag(print)
    body_displacement_and_sphere300(print)
    second_order_series(print)
    bodies = body_tables(print)
    if args.plots:
        plot(cyl, bodies, Path(args.plots))
        plot_series(Path(args.plots))


if __name__ == "__main__":
    main()
