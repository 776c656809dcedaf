"""The largest eigenvalue of the direct forcing's operator A = interpolation o spreading at a scene's boundary points.

One forcing pass multiplies the slip at the points by (I - A), so the passes (numerics.ib_iterations) converge only
if A's eigenvalues lie in (0, 2), and remove the slip in one pass where they are 1. This prints lambda_max(A) for
both delta functions, plain and with numerics.ib_normalise (dV_b / r_b, r_b = (A 1)_b), and the range of r_b,
computed on the host (power iteration on the symmetric form q W W^T q h^d, q = sqrt(dV) / V, particles on their
nodes). It shows why the 3D swimmer blew up at h = 1/88 without the normalisation (docs/stability.md):

    python benchmarks/ib_forcing_gain.py --scene cylinder
    python benchmarks/ib_forcing_gain.py --scene swimmer-3d --set "domain.cells=[264,176,176]" --t 0.0 0.39 \
        --center 1.2 1.0217 1.0 --yaw 0.12
"""

import argparse

import numpy as np
from warp_rsph.kernels.smoothing import IB_DELTA_NUMPY

import warp_rsph as wr
from warp_rsph.bodies import forcing_gain


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", required=True)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--t", type=float, nargs="*", default=[0.0], help="swimmer: times of its deformation cycle")
    p.add_argument("--center", type=float, nargs="*", default=None, help="swimmer: centre (default: the scene's)")
    p.add_argument("--yaw", type=float, default=0.0, help="swimmer: yaw angle")
    args = p.parse_args()
    scene = wr.load_scene(args.scene)
    overrides = dict(wr.parse_override(s) for s in args.set)
    if overrides:
        scene = scene.replace(**overrides)
    h, cells = scene.domain.h, scene.domain.cells
    print("| scene | h | t | points | r_b range | delta | lambda_max plain | lambda_max normalised |")
    print("|---|---|---|---|---|---|---|---|")
    if scene.bodies[0].kind == "swimmer":
        from warp_rsph.swimmer import SwimmerShape, SwimmerTable

        b = scene.bodies[0]
        table = SwimmerTable(SwimmerShape(length=b.length, period=b.period), scene.domain.dim, h)
        c = np.asarray(args.center if args.center else b.center, dtype=np.float64)
        cs, sn = np.cos(args.yaw), np.sin(args.yaw)
        configs = []
        for t in args.t:
            X = table.interpolate(t)[0][: table.point_count]
            x = np.stack([cs * X[:, 0] - sn * X[:, 1], sn * X[:, 0] + cs * X[:, 1], X[:, 2]], axis=1)
            configs.append((t, c + x[:, : scene.domain.dim], table.area * h))
    else:
        from warp_rsph.bodies import boundary_points

        pts = boundary_points(scene)
        configs = [(0.0, pts.x, pts.area * h)]
    origin = np.zeros(scene.domain.dim)
    for t, x, dvb in configs:
        for name, delta in IB_DELTA_NUMPY.items():
            g = forcing_gain(x - origin, dvb, h, cells, delta, iterations=400)
            print(f"| {args.scene} | {h:.5g} | {t:g} | {len(x)} | {g['r_min']:.3f}-{g['r_max']:.3f} | {name} | "
                  f"{g['plain']:.3f} | {g['normalised']:.3f} |")


if __name__ == "__main__":
    main()
