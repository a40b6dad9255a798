"""What limits the batched step map's throughput (compass gait): timing experiments.

    python experiments/benchmarks/profile.py [--ns 1 1000 10000] [--json PATH]

For each batch size N (states z* + 0.01 N(0, 1), tsit5, rtol 1e-10, atol 1e-12):

1. ``step``: the whole ``jit(vmap(step))``, with the solver steps of the mean lane
   and of the slowest one (a vmapped while loop runs until its slowest lane ends);
2. ``rhs``: the domain's vector field alone, ``vmap``-ed over N, evaluated in a
   ``fori_loop`` (dependent evaluations, so nothing is hoisted): cost per lane and
   evaluation, and that times 6 evaluations per Tsit5 step times the slowest lane's
   steps: the share of the step map spent in the vector field;
3. ``noevent``: ``diffeqsolve`` of the same domain from the same post-reset states
   to the event times ``step`` found, same controller, no events: what the event
   machinery (conditions at every step, the root find, the masks) adds;
4. ``fixed``: the same with a constant step (``ConstantStepSize``, the mean lane's
   number of steps, ``max_steps`` exactly that): no step-size control, no rejected
   steps, every lane the same length: the while loop's floor;
5. per-iteration cost of the loop at N = 1 (overhead of executing the loop body
   op by op) and HLO size of the step;
6. each of these as shipped (the small solves written out, ``jaxwalk.linalg``) and
   with ``jnp.linalg.solve`` in their place (:func:`lapack_solves`, the core before
   them), and a micro-benchmark of 1000 batched 2x2 solves each way.

Pinned to one core like throughput.py (``--cores all`` not to).
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":  # before JAX creates its thread pool
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import _pin

    _pin.pin()

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
from pathlib import Path  # noqa: E402

import diffrax as dfx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import throughput as tp  # noqa: E402

import jaxwalk as jw  # noqa: E402
from jaxwalk import linalg  # noqa: E402


def best(fn, *args, repeats=3):
    return tp.time_compiled(fn, *args, repeats=repeats)


def hlo_stats(compiled) -> dict:
    """Instructions in the optimised HLO, total and inside while bodies."""
    text = compiled.as_text()
    comps = re.split(r"\n(?=\S)", text)
    total = sum(len([l for l in c.splitlines()[1:] if "=" in l]) for c in comps)
    whiles = len(re.findall(r" while\(", text))
    fusions = len(re.findall(r" fusion\(", text))
    return {"instructions": total, "while_loops": whiles, "fusion_calls": fusions, "chars": len(text)}


@contextlib.contextmanager
def lapack_solves():
    """jaxwalk's small solves (``jaxwalk.linalg``) replaced by ``jnp.linalg.solve``,
    LAPACK getrf/trsm per matrix on CPU: the core before the solves were written out.
    They are read at trace time, and a domain's closed loop is one jitted function
    traced once (``hybrid.closed_loop``): JAX's caches are cleared on the way in and
    out, or one variant would run the other's traces."""
    saved = linalg.spd_solve, linalg.solve
    jax.clear_caches()
    linalg.spd_solve = linalg.solve = jnp.linalg.solve
    try:
        yield
    finally:
        linalg.spd_solve, linalg.solve = saved
        jax.clear_caches()


def solve_microbench(n: int = 1000, k: int = 2000) -> dict:
    """A batch of ``n`` 2x2 solves, ``k`` dependent ones in a ``fori_loop``:
    ``jnp.linalg.solve`` (LAPACK getrf + trsm per matrix on CPU) against
    ``jaxwalk.linalg.solve`` and ``spd_solve`` (written out) and against doing
    nothing; us per batched solve."""
    X = jax.random.normal(jax.random.PRNGKey(0), (n, 2, 2))
    A = jnp.einsum("nij,nkj->nik", X, X) + 3 * jnp.eye(2)  # symmetric positive definite
    b = jnp.ones((n, 2))

    def per_call(f):
        g = jax.jit(lambda b: jax.lax.fori_loop(0, k, lambda i, y: y + 1e-9 * f(A, y), b))
        c = g.lower(b).compile()
        t, _ = best(c, b)
        return 1e6 * t / k

    return {"n": n,
            "lapack_us": per_call(lambda A, y: jnp.linalg.solve(A, y[..., None])[..., 0]),
            "unrolled_us": per_call(jax.vmap(linalg.solve)),
            "cholesky_us": per_call(jax.vmap(linalg.spd_solve)),
            "none_us": per_call(lambda A, y: y)}


