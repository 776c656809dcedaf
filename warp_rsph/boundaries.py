"""Domain boundaries along x: inflow / outflow through image particles (allocated only when asked for)."""

import warp as wp

from .kernels.arguments import pass_structs
from .kernels.boundaries import open_boundary_kernels, open_stage_kernel
from .scene import Scene


class OpenBoundaryX:
    """Resets the image layers of an inflow/outflow scene after every stage and remeshing."""

    def __init__(self, scene: Scene, solver):
        self.solver = solver
        lat = solver.state.lattice
        self.layers = lat.image_layers
        self.nx_fluid = lat.fluid_cells[0]
        self.rows = lat.count // lat.cells[0]
        b = scene.boundaries
        self.kernels = open_boundary_kernels(lat.dim, solver.dtype)
        inflow = self.inflow = pass_structs(lat.dim, solver.dtype).Inflow()
        inflow.layers, inflow.nx_fluid = self.layers, self.nx_fluid
        inflow.inflow_u, inflow.ramp_time, inflow.perturbation = b.inflow_velocity, b.ramp_time, b.perturbation
        inflow.perturbation_period, inflow.perturbation_until = b.perturbation_period, b.perturbation_until
        inflow.rho0, inflow.c0 = solver.rho0, scene.fluid.sound_speed
        solver._kept_structs.add(id(inflow))  # built once, never changed: its launches may be replayed
        self.clock = wp.zeros(1, dtype=wp.float64, device=solver.device)
        tab, acc = scene.tableau, scene.tableau.needs_accumulator
        self.stage_kernels = [open_stage_kernel(lat.dim, solver.dtype, first=(s == 0), last=(s == tab.stages - 1),
                                                accumulate=acc, layers=self.layers)
                              for s in range(tab.stages)]  # fmt: skip

    def carried_arrays(self) -> dict:
        """The clock (start of the step) that the ramp and perturbation of the inflow read."""
        return {"clock": self.clock}

    def apply(self, t_offset: float) -> None:
        """Set the images for the time clock + t_offset (the clock holds the start of the step)."""
        sv = self.solver
        sv.launch(self.kernels.apply_open_boundary, dim=2 * self.layers * self.rows,
                  inputs=[sv.lattice_args(), self.inflow, wp.float64(t_offset), self.clock, sv.particle_args()])

    def stage_update(self, stage: int, dt: float) -> None:
        """The stage update of every particle and then the images set for the stage's time (one launch,
        kernels/boundaries.py open_stage_kernel; in place of Solver.rk_stage_update and apply)."""
        sv, tab = self.solver, self.solver.tableau
        last = stage == tab.stages - 1
        a_next = 0.0 if last else tab.a[stage]
        sv.launch(self.stage_kernels[stage], dim=sv.state.count,
                  inputs=[sv.dtype(a_next * dt), sv.dtype(dt), sv.dtype(tab.b[stage]), sv.particle_args(),
                          sv.work_args(), sv.lattice_args(), self.inflow,
                          wp.float64((1.0 if last else tab.a[stage]) * dt), self.clock])  # fmt: skip

    def set_time(self, t: float) -> None:
        self.clock.fill_(t)
