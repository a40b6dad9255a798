"""The cost of one vector-field evaluation and of one evaluation of the event
conditions (guard and failures, as diffrax evaluates them after every solver step)
of one mode of a config's model, per lane, at N = 1, 100, 1000 (each a fori_loop of
500 calls inside one program, best of 5; "empty" is the loop alone).

    python experiments/benchmarks/evaluation_cost.py CONFIG [MODE]

(docs/performance.md, "An Adams solver": what bounds a solver that spends fewer
evaluations per step.) :func:`per_lane_us` is the measurement, for other benchmarks
(``contacts.py``) to call.
"""

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxwalk as jw
from jaxwalk import checks, config, simulate

KINDS = ("vf", "events", "conditions", "empty")


def per_lane_us(modes, d, t0, x0, p, arm_time, n: int | None, kinds=KINDS, calls: int = 500, runs: int = 5) -> dict:
    """``{kind: microseconds per lane-evaluation}`` in mode ``d`` at ``n`` states
    ``x0 + 1e-6 N(0, 1)`` under ``vmap`` (``None``: at ``x0`` alone, no ``vmap``;
    ``x0`` padded, ``(2n,)``): ``vf`` the vector field, ``events``
    the guard's and the failures' conditions as the flow's event evaluates them,
    ``conditions`` the table's ``conditions`` alone, ``empty`` the loop; each from
    ``calls`` dependent evaluations in one ``fori_loop``, best of ``runs``."""

    def setup(d, x):
        memory, (g0, f0) = modes.enter(d, t0, x, p)
        scales = jnp.maximum(1.0, jnp.abs(jnp.concatenate([g0, f0])))
        return (modes, d, memory, p, scales, t0, arm_time)

    def loop_vf(d, x):
        args = setup(d, x)
        return jax.lax.fori_loop(0, calls, lambda i, y: y + 1e-12 * simulate._term(t0, y, args), x)

    def loop_events(d, x):
        args = setup(d, x)
        g = checks.root_derivative_only(checks.guard)

        def body(i, c):
            y, acc = c
            return y * (1 + 1e-16 * g(t0, y, args)), acc + checks.failed(t0, y, args)
        return jax.lax.fori_loop(0, calls, body, (x, False))

    def loop_conditions(d, x):
        args = setup(d, x)
        cond = lambda y: jnp.sum(modes.conditions(d, t0, y, args[2], p)[0])  # noqa: E731
        return jax.lax.fori_loop(0, calls, lambda i, y: y * (1 + 1e-300 * cond(y)), x)

    def loop_empty(d, x):
        setup(d, x)
        return jax.lax.fori_loop(0, calls, lambda i, y: y * (1 + 1e-16), x)

    loops = {"vf": loop_vf, "events": loop_events, "conditions": loop_conditions, "empty": loop_empty}
    xs = x0 if n is None else x0 + 1e-6 * jax.random.normal(jax.random.PRNGKey(0), (n,) + x0.shape)
    d = jnp.asarray(d)
    out = {}
    for kind in kinds:
        f = jax.jit(loops[kind] if n is None else jax.vmap(loops[kind], in_axes=(None, 0)))
        jax.block_until_ready(f(d, xs))
        best = np.inf
        for _ in range(runs):
            t = time.perf_counter()
            jax.block_until_ready(f(d, xs))
            best = min(best, time.perf_counter() - t)
        out[kind] = best / calls * 1e6 / (n or 1)
    return out


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    cfg = config.load(argv[0])
    model, p, solver = cfg.model, cfg.params, cfg.solver
    _, info = jax.jit(lambda z: jw.step(model, z, p, solver))(cfg.initial)
    D = int(argv[1]) if len(argv) > 1 else 4
    x0, t0 = info.x_entry[D], info.t_entry[D]
    for n in (1, 100, 1000):
        us = per_lane_us(model.table, D, t0, x0, p, solver.arm_time, n, kinds=("vf", "events", "empty"))
        for kind, v in us.items():
            print(f"mode {D} N={n:5d} {kind:7s}: {v:8.3f} us per lane-evaluation ({v * n:8.2f} us per batched call)",
                  flush=True)


if __name__ == "__main__":
    main()
