"""Throughput of jaxwalk's batched step map against the same step map in SciPy.

    python experiments/benchmarks/throughput.py [--quick] [--json PATH]

Prints, in one run on one machine:

(a) step maps per second of ``jax.jit(jax.vmap(step))`` over N states perturbed
    around the compass gait's fixed point, N = 1, 100, 1000, 10000 (compile time
    reported apart from run time);
(b) the same step map the way a SciPy user would write it: ``solve_ivp`` (RK45)
    with terminal events (the domain's guard and failures, armed as jaxwalk arms
    them, crossing downwards), one initial state at a time, the same rtol/atol, the
    right-hand side the domain's own ``vector_field`` jit-compiled for one state and
    called from SciPy, the reset applied between domains; checked against
    jaxwalk's step, and the per-call Python/JAX dispatch cost measured;
(c) the ratio of per-initial-state throughput (JAX at the largest N / SciPy);
(d) the cost of ``jax.jacfwd`` of the step map (compile, run) relative to one step;
(e) peak memory (``ru_maxrss``; JAX device memory stats where the backend has them;
    XLA's own buffer sizes for each compiled batch);
(f) explicit against implicit diffrax solvers (tsit5, dopri5, kvaerno5) at equal
    accuracy: the step map's error against a dopri8 rtol 1e-13 reference (and a
    tsit5 one where it is affordable), for a few tolerances, with times.

The biped with knees and feet (``models.knees_feet``, gamma = 0.065) joins (f) and
gets a small-N throughput point (JAX and SciPy) unless ``--quick``. Its step takes
about a minute to compile on a 2-core CPU, so the full run is mostly compiling.

By default the process is pinned to one CPU core before JAX starts (``--cores all``
to leave it free): on a 2-core machine shared with other work, XLA's intra-op
thread pool waits on a descheduled thread at every large op, which made batches
of >= 800 states 10-20x slower (see README). SciPy is single-threaded anyway, so
the pinned figures compare one core with one core.

The last line printed is ``ratio_vs_scipy: X`` (X at the largest N run).
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":  # before JAX creates its thread pool
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import _pin

    _pin.pin()

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.flatten_util import ravel_pytree  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import jaxwalk as jw  # noqa: E402
from jaxwalk import config  # noqa: E402
from jaxwalk.analysis import find_gait  # noqa: E402
from jaxwalk.models import compass  # noqa: E402
from jaxwalk.status import CODE, OK, STATUSES  # noqa: E402


def _armed(f, i: int, sign: float, arm_time: float):
    """Event condition ``i`` of a domain as jaxwalk's flow arms it
    (:func:`jaxwalk.checks.arm`): ``f`` over its scale, less (a guard) or plus (a
    failure) a ramp of height 1 that decays to 0 over ``arm_time``, in seconds of
    ramp."""
    def cond(t, y, args, **kwargs):
        entry, p, scales = args
        ramp = jnp.maximum(0.0, 1.0 - (t - entry.t0) / arm_time)
        return arm_time * ((f(t, y, entry, p) / scales[i]) + sign * ramp)

    return cond

ROOT = Path(__file__).resolve().parents[2]
COMPASS_Z = (0.3233885580586446, 1.4942048971002782, 1.8056788689865295)  # find_gait's answer
BIPED_Z = (0.08277218353909878, -0.3719811356238787, -1.9396441588147142, 1.119800748019295,
           -0.19930445896214416, -9.411543038187304, -9.392650140932654)
AGREE_TOL = 1e-7  # |z'_scipy - z'_jaxwalk|_inf allowed at rtol 1e-10 (both ~1e-9 from exact)


def log(*a):
    print(*a, flush=True)


# ---------------------------------------------------------------- models


def compass_setup(solver: jw.Solver, z=None):
    """(model, params, fixed point) of configs/compass.toml: the fixed point by
    ``find_gait`` from ``compass.GUESS``, or ``z`` as given (tests, profiling)."""
    cfg = config.load(ROOT / "configs" / "compass.toml")
    if z is not None:
        return cfg.model, cfg.params, jnp.asarray(z, float)
    z0 = jnp.array([compass.GUESS[c] for c in cfg.model.section.coordinates])
    g = find_gait(cfg.model, z0, cfg.params, jw.Solver(rtol=1e-12, atol=1e-13))
    assert int(g.status) == OK and float(g.residual) < 1e-9, (g.status, g.residual)
    return cfg.model, cfg.params, g.z


def biped_setup():
    from jaxwalk.models import knees_feet as kf

    return kf.MODEL, kf.Params(gamma=0.065), jnp.array(BIPED_Z)


def perturbed(z, n: int, scale: float, seed: int = 0):
    """``n`` states: the fixed point first, then ``z + scale * N(0, 1)``."""
    dz = scale * jax.random.normal(jax.random.PRNGKey(seed), (n, z.shape[0]))
    return (z + dz.at[0].set(0.0)).astype(float)


def maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def device_memory():
    try:
        return jax.devices()[0].memory_stats()
    except Exception:  # noqa: BLE001 - not all backends implement it
        return None


# ---------------------------------------------------------------- (a) batched JAX


def batched_step(model, p, solver, chunk: int | None = None):
    """``jit(vmap(step))``; with ``chunk``, ``lax.map`` over chunks of that many
    states, each chunk vmapped (states in, states out, the same shapes)."""
    one = jax.vmap(lambda z: jw.step(model, z, p, solver))
    if chunk is None:
        return jax.jit(one)

    def chunked(zs):
        out = jax.lax.map(one, zs.reshape(-1, chunk, zs.shape[-1]))
        return jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), out)

    return jax.jit(chunked)


def time_compiled(fn, *args, repeats: int = 3, budget: float = 30.0):
    """Best wall time of ``repeats`` calls (fewer if over ``budget`` seconds)."""
    best, out, spent = np.inf, None, 0.0
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        dt = time.perf_counter() - t
        best, spent = min(best, dt), spent + dt
        if spent > budget:
            break
    return best, out


def jax_throughput(model, p, solver, zs, repeats: int = 3, chunk: int | None = None) -> dict:
    """Compile (trace + lower, XLA compile) and run ``vmap(step)`` on ``zs``."""
    f = batched_step(model, p, solver, chunk)
    t = time.perf_counter()
    lowered = f.lower(zs)
    t_lower = time.perf_counter() - t
    t = time.perf_counter()
    compiled = lowered.compile()
    t_compile = time.perf_counter() - t
    run, (z1, info) = time_compiled(compiled, zs, repeats=repeats)
    n = zs.shape[0]
    status = np.asarray(info.status)
    steps = np.asarray(info.num_steps).sum(axis=-1)
    mem = {}
    try:
        ma = compiled.memory_analysis()
        mem = {k: int(getattr(ma, k)) for k in ("argument_size_in_bytes", "output_size_in_bytes",
                                                 "temp_size_in_bytes", "generated_code_size_in_bytes")}
    except Exception:  # noqa: BLE001
        pass
    return {
        "n": n,
        "chunk": chunk,
        "trace_lower_s": t_lower,
        "compile_s": t_compile,
        "run_s": run,
        "steps_per_s": n / run,
        "us_per_state": 1e6 * run / n,
        "statuses": {STATUSES[c]: int((status == c).sum()) for c in np.unique(status)},
        "solver_steps_mean": float(steps.mean()),
        "solver_steps_max": int(steps.max()),
        "evaluations_mean": (None if EVALS_PER_STEP.get(solver.method) is None else
                             float(np.mean([evaluations(solver.method, v) for v in np.asarray(info.num_steps)]))),
        "xla_memory": mem,
        "maxrss_mb": maxrss_mb(),
        "_z1": np.asarray(z1),
        "_status": status,
    }


# ---------------------------------------------------------------- (b) SciPy


class _Counted:
    """A jitted function of ``(t, y, flat_args)`` called from SciPy with NumPy
    arrays; counts calls and the time spent inside them."""

    def __init__(self, fn):
        self.fn = jax.jit(fn)
        self.calls, self.time = 0, 0.0

    def __call__(self, t, y, a):
        s = time.perf_counter()
        out = np.asarray(self.fn(t, y, a))
        self.time += time.perf_counter() - s
        self.calls += 1
        return out


class ScipyStep:
    """The step map ``z -> z'`` with ``solve_ivp``: per domain, the entry (and the
    condition scales jaxwalk uses) from JAX, then RK45 with terminal events, then
    the reset. Statuses follow jaxwalk's: the guard firing is ``ok``, a failure its
    name, the end of ``max_duration`` ``time_limit``, a solver error
    ``solver_failed``; failures violated at entry are caught as jaxwalk does."""

    def __init__(self, model, p, solver: jw.Solver, method: str = "RK45"):
        self.model, self.p, self.solver, self.method = model, p, solver, method
        p = jax.tree.map(jnp.asarray, p)
        self.p = p
        z_like = jnp.zeros(len(model.section.coordinates))
        self.embed = jax.jit(lambda z: model.domains[-1].reset(model.section.embed(z, p), p))
        self.project = jax.jit(lambda x: model.section.project(x, p))
        self.domains = []
        x = self.embed(z_like)
        for d in model.domains:
            fns = (d.guard,) + tuple(f for _, f in d.failures)
            entry = d.entry(jnp.asarray(0.0), x, p)
            flat, unravel = ravel_pytree((entry, jnp.ones(len(fns))))

            def prepare(t0, x0, d=d, fns=fns):
                entry = d.entry(t0, x0, p)
                vals = jnp.stack([f(t0, x0, entry, p) for f in fns])
                scales = jnp.maximum(1.0, jnp.abs(vals))
                scales = jnp.where(jnp.isfinite(scales), scales, 1.0)
                return ravel_pytree((entry, scales))[0], vals

            def rhs(t, y, a, d=d, unravel=unravel):
                entry, _ = unravel(a)
                return d.vector_field(t, y, entry, p)

            def make_event(i, f, unravel=unravel):
                cond = _armed(f, i, -1.0 if i == 0 else +1.0, solver.arm_time)
                return lambda t, y, a: cond(t, y, (unravel(a)[0], p, unravel(a)[1]))

            events = [_Counted(make_event(i, f)) for i, f in enumerate(fns)]
            late = jax.jit(lambda t, y, a, d=d, unravel=unravel: jnp.stack(
                [f(t, y, unravel(a)[0], p) for _, f in d.failures] or [jnp.inf]))
            self.domains.append(dict(domain=d, prepare=jax.jit(prepare), rhs=_Counted(rhs),
                                     events=events, late=late, names=[n for n, _ in d.failures],
                                     reset=jax.jit(lambda x, d=d: d.reset(x, p))))
            x = self.domains[-1]["reset"](x) if len(self.domains) < len(model.domains) else x
        self.nfev = 0

    def __call__(self, z):
        """``(z' (s,), status code, stats dict)``; on failure ``z' = z``."""
        z = np.asarray(z, float)
        x = np.asarray(self.embed(z))
        t, tol, status = 0.0, self.solver.failure_tol, OK
        nfev = nsteps = 0
        for k, dd in enumerate(self.domains):
            d = dd["domain"]
            flat, vals = (np.asarray(v) for v in dd["prepare"](jnp.asarray(t), x))
            # entry checks, as jaxwalk's flow: a failure already violated, then the guard
            for name, v in zip(dd["names"], vals[1:]):
                if v < -tol:
                    status = CODE[name]
                    break
            else:
                if vals[0] < -tol:
                    status = CODE["guard_order"]
            if status != OK:
                break
            evs = []
            for ev in dd["events"]:
                fn = (lambda t_, y_, ev=ev: ev(t_, y_, flat))
                fn.terminal, fn.direction = True, -1.0
                evs.append(fn)
            rhs = dd["rhs"]
            sol = solve_ivp(lambda t_, y_: rhs(t_, y_, flat), (t, t + d.max_duration), x,
                            method=self.method, rtol=self.solver.rtol, atol=self.solver.atol,
                            events=evs)
            nfev += sol.nfev
            nsteps += sol.t.shape[0] - 1
            if sol.status == -1:
                status = CODE["solver_failed"]
                break
            if sol.status == 0:
                status = CODE["time_limit"]
                break
            fired = [i for i, te in enumerate(sol.t_events) if te.size]
            i = min(fired, key=lambda i: sol.t_events[i][0])
            t, x = float(sol.t_events[i][0]), sol.y_events[i][0]
            if i > 0:
                status = CODE[dd["names"][i - 1]]
                break
            late = np.asarray(dd["late"](t, x, flat))
            bad = np.nonzero(late < -tol)[0]
            if bad.size:
                status = CODE[dd["names"][bad[0]]]
                break
            if not np.all(np.isfinite(x)):
                status = CODE["nonfinite"]
                break
            if k < len(self.domains) - 1:
                x = np.asarray(dd["reset"](x))
        self.nfev += nfev
        z1 = np.asarray(self.project(x)) if status == OK else z
        return z1, status, {"nfev": nfev, "steps": nsteps}

    def calls(self):
        """Calls into JAX from SciPy and the time spent inside them."""
        n = sum(dd["rhs"].calls for dd in self.domains)
        ne = sum(e.calls for dd in self.domains for e in dd["events"])
        tr = sum(dd["rhs"].time for dd in self.domains)
        te = sum(e.time for dd in self.domains for e in dd["events"])
        return {"rhs_calls": n, "event_calls": ne, "rhs_time_s": tr, "event_time_s": te}

    def reset_counts(self):
        for dd in self.domains:
            for c in [dd["rhs"], *dd["events"]]:
                c.calls, c.time = 0, 0.0


def dispatch_cost(model, p, z, calls: int = 3000) -> dict:
    """One jitted RHS call from Python (NumPy in, NumPy out) against the cost of the
    same evaluation inside XLA (a ``fori_loop`` of dependent evaluations)."""
    d = model.domains[0]
    p = jax.tree.map(jnp.asarray, p)
    x0 = model.domains[-1].reset(model.section.embed(jnp.asarray(z), p), p)
    entry = d.entry(jnp.asarray(0.0), x0, p)
    f = jax.jit(lambda t, y: d.vector_field(t, y, entry, p))
    y = np.asarray(x0)
    np.asarray(f(0.0, y))
    s = time.perf_counter()
    for _ in range(calls):
        np.asarray(f(0.0, y))
    per_call = (time.perf_counter() - s) / calls
    k = 20000
    loop = jax.jit(lambda y: jax.lax.fori_loop(0, k, lambda i, y: y + 1e-9 * f(0.0, y), y))
    jax.block_until_ready(loop(x0))
    s = time.perf_counter()
    jax.block_until_ready(loop(x0))
    inside = (time.perf_counter() - s) / k
    return {"per_call_us": 1e6 * per_call, "inside_xla_us": 1e6 * inside,
            "dispatch_us": 1e6 * (per_call - inside)}


def scipy_throughput(stepper: ScipyStep, zs) -> dict:
    stepper.reset_counts()
    stepper(zs[0])  # warm the jitted pieces (compiled in the constructor's shapes)
    stepper.reset_counts()
    out, status, nfev, nsteps = [], [], [], []
    t = time.perf_counter()
    for z in zs:
        z1, st, info = stepper(z)
        out.append(z1)
        status.append(st)
        nfev.append(info["nfev"])
        nsteps.append(info["steps"])
    run = time.perf_counter() - t
    n = len(zs)
    calls = stepper.calls()
    return {
        "n": n,
        "method": stepper.method,
        "run_s": run,
        "steps_per_s": n / run,
        "us_per_state": 1e6 * run / n,
        "nfev_mean": float(np.mean(nfev)),
        "solver_steps_mean": float(np.mean(nsteps)),
        "jax_call_fraction": (calls["rhs_time_s"] + calls["event_time_s"]) / run,
        **calls,
        "statuses": {STATUSES[c]: int(np.sum(np.array(status) == c)) for c in np.unique(status)},
        "_z1": np.array(out),
        "_status": np.array(status),
    }


def agreement(sp: dict, jx: dict) -> dict:
    """SciPy's step map against jaxwalk's on the same states."""
    n = sp["n"]
    zj, sj = jx["_z1"][:n], jx["_status"][:n]
    same = sp["_status"] == sj
    both_ok = same & (sj == OK)
    err = float(np.max(np.abs(sp["_z1"][both_ok] - zj[both_ok]))) if both_ok.any() else float("nan")
    return {"n": n, "status_equal": int(same.sum()), "max_abs_diff": err, "tol": AGREE_TOL,
            "agree": bool(same.all() and (not both_ok.any() or err <= AGREE_TOL))}


# ---------------------------------------------------------------- (d) jacfwd


def jacobian_cost(model, p, solver, z, zs=None) -> dict:
    """jit(jacfwd(P)) at one state, and vmap of it over ``zs``, against the step."""
    P = jw.step_map(model, p, solver)
    out = {}
    for name, f, arg in [("step", jax.jit(P), z), ("jacfwd", jax.jit(jax.jacfwd(P)), z)] + (
        [] if zs is None else [("step_batch", jax.jit(jax.vmap(P)), zs),
                               ("jacfwd_batch", jax.jit(jax.vmap(jax.jacfwd(P))), zs)]):
        t = time.perf_counter()
        c = f.lower(arg).compile()
        tc = time.perf_counter() - t
        run, _ = time_compiled(c, arg, repeats=5 if arg.ndim == 1 else 2)
        out[name] = {"compile_s": tc, "run_s": run}
    out["run_ratio"] = out["jacfwd"]["run_s"] / out["step"]["run_s"]
    out["compile_ratio"] = out["jacfwd"]["compile_s"] / out["step"]["compile_s"]
    if zs is not None:
        out["n_batch"] = int(zs.shape[0])
        out["batch_run_ratio"] = out["jacfwd_batch"]["run_s"] / out["step_batch"]["run_s"]
    out["maxrss_mb"] = maxrss_mb()
    return out


# ---------------------------------------------------------------- (f) solvers


# Vector-field evaluations per solver step, accepted or rejected (counted on a small
# ODE with a host callback in the field, tests/test_multistep.py for adams); every
# diffeqsolve adds one at its start (FSAL or the history's first value), a visit that
# does not happen (t1 = t0) included. Implicit kvaerno5 and bdf: Newton iterations vary.
EVALS_PER_STEP = {"tsit5": 6, "dopri5": 6, "dopri8": 13, "adams": 2, "kvaerno5": None, "bdf": None}


def evaluations(method: str, visit_steps) -> int | None:
    """Vector-field evaluations of one step map from its visits' solver steps ``(T,)``."""
    per = EVALS_PER_STEP.get(method)
    return None if per is None else int(len(visit_steps) + per * np.sum(visit_steps))


def solver_comparison(model, p, zs, runs, refs, repeats: int = 5) -> dict:
    """Error of ``P(z)`` (inf-norm over ``zs``) against the first reference, and
    the median over ``zs`` of the best of ``repeats`` times of one single-state step
    map, for each ``(method, rtol)`` of ``runs`` (atol = rtol / 100); ``refs`` are
    ``(method, rtol, atol)``. Each run also has the flat keys ``method``, ``rtol``,
    ``error``, ``ms_per_step``, ``steps`` (solver steps, accepted and rejected, of one
    step map, mean over ``zs``) and ``evaluations`` (of the vector field, the same)."""
    methods = list(dict.fromkeys(m for m, _ in runs))

    def run(solver):
        f = jax.jit(lambda z: jw.step(model, z, p, solver))
        t = time.perf_counter()
        c = f.lower(zs[0]).compile()
        tc = time.perf_counter() - t
        outs, times, steps, evals, status = [], [], [], [], []
        for z in zs:
            dt = np.inf
            for _ in range(1 + repeats):  # the first call warms up; the best of the others is timed
                s = time.perf_counter()
                z1, info = jax.block_until_ready(c(z))
                dt = min(dt, time.perf_counter() - s) if _ else dt
            outs.append(np.asarray(z1))
            times.append(dt)
            visit_steps = np.asarray(info.num_steps)
            steps.append(int(visit_steps.sum()))
            evals.append(evaluations(solver.method, visit_steps))
            status.append(int(info.status))
        return np.array(outs), {"compile_s": tc, "time_s": float(np.median(times)),
                                "solver_steps": float(np.mean(steps)),
                                "evaluations": None if None in evals else float(np.mean(evals)),
                                "statuses": [STATUSES[s] for s in status]}

    res = {"references": {}, "runs": []}
    ref_z = ref_status = None
    for method, rtol, atol in refs:
        z1, r = run(jw.Solver(method=method, rtol=rtol, atol=atol))
        if ref_z is None:
            ref_z, ref_status = z1, r["statuses"]
        r.update(method=method, rtol=rtol, atol=atol, diff_vs_first=float(np.max(np.abs(z1 - ref_z))))
        res["references"][f"{method}@{rtol:g}"] = r
        log(f"    reference {method:8s} rtol {rtol:.0e}: {r['time_s'] * 1e3:9.2f} ms/step, "
            f"{r['solver_steps']:8.0f} solver steps, compile {r['compile_s']:.1f} s, "
            f"|diff vs first ref| {r['diff_vs_first']:.1e}, ends {sorted(set(r['statuses']))}")
    for method, rtol in runs:
        z1, r = run(jw.Solver(method=method, rtol=rtol, atol=rtol / 100))
        # a step that ends otherwise than the reference's (a failure the loose solve
        # ran into, say) has no error to speak of: inf
        same = r["statuses"] == ref_status
        r.update(method=method, rtol=rtol, atol=rtol / 100,
                 error=float(np.max(np.abs(z1 - ref_z))) if same else float("inf"),
                 ms_per_step=r["time_s"] * 1e3, steps=r["solver_steps"])
        res["runs"].append(r)
        ev = "-" if r["evaluations"] is None else f"{r['evaluations']:.0f}"
        log(f"    {method:8s} rtol {rtol:.0e}: error {r['error']:.2e}, {r['time_s'] * 1e3:9.2f} ms/step, "
            f"{r['solver_steps']:8.0f} solver steps, {ev:>6s} evaluations, compile {r['compile_s']:.1f} s"
            + ("" if same else f"  (ends {r['statuses']}, reference {ref_status})"))
    # equal accuracy: the cheapest run of each method whose error is below each target
    res["equal_accuracy"] = {}
    for target in (1e-5, 1e-7, 1e-9):
        row = {}
        for method in methods:
            ok = [r for r in res["runs"] if r["method"] == method and r["error"] <= target]
            row[method] = min((r["time_s"] for r in ok), default=None)
        res["equal_accuracy"][f"{target:g}"] = row
        log(f"    error <= {target:.0e}: " + ", ".join(
            f"{m} {'-' if v is None else f'{v * 1e3:.2f} ms'}" for m, v in row.items()))
    res["maxrss_mb"] = maxrss_mb()
    res["_ref_z"] = ref_z
    return res


# ---------------------------------------------------------------- main


def _strip(obj):
    """Drop the private arrays (keys starting with '_') for JSON."""
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return obj


def ratio_line(ratio: float) -> str:
    return f"ratio_vs_scipy: {ratio:.1f}"


def _jax_line(head, r):
    return (f"  {head}: compile {r['trace_lower_s'] + r['compile_s']:6.1f} s "
            f"(trace+lower {r['trace_lower_s']:.1f}, XLA {r['compile_s']:.1f}), run {r['run_s']:8.3f} s, "
            f"{r['steps_per_s']:10.1f} step maps/s ({r['us_per_state']:9.1f} us/state), "
            f"solver steps mean {r['solver_steps_mean']:.0f} max {r['solver_steps_max']}, "
            f"{r['statuses']}, XLA temp {r['xla_memory'].get('temp_size_in_bytes', 0) / 2**20:.1f} MiB, "
            f"maxrss {r['maxrss_mb']:.0f} MB")


def run_throughput(label, model, p, solver, z, ns, scale, n_scipy, results, chunk=None, ref=None):
    """(a)-(c) for one model; ``ref``: a reference ``P(z)`` for the fixed point, to
    quote the error of the throughput runs' tolerance."""
    log(f"\n== {label}: batched JAX step map, jit(vmap(step)), {solver.method} rtol {solver.rtol:g} "
        f"atol {solver.atol:g}, states z* + {scale:g} N(0, 1)")
    jx = {}
    for n in ns:
        zs = perturbed(z, n, scale)
        jx[n] = r = jax_throughput(model, p, solver, zs, repeats=10 if n <= 100 else 3 if n <= 1000 else 2)
        log(_jax_line(f"N = {n:6d}", r))
    chunked = None
    if chunk and max(ns) > chunk and max(ns) % chunk == 0:
        n = max(ns)
        chunked = jax_throughput(model, p, solver, perturbed(z, n, scale), repeats=2, chunk=chunk)
        log(_jax_line(f"N = {n:6d} as lax.map over chunks of {chunk}", chunked))
    n_big = max(ns)
    zs = perturbed(z, n_big, scale)[:n_scipy]
    log(f"\n== {label}: SciPy solve_ivp (RK45), one state at a time, same rtol/atol, "
        f"RHS = the domain's vector_field under jax.jit, {n_scipy} of the N = {n_big} states")
    t = time.perf_counter()
    stepper = ScipyStep(model, p, solver)
    sp = scipy_throughput(stepper, zs)
    setup = time.perf_counter() - t - sp["run_s"]
    log(f"  setup (jit of RHS, events, resets; first state) {setup:.1f} s")
    log(f"  run {sp['run_s']:.3f} s: {sp['steps_per_s']:.2f} step maps/s ({sp['us_per_state']:.0f} us/state), "
        f"nfev {sp['nfev_mean']:.0f}/state, {sp['solver_steps_mean']:.0f} RK45 steps/state, {sp['statuses']}")
    log(f"  calls into JAX: {sp['rhs_calls']} RHS + {sp['event_calls']} event = "
        f"{sp['jax_call_fraction'] * 100:.0f}% of SciPy's wall time")
    dc = dispatch_cost(model, p, z)
    sp["dispatch"] = dc
    log(f"  one jitted RHS call from Python: {dc['per_call_us']:.1f} us, of which the evaluation itself "
        f"(inside XLA) {dc['inside_xla_us']:.2f} us: dispatch {dc['dispatch_us']:.1f} us/call")
    ag = agreement(sp, jx[n_big])
    if ref is not None:
        ag["jax_error_vs_reference"] = float(np.max(np.abs(jx[n_big]["_z1"][0] - ref)))
        ag["scipy_error_vs_reference"] = float(np.max(np.abs(sp["_z1"][0] - ref)))
        log(f"  error of P(z*) against the dopri8 rtol 1e-13 reference: jaxwalk "
            f"{ag['jax_error_vs_reference']:.2e}, SciPy {ag['scipy_error_vs_reference']:.2e}")
    log(f"  agreement with jaxwalk's step ({ag['n']} states): statuses equal {ag['status_equal']}/{ag['n']}, "
        f"max |z'_scipy - z'_jax| = {ag['max_abs_diff']:.2e} (tolerance {ag['tol']:g}): "
        f"{'AGREE' if ag['agree'] else 'DISAGREE'}")
    ratios = {n: jx[n]["steps_per_s"] / sp["steps_per_s"] for n in ns}
    log(f"\n== {label}: per-initial-state throughput, JAX / SciPy: " +
        ", ".join(f"N = {n}: {r:.1f}x" for n, r in ratios.items()))
    if chunked is not None:
        ratios_chunked = chunked["steps_per_s"] / sp["steps_per_s"]
        log(f"   (N = {chunked['n']} in chunks of {chunk}: {ratios_chunked:.1f}x)")
    results.setdefault(label, {}).update({
        "jax": {str(n): v for n, v in jx.items()}, "jax_chunked": chunked, "scipy": sp,
        "agreement": ag, "ratio": {str(n): v for n, v in ratios.items()}})
    return ratios[n_big]


def batch_only(path: Path, ns, scale: float, runs=None) -> dict:
    """``--batch CONFIG``: that config's batched step map alone (its model, params,
    solver and ``[initial]``, e.g. ``configs/basin_paper.toml``, the basin's biped at
    rtol 1e-8) at each N, states ``z* + scale N(0, 1)``: ms per lane-step (one step map
    of one state), no SciPy. ``runs``: ``(method, rtol)`` pairs to run instead of the
    config's solver (atol = rtol / 100). Returns ``{N: jax_throughput's numbers}``, or
    ``{"METHOD@RTOL": {N: ...}}`` with ``runs``."""
    cfg = config.load(path)
    model, p, z = cfg.model, cfg.params, cfg.initial
    solvers = ([cfg.solver] if not runs else
               [cfg.solver.replace(method=m, rtol=r, atol=r / 100) for m, r in runs])
    out = {}
    for solver in solvers:
        log(f"\n== {path}: batched JAX step map, jit(vmap(step)), {solver.method} rtol {solver.rtol:g} "
            f"atol {solver.atol:g}, states z* + {scale:g} N(0, 1)")
        rows = {}
        for n in ns:
            rows[n] = r = jax_throughput(model, p, solver, perturbed(z, n, scale), repeats=3 if n <= 100 else 1)
            r["ms_per_lane_step"] = 1e3 / r["steps_per_s"]
            log(_jax_line(f"N = {n:6d}", r) + f"; {r['ms_per_lane_step']:.2f} ms per lane-step")
        out[f"{solver.method}@{solver.rtol:g}"] = rows
    return out if runs else out.popitem()[1]


def solvers_only(path: Path, runs, scale: float) -> dict:
    """``--solvers CONFIG``: (f) on that config's model, params and ``[initial]`` (its
    own solver is not used): the error of ``P(z)`` at z* and one state ``z* + scale
    N(0, 1)`` against dopri8 at rtol = atol = 1e-13, and the time of one step, for each
    ``(method, rtol)`` of ``runs`` (atol = rtol / 100)."""
    cfg = config.load(path)
    log(f"\n== {path}: explicit and implicit solvers, error of P(z) against dopri8 rtol 1e-13")
    return solver_comparison(cfg.model, cfg.params, perturbed(cfg.initial, 2, scale), runs,
                             refs=(("dopri8", 1e-13, 1e-13),))


def _run(text: str) -> tuple[str, float]:
    method, _, rtol = text.partition(":")
    if method not in jw.simulate.METHODS or not rtol:
        raise argparse.ArgumentTypeError(f"expected METHOD:RTOL with METHOD one of {sorted(jw.simulate.METHODS)}, "
                                         f"got {text!r}")
    return method, float(rtol)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="compass only, fewer tolerances (< 5 min)")
    ap.add_argument("--json", type=Path, help="write every number here")
    ap.add_argument("--cores", choices=("one", "all"), default="one",
                    help="pin to one core before JAX starts (default) or use all")
    ap.add_argument("--method", default="tsit5", help="diffrax method of the throughput runs")
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--atol", type=float, default=1e-12)
    ap.add_argument("--scale", type=float, default=0.01, help="perturbation size")
    ap.add_argument("--ns", type=int, nargs="+", default=[1, 100, 1000, 10000])
    ap.add_argument("--n-scipy", type=int, default=None, help="states run through SciPy")
    ap.add_argument("--biped-rtols", type=float, nargs="*", default=[1e-8],
                    help="tsit5 tolerances of the biped solver comparison (at 1e-6 the step scuffs; "
                         "the throughput point quotes its own, 1e-10, against the reference)")
    ap.add_argument("--biped-dopri5-rtols", type=float, nargs="*", default=[])
    ap.add_argument("--biped-kvaerno5-rtols", type=float, nargs="*", default=[1e-8],
                    help="each costs ~6 min of compile on a 2-core CPU")
    ap.add_argument("--biped-ns", type=int, nargs="+", default=[10])
    ap.add_argument("--biped-n-scipy", type=int, default=2)
    ap.add_argument("--chunk", type=int, default=1000,
                    help="also run the largest N as lax.map over chunks of this size (0: don't)")
    ap.add_argument("--batch", type=Path, metavar="CONFIG",
                    help="only CONFIG's batched step map at --batch-ns (its solver, params, [initial]): "
                         "ms per lane-step, e.g. configs/basin_paper.toml")
    ap.add_argument("--batch-ns", type=int, nargs="+", default=[1, 100, 1000])
    ap.add_argument("--batch-runs", type=_run, nargs="+", metavar="METHOD:RTOL", default=None,
                    help="--batch with these solvers (atol = rtol / 100) instead of the config's")
    ap.add_argument("--batch-scale", type=float, default=1e-3, help="perturbation size of --batch and --solvers")
    ap.add_argument("--solvers", type=Path, metavar="CONFIG",
                    help="only (f), the solvers at equal accuracy, on CONFIG's gait (--solver-runs)")
    ap.add_argument("--solver-runs", "--methods", dest="solver_runs", type=_run, nargs="+", metavar="METHOD:RTOL",
                    default=[("tsit5", 1e-8), ("tsit5", 1e-9), ("dopri8", 1e-7), ("dopri8", 1e-8), ("dopri8", 1e-9)])
    args = ap.parse_args(argv)
    if args.solvers:
        return _written({"solvers": {"config": str(args.solvers),
                                     **solvers_only(args.solvers, args.solver_runs, args.batch_scale)}}, args.json)
    if args.batch:
        rows = batch_only(args.batch, args.batch_ns, args.batch_scale, args.batch_runs)
        if args.batch_runs:
            rows = {k: {str(n): r for n, r in v.items()} for k, v in rows.items()}
        return _written({"batch": {"config": str(args.batch), **{str(n): r for n, r in rows.items()}}}, args.json)
    t_start = time.perf_counter()
    solver = jw.Solver(method=args.method, rtol=args.rtol, atol=args.atol)
    info = {
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpus_visible": os.cpu_count(),
        "cpus_used": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "jax": jax.__version__, "backend": jax.default_backend(), "python": platform.python_version(),
        "loadavg_at_start": os.getloadavg(),
        "quick": args.quick,
    }
    try:
        info["cpu_model"] = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo")
                                 if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    log(f"machine: {info.get('cpu_model', info['machine'])}, {info['cpus_visible']} CPUs visible, "
        f"{info['cpus_used']} used; load average at start {info['loadavg_at_start'][0]:.2f}; "
        f"jax {info['jax']} ({info['backend']}), python {info['python']}")
    results = {"info": info, "solver": {"method": solver.method, "rtol": solver.rtol, "atol": solver.atol}}

    t = time.perf_counter()
    model, p, z = compass_setup(solver)
    log(f"compass fixed point z* = {np.asarray(z)} (find_gait {time.perf_counter() - t:.1f} s with compiles)")
    n_scipy = args.n_scipy or (20 if args.quick else 50)
    ratio = run_throughput("compass", model, p, solver, z, args.ns, args.scale, n_scipy, results,
                           chunk=args.chunk)

    log("\n== compass: jacfwd of the step map (3x3), forward-mode adjoint")
    jc = jacobian_cost(model, p, solver, z, perturbed(z, 1000, args.scale))
    results["compass"]["jacfwd"] = jc
    log(f"  one state: step compile {jc['step']['compile_s']:.1f} s run {jc['step']['run_s'] * 1e3:.2f} ms; "
        f"jacfwd compile {jc['jacfwd']['compile_s']:.1f} s run {jc['jacfwd']['run_s'] * 1e3:.2f} ms: "
        f"jacfwd / step = {jc['run_ratio']:.2f}x run, {jc['compile_ratio']:.2f}x compile")
    log(f"  vmap over {jc['n_batch']}: step {jc['step_batch']['run_s']:.3f} s, jacfwd "
        f"{jc['jacfwd_batch']['run_s']:.3f} s (compile {jc['jacfwd_batch']['compile_s']:.1f} s): "
        f"{jc['batch_run_ratio']:.2f}x")

    log("\n== compass: explicit vs implicit diffrax solvers, error of P(z) vs a tight reference")
    zs = perturbed(z, 4, args.scale)
    rtols = (1e-6, 1e-8, 1e-10) if args.quick else (1e-6, 1e-8, 1e-10, 1e-12)
    implicit = rtols[:2] if args.quick else rtols[:-1]  # kvaerno5 at 1e-10: 66 ms a step
    results["compass"]["solvers"] = solver_comparison(
        model, p, zs, [(m, r) for m in ("tsit5", "dopri5") for r in rtols] + [("kvaerno5", r) for r in implicit],
        refs=(("dopri8", 1e-13, 1e-13), ("tsit5", 1e-13, 1e-13)))

    if not args.quick:
        bmodel, bp, bz = biped_setup()
        log("\n== biped (knees_feet, gamma 0.065): explicit vs implicit solvers, error of P(z) vs "
            "dopri8 rtol 1e-13 (compiles: ~2 min explicit, ~6 min kvaerno5)")
        bzs = perturbed(bz, 2, 1e-3)
        runs = [("tsit5", r) for r in args.biped_rtols] + [("dopri5", r) for r in args.biped_dopri5_rtols] + [
            ("kvaerno5", r) for r in args.biped_kvaerno5_rtols]
        bs = solver_comparison(bmodel, bp, bzs, runs, refs=(("dopri8", 1e-13, 1e-13),))
        results["biped"] = {"solvers": bs}
        log("  (biped throughput: one vmap compile, ~2-3 min; SciPy's jitted pieces compile on first use)")
        run_throughput("biped", bmodel, bp, solver, bz, args.biped_ns, 1e-3, args.biped_n_scipy, results,
                       ref=bs["_ref_z"][0])

    dm = device_memory()
    results["memory"] = {"maxrss_mb": maxrss_mb(), "device_memory_stats": dm}
    log(f"\n== memory: peak RSS (ru_maxrss) {maxrss_mb():.0f} MB; JAX device memory stats: "
        f"{dm if dm else 'not available on the ' + jax.default_backend() + ' backend'}")
    results["wall_s"] = time.perf_counter() - t_start
    results["ratio_vs_scipy"] = ratio
    log(f"total wall time {results['wall_s']:.0f} s; load average now {os.getloadavg()[0]:.2f}")
    _written(results, args.json)
    log(ratio_line(ratio))
    return results


def _written(results: dict, path: Path | None) -> dict:
    """``results`` without its private arrays, written as JSON to ``path`` (if any)."""
    results = _strip(results)
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(results, indent=1, default=str))
        log(f"numbers written to {path}")
    return results


if __name__ == "__main__":
    main()
