"""Domain boundaries along x: inflow / outflow through image particles (allocated only when asked for)."""

import warp as wp

from .kernels.boundaries import open_boundary_kernels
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
        dt = solver.dtype
        self.params = [dt(b.inflow_velocity), dt(b.ramp_time), dt(b.perturbation), dt(b.perturbation_period),
                       dt(b.perturbation_until)]  # fmt: skip
        self.c0 = dt(scene.fluid.sound_speed)
        self.kernels = open_boundary_kernels(lat.dim, solver.dtype)
        self.clock = wp.zeros(1, dtype=wp.float64, device=solver.device)

    def carried_arrays(self) -> dict:
        """The clock (start of the step) that the ramp and perturbation of the inflow read."""
        return {"clock": self.clock}

    def apply(self, t_offset: float) -> None:
        """Set the images for the time clock + t_offset (the clock holds the start of the step)."""
        sv, s = self.solver, self.solver.state
        sv.launch(self.kernels.apply_open_boundary, dim=2 * self.layers * self.rows,
                  inputs=[sv.n, self.layers, self.nx_fluid, wp.float64(t_offset), self.clock, *self.params, sv.rho0,
                          self.c0],
                  outputs=[s.u, s.drho0, s.eps_v])  # fmt: skip

    def advance_clock(self, dt: float) -> None:
        self.solver.launch(self.kernels.advance_clock, dim=1, inputs=[self.clock, wp.float64(dt)])

    def set_time(self, t: float) -> None:
        self.clock.fill_(t)
