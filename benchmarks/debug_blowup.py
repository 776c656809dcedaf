"""Find the kernel where a run first produces a non-finite value.

Runs a scene to ``--from-step`` (CUDA graph), then single steps without the graph, checking the particle state
after each; at the first step with a non-finite value it restores the state before that step and runs it again
with every solver launch checked: it prints the first kernel whose arrays hold a non-finite value, the array,
how many entries, the first indices and (for particle arrays) their lattice positions, and the swimmer's state.

    python benchmarks/debug_blowup.py --device cuda:0 --scene swimmer-3d --set domain.cells=[264,176,176] \
        --from-step 1505 --steps 20
"""

import argparse

import numpy as np
import warp as wp

import warp_rsph as wr
from warp_rsph.guard import nonfinite_entries
from warp_rsph.scene import parse_override


def watched(sim) -> dict:
    """The arrays checked after each single step: every carried array (the particle state, the bodies' state)."""
    return sim.carried_arrays()


def step_summary(sim) -> str:
    """max |u| and, for a swimmer, its frame acceleration, stage rates and force: to tell a runaway of the body
    equations (growing frame_a / ku from step to step) from a local one."""
    u = sim.state.u.numpy()
    out = f"max |u| {np.sqrt((u.astype(np.float64) ** 2).sum(axis=1)).max():.4g}"
    sw = getattr(sim.solver.bodies, "swimmer", None) if sim.solver.bodies is not None else None
    if sw is not None:
        s = sw.state.numpy()[0]
        out += (f", frame_a {float(s['frame_a']):.4g}, frame_u {float(s['frame_u']):.4g}, ku {np.round(s['ku'], 5)}, "
                f"kw {float(s['kw']):.4g}, force {np.round(s['force'], 5)}, torque {float(s['torque']):.4g}")
    return out


def max_speed(sim) -> float:
    u = sim.state.u.numpy().astype(np.float64)
    return float(np.sqrt((u**2).sum(axis=1)).max())


def describe_particle(sim, i: int) -> str:
    st = sim.state
    cells = tuple(st.lattice.cells)
    ijk = np.unravel_index(int(i), cells[::-1])[::-1]
    x = [st.lattice.origin[a] + ijk[a] * st.lattice.h for a in range(len(cells))]
    out = f"particle {i}: node {tuple(int(c) for c in ijk)}, x = {tuple(round(float(c), 4) for c in x)}"
    b = sim.solver.bodies
    if b is not None:
        out += f", phi {float(b.phi.numpy()[i]):.4g} (h = {st.lattice.h:.4g}), inside {int(b.inside.numpy()[i])}"
    return out