def profile_one(model, p, solver, z, n: int, repeats: int = 3) -> dict:
    d = model.domains[0]
    r = {"n": n}
    zs = tp.perturbed(z, n, 0.01)
    f = tp.batched_step(model, p, solver)
    c = f.lower(zs).compile()
    r["hlo_step"] = hlo_stats(c)
    t_step, (z1, info) = best(c, zs, repeats=repeats)
    steps = np.asarray(info.num_steps)[:, 0]
    r.update(step_s=t_step, steps_mean=float(steps.mean()), steps_max=int(steps.max()),
             us_per_state=1e6 * t_step / n, us_per_lane_iteration=1e6 * t_step / (n * steps.max()))
    r["_z1"] = np.asarray(z1)
    # 2. the vector field alone
    x0 = jax.vmap(lambda z_: model.domains[-1].reset(model.section.embed(z_, p), p))(zs)
    entry = jax.vmap(lambda x: d.entry(jnp.asarray(0.0), x, p))(x0)
    k = 2000
    vf = jax.vmap(lambda x, e: d.vector_field(0.0, x, e, p))
    loop = jax.jit(lambda x, e: jax.lax.fori_loop(0, k, lambda i, y: y + 1e-9 * vf(y, e), x))
    lc = loop.lower(x0, entry).compile()
    t_rhs, _ = best(lc, x0, entry, repeats=repeats)
    per_eval = t_rhs / k
    r.update(rhs_s_per_eval=per_eval, rhs_us_per_lane_eval=1e6 * per_eval / n,
             rhs_share=6 * steps.max() * per_eval / t_step)
    # 3. no events: integrate to the times the events were found at
    t1 = jnp.asarray(np.asarray(info.durations)[:, 0])
    ne = jax.jit(jax.vmap(lambda x, t1, e: _solve(d, p, solver, x, t1, e, None)))
    nc = ne.lower(x0, t1, entry).compile()
    t_ne, _ = best(nc, x0, t1, entry, repeats=repeats)
    r.update(noevent_s=t_ne, event_share=1 - t_ne / t_step)
    # 4. constant steps, every lane the same number: the loop with no control
    m = int(round(steps.mean()))
    fx = jax.jit(jax.vmap(lambda x, t1, e: _solve(d, p, solver, x, t1, e, m)))
    fc = fx.lower(x0, t1, entry).compile()
    t_fx, _ = best(fc, x0, t1, entry, repeats=repeats)
    r.update(fixed_steps=m, fixed_s=t_fx, fixed_us_per_lane_iteration=1e6 * t_fx / (n * m),
             fixed_rhs_share=6 * m * per_eval / t_fx)
    return r


def report(r, label):
    print(f"[{label}] N = {r['n']:6d}: step {r['step_s']:.4f} s = {r['us_per_state']:.1f} us/state "
          f"(solver steps mean {r['steps_mean']:.0f}, slowest lane {r['steps_max']}: "
          f"x{r['steps_max'] / r['steps_mean']:.2f}); {r['us_per_lane_iteration']:.2f} us per lane "
          f"per loop iteration", flush=True)
    print(f"    vector field alone: {r['rhs_us_per_lane_eval']:.3f} us per lane-evaluation; "
          f"6 x {r['steps_max']} of them = {100 * r['rhs_share']:.0f}% of the step", flush=True)
    print(f"    no events (same end times, same controller): {r['noevent_s']:.4f} s: events "
          f"{100 * r['event_share']:.0f}% of the step", flush=True)
    print(f"    constant step ({r['fixed_steps']} steps, no control, no events, equal lanes): "
          f"{r['fixed_s']:.4f} s = {r['fixed_us_per_lane_iteration']:.2f} us per lane-iteration, "
          f"vector field {100 * r['fixed_rhs_share']:.0f}% of it", flush=True)
    print(f"    HLO of the step: {r['hlo_step']}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--ns", type=int, nargs="+", default=[1, 1000, 10000])
    ap.add_argument("--cores", choices=("one", "all"), default="one")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    solver = jw.Solver()
    model, p, z = tp.compass_setup(solver, z=tp.COMPASS_Z)
    mb = solve_microbench()
    print(f"{mb['n']} 2x2 solves (vmapped, in a fori_loop): jnp.linalg.solve {mb['lapack_us']:.1f} us, "
          f"jaxwalk.linalg.solve {mb['unrolled_us']:.1f} us, spd_solve {mb['cholesky_us']:.1f} us, "
          f"loop alone {mb['none_us']:.1f} us", flush=True)
    out = {"solve_microbench": mb}
    for n in args.ns:
        with lapack_solves():
            a = profile_one(model, p, solver, z, n)
        report(a, "jnp.linalg.solve (before)")
        b = profile_one(model, p, solver, z, n)
        report(b, "written-out solves (as shipped)")
        diff = float(np.max(np.abs(a.pop("_z1") - b.pop("_z1"))))
        print(f"    shipped / before: x{a['step_s'] / b['step_s']:.2f} faster, "
              f"max |z' difference| {diff:.1e}", flush=True)
        out[n] = {"lapack": a, "shipped": b, "speedup": a["step_s"] / b["step_s"], "max_diff": diff}
    if args.json:
        args.json.write_text(json.dumps({str(k): v for k, v in out.items()}, indent=1))
    return out


def _solve(d, p, solver, x, t1, e, m):
    """One domain from 0 to ``t1``, no events: adaptive (``m`` None) or ``m`` equal steps."""
    term = dfx.ODETerm(lambda t, y, a: d.vector_field(t, y, a, p))
    if m is None:
        ctrl, dt0, max_steps = jw.simulate.controller(solver), None, solver.max_steps
    else:
        ctrl, dt0, max_steps = dfx.ConstantStepSize(), t1 / m, m + 1
    sol = dfx.diffeqsolve(term, jw.simulate.METHODS[solver.method](), 0.0, t1, dt0, x, e,
                          saveat=dfx.SaveAt(t1=True), stepsize_controller=ctrl,
                          max_steps=max_steps, adjoint=dfx.ForwardMode(), throw=False)
    return sol.ys[-1]


if __name__ == "__main__":
    main()
