"""Side by side: Warp's own SPH example (Mueller SPH, warp.examples.core.example_sph) and our full step.

    python benchmarks/compare_warp_sph.py --device cuda:0
    python benchmarks/compare_warp_sph.py --device cpu --smoothing-length 1.6

Both on the same device in the same process. Warp's example: particle-steps/s of its substep (hash-grid
build, density, acceleration, bounds, kick, drift). Ours: particle-updates/s of one full rSPH step of a 3D
periodic Taylor-Green lattice with about the same particle count (RK2: two stages of a divergence pass and a
momentum pass with pressure, PSE viscosity and grad div over the 2.5 eps quartic support, the stage updates,
then M4' remeshing). A ratio below one is expected: per particle we evaluate ~80-90 neighbours twice per stage
with correction matrices and remesh every step, against ~30 neighbours and no remeshing.
"""

import argparse
import statistics
import time

import warp as wp
from warp.examples.core import example_sph

from warp_rsph.bench import time_step


def sized_example(h: float):
    """Warp's example with smoothing length h: it has no parameter for h, so the sizes its __init__ derives
    from h are recomputed the same way after a default build (the arrays are reallocated)."""
    import numpy as np

    ex = example_sph.Example(stage_path=None)
    if h == ex.smoothing_length:
        return ex
    ex.smoothing_length = h
    ex.particle_mass = 0.01 * h**3
    ex.dt = 0.01 * h
    ex.n = int(ex.height * (ex.width / 4.0) * (ex.height / 4.0) / h**3)
    ex.sim_step_to_frame_ratio = int(32 / h)
    ex.density_normalization = (315.0 * ex.particle_mass) / (64.0 * np.pi * h**9)
    ex.pressure_normalization = -(45.0 * ex.particle_mass) / (np.pi * h**6)
    ex.viscous_normalization = (45.0 * ex.dynamic_visc * ex.particle_mass) / (np.pi * h**6)
    ex.x = wp.empty(ex.n, dtype=wp.vec3)
    ex.v = wp.zeros(ex.n, dtype=wp.vec3)
    ex.rho = wp.zeros(ex.n, dtype=float)
    ex.a = wp.zeros(ex.n, dtype=wp.vec3)
    wp.launch(example_sph.initialize_particles, dim=ex.n, inputs=[ex.x, h, ex.width, ex.height, ex.length])
    grid_size = int(ex.height / (4.0 * h))
    ex.grid = wp.HashGrid(grid_size, grid_size, grid_size)
    return ex


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default=None)
    p.add_argument("--smoothing-length", type=float, default=0.8, help="Warp example's h (0.8: 250,000 particles)")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    device = wp.get_device(args.device)
    with wp.ScopedDevice(device):
        ex = sized_example(args.smoothing_length)
        ex.step()  # compile
        wp.synchronize_device(device)
        samples = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            ex.step()
            wp.synchronize_device(device)
            samples.append(time.perf_counter() - t0)
        theirs = ex.n * ex.sim_step_to_frame_ratio / statistics.median(samples)
    cells = max(8, round(ex.n ** (1.0 / 3.0)))
    ours = time_step(dim=3, cells=cells, device=str(device), repeats=args.repeats, steps=5)
    print(f"device {device.alias} ({device.name})")
    print("| solver | particles | particle-updates/s | ratio to Warp's example |")
    print("|---|---|---|---|")
    print(f"| warp example_sph (Mueller SPH) | {ex.n:,} | {theirs:.3e} | 1 |")
    print(f"| warp-rsph full RK2 step, {cells}^3 | {ours['particles']:,} | {ours['updates_per_s']:.3e} "
          f"| {ours['updates_per_s'] / theirs:.3f} |")  # fmt: skip


if __name__ == "__main__":
    main()
