"""The cost of one vector-field evaluation and of one evaluation of the event
conditions (guard and failures, as diffrax evaluates them after every solver step)
of one mode of a config's model, per lane, at N = 1, 100, 1000 (each a fori_loop of
500 calls inside one program, best of 5; "empty" is the loop alone).

    python experiments/benchmarks/evaluation_cost.py CONFIG [MODE]

(docs/performance.md, "An Adams solver": what bounds a solver that spends fewer
evaluations per step.)
"""

import sys, time
import numpy as np
import jax, jax.numpy as jnp
import jaxwalk as jw
from jaxwalk import config, simulate
cfg = config.load(sys.argv[1])
model, p, z = cfg.model, cfg.params, cfg.initial
solver = cfg.solver
modes = model.table
z1, info = jax.jit(lambda z: jw.step(model, z, p, solver))(z)
D = int(sys.argv[2]) if len(sys.argv) > 2 else 4
x0, t0 = info.x_entry[D], info.t_entry[D]
L = 500
def setup(d, x):
    memory, (g0, f0) = modes.enter(d, t0, x, p)
    scales = jnp.maximum(1.0, jnp.abs(jnp.concatenate([g0, f0])))
    return (modes, d, memory, p, scales, t0, solver.arm_time)
def loop_vf(d, x):
    args = setup(d, x)
    return jax.lax.fori_loop(0, L, lambda i, y: y + 1e-12 * simulate._term(t0, y, args), x)
def loop_ev(d, x):
    args = setup(d, x)
    g = simulate._root_derivative_only(simulate._guard)
    def body(i, c):
        y, acc = c
        a = g(t0, y, args); b = simulate._failed(t0, y, args)
        return y * (1 + 1e-16 * a), acc + b
    return jax.lax.fori_loop(0, L, body, (x, False))
def loop_none(d, x):
    args = setup(d, x)
    return jax.lax.fori_loop(0, L, lambda i, y: y * (1 + 1e-16), x)
for n in (1, 100, 1000):
    xs = x0 + 1e-6 * jax.random.normal(jax.random.PRNGKey(0), (n,) + x0.shape)
    for name, fn in (("vf", loop_vf), ("events", loop_ev), ("empty", loop_none)):
        f = jax.jit(jax.vmap(fn, in_axes=(None, 0)))
        d = jnp.asarray(D)
        jax.block_until_ready(f(d, xs))
        best = np.inf
        for _ in range(5):
            t = time.perf_counter(); jax.block_until_ready(f(d, xs)); best = min(best, time.perf_counter() - t)
        print(f"mode {D} N={n:5d} {name:7s}: {best / L * 1e6 / n:8.3f} us per lane-evaluation ({best / L * 1e6:8.2f} us per batched call)", flush=True)
