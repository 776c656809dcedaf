"""The ghost coupling's lane passes (ghost_velocity_lanes, ghost_divergence_lanes: a block of lanes per enclosed
particle of a fixed body) against the thread passes (a thread per particle)."""

import numpy as np
import pytest
import warp as wp

import warp_rsph as wr
from warp_rsph.analytic_flows import cylinder_array_scene, sphere_array_scene

from .test_ib import cpu_blocks


def ghost_sim(dim: int, lanes: bool, extension: str, device) -> wr.Simulation:
    cells = 16 if dim == 2 else 20
    make = cylinder_array_scene if dim == 2 else sphere_array_scene
    scene = make(cells, "ghost", ghost_extension=extension)
    return wr.Simulation(scene, device=device, precision="float64", ib_lanes=lanes, graph=False)


def ghost_fields(sim: wr.Simulation, fibers: bool) -> dict:
    """u_ops and div u after the ghost fill and divergence, from displaced particles of random velocity and
    divergence (the same for every simulation: one seed)."""
    s, sv = sim.state, sim.solver
    gv = sv.bodies.ghost_velocities
    rng = np.random.default_rng(5)
    dim = s.lattice.dim
    s.set(d=rng.uniform(-0.3, 0.3, (s.count, dim)) * s.lattice.h, u=rng.normal(size=(s.count, dim)))
    sv.div_u.assign(wp.array(rng.normal(size=s.count), dtype=sv.div_u.dtype, device=s.device))
    gv.u_ops.zero_()
    with cpu_blocks(fibers):
        gv.fill()
        gv.divergence()
    return {"u_ops": gv.u_ops.numpy().copy(), "div_u": sv.div_u.numpy().copy()}


@pytest.mark.parametrize("dim, extension", [(2, "quadratic"), (2, "odd"), (3, "quadratic")])
def test_ghost_lane_passes_match_the_thread_passes(device, dim, extension):
    """The band's ghost velocities and divergences of a fixed body, on displaced particles: to rounding with blocks of
    LANES threads (on the CPU: Warp's fibers; the sums' order differs), bit for bit on the CPU with one thread per
    block (one lane walks the fit's nodes in the thread pass's order). The thread pass runs over every particle, the
    lane pass over the enclosed ones only."""
    ref_sim = ghost_sim(dim, False, extension, device)
    ref = ghost_fields(ref_sim, False)
    assert ref_sim.solver.launch_counts["ghost_velocity"] == 1
    sim = ghost_sim(dim, True, extension, device)
    gv = sim.solver.bodies.ghost_velocities
    inside = sim.solver.bodies.inside.numpy()
    assert gv.enclosed_index is not None
    np.testing.assert_array_equal(gv.enclosed_index.numpy(), np.flatnonzero(inside >= 0))
    band = (inside >= 0) & (sim.solver.bodies.phi.numpy() > -float(gv.band))
    deep = (inside >= 0) & ~band
    assert band.sum() > 0 and deep.sum() > 0
    cpu = wp.get_device(device).is_cpu
    runs = {"lanes": ghost_fields(sim, False)}
    if cpu:
        runs["fibers"] = ghost_fields(sim, True)
    assert sim.solver.launch_counts["ghost_velocity_lanes"] == len(runs)
    assert sim.solver.launch_counts["ghost_divergence_lanes"] == len(runs)
    assert sim.solver.launch_counts["ghost_velocity"] == 0
    # the ghosts differ from u (the fill did something), the deep particles' divergence is 0
    assert np.abs(ref["u_ops"][band] - sim.state.u.numpy()[band]).max() > 1e-3
    assert np.all(ref["div_u"][deep] == 0.0)
    for name, run in runs.items():
        for key in ref:
            scale = np.abs(ref[key]).max()
            if name == "lanes" and cpu:
                assert ref[key].tobytes() == run[key].tobytes(), key
            else:
                np.testing.assert_allclose(run[key], ref[key], rtol=1e-10, atol=1e-12 * scale, err_msg=f"{name} {key}")
    if cpu:  # the fibers split the fit's sums over lanes: some band value comes out in other last bits
        assert any(ref[key].tobytes() != runs["fibers"][key].tobytes() for key in ref)


def test_steps_with_the_ghost_lane_passes(device):
    """Five steps of the cylinder array with the ghost coupling, Lambda_{4,2} remeshing and the carried ghosts (the
    remeshing of numerics.second_order_coupling, whose control-volume force does not fit this box): the lane
    passes, and the carried ghosts' passes over the enclosed list, give the thread passes' flow (velocity and
    density) bit for bit on the CPU's blocks of one thread, and to 1e-10 of each one's scale on
    CUDA."""
    states = {}
    for lanes in (False, True):
        scene = cylinder_array_scene(16, "ghost", remesh="lambda42-eq17", ghost_remesh=True)
        sim = wr.Simulation(scene, device=device, precision="float64", ib_lanes=lanes, graph=False)
        sim.state.set(u=0.1 * np.random.default_rng(2).normal(size=(sim.state.count, 2)))
        sim.step(5)
        counts = sim.solver.launch_counts
        assert counts["ghost_velocity_lanes" if lanes else "ghost_velocity"] > 0
        assert counts["ghost_remesh_carry"] == 5 and counts["ghost_remesh_density"] == 5
        # with the lanes the carried ghosts' passes launch over the enclosed particles only
        assert (sim.solver.bodies.ghost_velocities.enclosed_index is not None) == lanes
        states[lanes] = {"u": sim.state.velocities(), "drho0": sim.state.drho0.numpy()}
    for key, ref in states[False].items():
        scale = np.abs(ref).max()
        assert scale > 0.0, key
        if wp.get_device(device).is_cpu:
            assert states[True][key].tobytes() == ref.tobytes(), key
        else:
            np.testing.assert_allclose(states[True][key], ref, rtol=0.0, atol=1e-10 * scale, err_msg=key)
