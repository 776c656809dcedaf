"""Drag coefficient of the cylinder against Reynolds number (the paper's Fig. 6), from validation runs.

    python benchmarks/plot_cd_re.py docs/data/cylinder-re*-h200-2026-12-13.jsonl \
        docs/data/cylinder-re1000-peskin-masked-filter-h100-2026-12-14.jsonl --out docs/images/cd-re.png

Reads the JSON lines written by `examples/flow_past_body.py --json` and plots Cd(Re) against reference
values: the steady solutions of Dennis & Chang (1970) as commonly quoted (Re = 10, 20, 40) and the band of
incompressible references at Re = 100 listed in the paper (1.33-1.41).
"""

import argparse
import json

REFERENCE_STEADY = {10: 2.846, 20: 2.045, 40: 1.522}
REFERENCE_BAND_RE100 = (1.33, 1.41)
REFERENCE_UNSTEADY = {200: 1.34}


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("jsonl", nargs="+")
    p.add_argument("--out", default="docs/images/cd-re.png")
    args = p.parse_args()
    runs = [json.loads(line) for path in args.jsonl for line in open(path) if line.strip()]
    # the Cd(Re) curve: the paper's resolution and the full averaging windows (t >= 40), one run per Re
    coarse = {}
    for r in runs:
        if (r["scene"] == "cylinder" and abs(r["h_over_d"] - 0.078125) < 1e-3 and r["t_end"] >= 50
                and abs(r.get("mach", 0.05) - 0.05) < 1e-9 and r["particles"] < 1e5):  # the 15 d box, Mach 0.05
            coarse[r["reynolds"]] = r
    fine = [r for r in runs if r["scene"] == "cylinder" and r["h_over_d"] < 0.07 and r["reynolds"] >= 100
            and "cd_mean" in r]
    runs = list(coarse.values())
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    pts = sorted((r["reynolds"], r["cd_mean"], r["h_over_d"]) for r in runs)
    ax.semilogx([q[0] for q in pts], [q[1] for q in pts], "o-", label="warp-rsph (h = 0.078 d, M = 0.05)")
    if any(q[0] >= 1000 for q in pts):
        ax.annotate("Re = 1000: Peskin's delta,\nbody-masked filter", (1000, min(q[1] for q in pts if q[0] >= 1000)),
                    textcoords="offset points", xytext=(-110, -28), fontsize=7)
    ax.semilogx(list(REFERENCE_STEADY), list(REFERENCE_STEADY.values()), "ks", mfc="none",
                label="Dennis & Chang (1970), steady")  # fmt: skip
    ax.errorbar([100], [sum(REFERENCE_BAND_RE100) / 2], yerr=[(REFERENCE_BAND_RE100[1] - REFERENCE_BAND_RE100[0]) / 2],
                fmt="k_", capsize=6, label="references at Re = 100 (paper's Table 1)")  # fmt: skip
    ax.semilogx([100], [1.38], "r^", mfc="none", label="Hieber & Koumoutsakos (2008)")
    ax.semilogx(list(REFERENCE_UNSTEADY), list(REFERENCE_UNSTEADY.values()), "kD", mfc="none",
                label="Henderson (1995), Re = 200")  # fmt: skip
    if fine:
        ax.semilogx([r["reynolds"] for r in fine], [r["cd_mean"] for r in fine], "bs",
                    label="warp-rsph, h = 0.052 d")  # fmt: skip
    for re_, cd, _ in pts:
        ax.annotate(f"{cd:.2f}", (re_, cd), textcoords="offset points", xytext=(6, 4), fontsize=8)
    ax.set_xlabel("Reynolds number U d / nu")
    ax.set_ylabel("drag coefficient Cd")
    ax.set_title("Cylinder, domain 30 d x 15 d (periodic laterally)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