def trace_spike(sim) -> None:
    """Re-run the step with every launch followed by the largest norms of the velocity-like particle arrays."""
    sv, st = sim.solver, sim.state
    arrays = {"u": st.u, "dudt": sv.dudt, "u0": sv.u0, "acc_u": sv.acc_u}
    arrays = {k: a for k, a in arrays.items() if a.size == st.count}

    def norms():
        out = {}
        for k, a in arrays.items():
            v = np.sqrt((a.numpy().astype(np.float64) ** 2).sum(axis=1))
            out[k] = (float(v.max()), int(v.argmax()))
        return out

    last = norms()
    launch = sv.launch
    count = [0]

    def traced(kernel, *, dim, inputs, outputs=None, _launch=launch):
        _launch(kernel, dim=dim, inputs=inputs, outputs=outputs)
        wp.synchronize_device(sim.device)
        count[0] += 1
        now = norms()
        for k, (v, i) in now.items():
            if v > 1.2 * last[k][0] + 1e-12 and v > 0.5:
                print(f"  launch {count[0]} {getattr(kernel, 'key', kernel)}: max |{k}| {last[k][0]:.4g} -> {v:.4g} "
                      f"at {describe_particle(sim, i)}")
        last.update(now)

    sv.launch = traced
    sim.step(1)
    sv.launch = launch
    u = st.u.numpy().astype(np.float64)
    v = np.sqrt((u**2).sum(axis=1))
    print(f"after the step: {step_summary(sim)}")
    for i in np.argsort(v)[::-1][:6]:
        print(f"  |u| {v[i]:.4g}: {describe_particle(sim, i)}")
    if getattr(sv.bodies, "swimmer", None) is not None:
        sw = sv.bodies.swimmer
        for name in ("center", "mid_x"):
            a = getattr(sw, name, None) or getattr(sv.bodies, name, None)
            if a is not None:
                print(f"  swimmer {name}:", np.round(a.numpy()[[0, -1]], 4).tolist())


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", required=True)
    p.add_argument("--device", default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--precision", default=None)
    p.add_argument("--from-step", type=int, required=True)
    p.add_argument("--steps", type=int, default=20, help="single steps to try after --from-step")
    p.add_argument("--spike", type=float, default=None, help="also treat a step whose max |u| exceeds this as the "
                   "failing one; its re-run then prints every launch after which the largest |u|, |dudt| or stage "
                   "velocity grew by more than 20%%, and the fastest particle's place relative to the body")
    p.add_argument("--inject-nan", type=int, default=None, help="(self-test) a NaN density at this particle "
                   "before the first single step: the first kernel reading it is reported")
    args = p.parse_args()
    scene = wr.load_scene(args.scene)
    overrides = dict(parse_override(s) for s in args.set)
    if overrides:
        scene = scene.replace(**overrides)
    sim = wr.Simulation(scene, device=args.device, precision=args.precision)
    sim.step(args.from_step)
    print(f"at step {sim.step_count} (t = {sim.time:.6g}); single steps now", flush=True)
    sim.use_graph = False
    sv = sim.solver
    st = sim.state
    if args.inject_nan is not None:
        d = st.drho0.numpy()
        d[args.inject_nan] = np.nan
        st.drho0.assign(d)
    for _ in range(args.steps):
        saved = sim._snapshot()
        sim.step(1)
        print(f"step {sim.step_count} (t = {sim.time:.6g}): {step_summary(sim)}", flush=True)
        bad = {name: nonfinite_entries(a) for name, a in watched(sim).items()}
        spiked = args.spike is not None and max_speed(sim) > args.spike
        if not any(len(b) for b in bad.values()) and not spiked:
            continue
        print(f"step {sim.step_count}: non-finite " + ", ".join(f"{k} {len(v)}" for k, v in bad.items() if len(v))
              + (f"; max |u| above {args.spike}" if spiked else ""))
        sim._restore(saved)
        sim.step_count -= 1
        launch = sv.launch
        found = []
        if spiked:
            trace_spike(sim)
            return

        def checked(kernel, *, dim, inputs, outputs=None, _launch=launch, found=found):
            _launch(kernel, dim=dim, inputs=inputs, outputs=outputs)
            if found:
                return
            wp.synchronize_device(sim.device)
            for k, a in enumerate(list(inputs) + list(outputs or [])):
                if isinstance(a, wp.array) and a.size:
                    idx = nonfinite_entries(a)
                    if len(idx):
                        found.append(kernel)
                        name = getattr(kernel, "key", str(kernel))
                        print(f"first non-finite after kernel {name}: argument {k} (shape {a.shape}, "
                              f"{a.dtype.__name__}): {len(idx)} entries, first {idx[:8].tolist()}")
                        if a.shape[0] == st.count:
                            cells = tuple(st.lattice.cells)
                            for i in idx[:4]:
                                ijk = np.unravel_index(int(i), cells[::-1])[::-1]
                                x = [st.lattice.origin[a] + ijk[a] * st.lattice.h for a in range(len(cells))]
                                print(f"   particle {i}: node {tuple(int(c) for c in ijk)}, x = "
                                      f"{tuple(round(float(c), 4) for c in x)}")
                        else:
                            print("   values:", a.numpy()[idx[:4]])
                        return

        sv.launch = checked
        sim.step(1)
        sv.launch = launch
        if not found:
            print("no solver launch produced it: a launch outside Solver.launch (bodies.py force kernel, rigid.py)")
        if sv.bodies is not None and getattr(sv.bodies, "swimmer", None) is not None:
            print("swimmer state:", sv.bodies.swimmer.state.numpy())
        return
    print(f"no non-finite value up to step {sim.step_count}")


if __name__ == "__main__":
    main()
