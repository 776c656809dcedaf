"""Particle state on the periodic lattice: structures of wp.arrays with units and shapes.

Particle p lives near lattice node X_p = (i, j, k) h with p = i + n_x (j + n_y k). After every
remeshing it sits exactly on X_p with volume h^d; within a step it moves by d_p.
"""

import math
from dataclasses import dataclass

import numpy as np
import warp as wp


def carried(parts: dict) -> dict[str, wp.array]:
    """The carried arrays of several parts, each named ``<part>.<name>``; a part that is None is left out.

    The carried-state protocol: every object that holds state the next step reads (the particles, the open
    boundary's clock, the bodies and their motions) declares it once, as ``carried_arrays() -> {name: wp.array}``;
    whatever it can rebuild from the scene is not in it. Checkpoints, the guard's last good state, the snapshot
    before a graph capture, the gather over ranks and the hard-case harness read only that
    (``Simulation.carried_arrays``; docs/architecture.md, 'Carried state').
    """
    found = {}
    for prefix, part in parts.items():
        if part is not None:
            found.update({f"{prefix}.{name}": a for name, a in part.carried_arrays().items()})
    return found


def host_copy(a: wp.array) -> np.ndarray:
    """A host (NumPy) copy of ``a`` that waits for the device's current stream only.

    ``wp.array.numpy()`` copies a CUDA array on the CUDA default stream, which waits for the work of every
    blocking stream of the device; several simulations on streams of their own (``warp_rsph.concurrent``) would
    then wait for each other at every diagnostics record. Here the copy goes on the current stream (the run's own
    inside its ``wp.ScopedStream``) and only that stream is waited for. On the CPU: ``a.numpy()``.
    """
    if not a.device.is_cuda:
        return a.numpy()
    host = wp.empty(a.shape, dtype=a.dtype, device="cpu")
    stream = a.device.stream
    wp.copy(host, a, stream=stream)
    wp.synchronize_stream(stream)
    return host.numpy()


@dataclass(frozen=True)
class Lattice:
    """The periodic lattice: ``cells`` nodes per axis with spacing ``h`` [length], origin at 0."""

    dim: int
    cells: tuple[int, ...]
    h: float
    origin: tuple[float, ...] = (0.0, 0.0, 0.0)  # position of node 0 [length] (image layers sit before x = 0)
    image_layers: int = 0  # layers of inflow / outflow image particles at each end of x

    @property
    def count(self) -> int:
        return math.prod(self.cells)

    @property
    def lengths(self) -> tuple[float, ...]:
        return tuple(c * self.h for c in self.cells)

    @property
    def n(self) -> wp.vec3i:
        """Node counts as the kernels take them (1 along z in 2D)."""
        return wp.vec3i(*(list(self.cells) + [1] * (3 - self.dim)))

    @property
    def fluid_cells(self) -> tuple[int, ...]:
        return (self.cells[0] - 2 * self.image_layers, *self.cells[1:])

    def node_positions(self) -> np.ndarray:
        """Node positions [length], shape (count, dim), float64, in lattice order."""
        axes = [self.origin[a] + np.arange(c) * self.h for a, c in enumerate(self.cells)]
        mesh = np.meshgrid(*axes, indexing="ij")
        # lattice order is i-fastest: p = i + n_x (j + n_y k)
        return np.stack([m.transpose().reshape(-1) for m in mesh], axis=-1)


@dataclass
class ParticleState:
    """Particles in lattice order (docs/method.md, 'State and data layout'). Arrays have shape (count,).

    d      displacement from the home node [length], vec(dim)
    u      velocity [length/time], vec(dim)
    drho0  density perturbation rho - rho0 at the start of the step [mass/length^dim]; with the
           volume h^d of a remeshed particle this fixes its mass m = (rho0 + drho0) h^d
    eps_v  volume strain v / h^d - 1 [-]; 0 after remeshing
    on_nodes  whether d = 0 and eps_v = 0 hold (true from zeros() and after every remeshing)
    """

    lattice: Lattice
    dtype: type
    device: "wp.Device"
    d: wp.array
    u: wp.array
    drho0: wp.array
    eps_v: wp.array
    # every particle on its node with volume h^d (d = 0, eps_v = 0), as after remeshing: the first RK stage may then
    # use the node stencil (Solver.step); set() with a displacement or a volume strain clears it, remeshing sets it
    on_nodes: bool = True

    CARRIED = ("d", "u", "drho0", "eps_v")  # the arrays the next step reads (checkpoint datasets state/<name>)

    @classmethod
    def zeros(cls, lattice: Lattice, dtype, device) -> "ParticleState":
        vec = wp.types.vector(lattice.dim, dtype)
        n = lattice.count
        device = wp.get_device(device)
        return cls(
            lattice=lattice,
            dtype=dtype,
            device=device,
            d=wp.zeros(n, dtype=vec, device=device),
            u=wp.zeros(n, dtype=vec, device=device),
            drho0=wp.zeros(n, dtype=dtype, device=device),
            eps_v=wp.zeros(n, dtype=dtype, device=device),
        )

    @property
    def count(self) -> int:
        return self.lattice.count

    def carried_arrays(self) -> dict[str, wp.array]:
        """The particle arrays the next step reads, by name (the carried-state protocol, see ``carried``)."""
        return {name: getattr(self, name) for name in self.CARRIED}

    @property
    def vec(self):
        return wp.types.vector(self.lattice.dim, self.dtype)

    def set(self, *, d=None, u=None, drho0=None, eps_v=None) -> None:
        """Copy host arrays into the state (shape (count, dim) or (count,))."""
        np_dtype = wp.dtype_to_numpy(self.dtype)
        values = {"d": d, "u": u, "drho0": drho0, "eps_v": eps_v}
        for name, arr in self.carried_arrays().items():
            value = values[name]
            if value is not None:
                if name in ("d", "eps_v") and np.any(np.asarray(value) != 0):
                    self.on_nodes = False
                arr.assign(wp.array(np.asarray(value, dtype=np_dtype), dtype=arr.dtype, device=self.device))

    def positions(self) -> np.ndarray:
        """x = X + d wrapped into the box [length], shape (count, dim), float64."""
        x = self.lattice.node_positions() + self.d.numpy().astype(np.float64)
        box = np.asarray(self.lattice.lengths)
        origin = np.asarray(self.lattice.origin[: self.lattice.dim])
        return np.mod(x - origin, box) + origin

    def velocities(self) -> np.ndarray:
        return self.u.numpy().astype(np.float64)

    def densities(self, rho0: float) -> np.ndarray:
        """rho = m / v [mass/length^dim], shape (count,)."""
        dr = self.drho0.numpy().astype(np.float64)
        ev = self.eps_v.numpy().astype(np.float64)
        return (rho0 + dr) / (1.0 + ev)

    def volumes(self) -> np.ndarray:
        return self.lattice.h**self.lattice.dim * (1.0 + self.eps_v.numpy().astype(np.float64))

    def masses(self, rho0: float) -> np.ndarray:
        return self.lattice.h**self.lattice.dim * (rho0 + self.drho0.numpy().astype(np.float64))
