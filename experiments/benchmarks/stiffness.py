"""Are the step map's solver steps set by stiffness or by accuracy?

    python experiments/benchmarks/stiffness.py [CONFIG] [--samples K] [--json PATH]

For the config's ``[initial]`` state, its parameters and its solver (an explicit
Runge-Kutta method): one step map, then each of its visits integrated again
(the mode of the model's table, :attr:`jaxwalk.HybridModel.table`, the step map's own)
from its entry for its duration with ``SaveAt(steps=True)`` (jaxwalk's solve, the
same method and tolerances, no events), which gives the solver's own accepted steps (the step
map's count, ``StepInfo.num_steps``, has its rejected ones too). At ``K`` of those
steps: the eigenvalues of the flow's Jacobian ``d(vector field)/dx`` and the
largest step ``h`` the method's stability region allows on them
(``|R(h lambda)| <= 1`` for every eigenvalue, ``R`` the stability function of the
method's Butcher tableau). The ratio of that step to the solver's step says what
holds the steps short: near 1, stiffness (an implicit or IMEX method, whose gain is
a larger stable step, could take fewer steps); well above 1, accuracy (at equal
accuracy an implicit method of the same order takes as many steps, each dearer).

    python experiments/benchmarks/stiffness.py configs/basin_paper.toml   # the biped at the basin's rtol
"""

import argparse
import json
import sys
from pathlib import Path

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np

import jaxwalk as jw
from jaxwalk import config
from jaxwalk.simulate import METHODS, _solve  # the one diffeqsolve call of every flow
from jaxwalk.status import OK

ROOT = Path(__file__).resolve().parents[2]


def stability_function(tab: dfx.ButcherTableau):
    """``R(z)`` of an explicit Runge-Kutta method from its Butcher tableau (e.g.
    ``diffrax.Tsit5.tableau``): ``1 + z b^T (I - z A)^{-1} 1``."""
    s = len(tab.b_sol)
    A = np.zeros((s, s))
    for i, row in enumerate(tab.a_lower):
        A[i + 1, : len(row)] = row
    b, one = np.asarray(tab.b_sol), np.ones(s)
    return lambda z: 1.0 + z * (b @ np.linalg.solve(np.eye(s) - z * A, one))


def stable_step(R, eigenvalues, rs=np.geomspace(1e-3, 1e2, 5001)) -> float:
    """The largest ``h`` with ``|R(h' lambda)| <= 1`` for every ``h' <= h`` and every
    eigenvalue with a negative real part (a mode that grows, or oscillates
    undamped, is followed for accuracy by any method), to 0.2 % (the grid ``rs`` of
    ``|h lambda|``); inf if no eigenvalue has a negative real part."""
    steps = []
    for lam in eigenvalues:
        if lam.real < 0:
            ok = np.array([abs(R(r * lam / abs(lam))) <= 1.0 + 1e-12 for r in rs])
            out = np.flatnonzero(~ok)
            steps.append((rs[out[0] - 1] if out.size else rs[-1]) / abs(lam) if not out.size or out[0] else 0.0)
    return float(min(steps)) if steps else float("inf")


def domain_steps(modes, d, t0, x0, duration, p, solver: jw.Solver):
    """The solver's step ends ``(m,)`` and padded states ``(m, 2n)`` across a visit
    of mode ``d`` of the table ``modes`` entered at ``(t0, x0)``, and the visit's
    entry memory."""
    memory, _ = modes.enter(d, t0, x0, p)
    term = dfx.ODETerm(lambda t, x, args: modes.vector_field(d, t, x, memory, p))
    sol = _solve(term, t0, t0 + duration, x0, None, solver, dfx.SaveAt(steps=True))
    ts = np.asarray(sol.ts)
    keep = np.isfinite(ts)
    return ts[keep], np.asarray(sol.ys)[keep], memory


def measure(cfg, samples: int) -> list[dict]:
    """One row per domain of the step from ``cfg.initial`` (see the module's text)."""
    M, p, solver = cfg.model, cfg.params, cfg.solver
    z1, info = jw.step(M, jnp.asarray(cfg.initial), p, solver)
    if int(info.status) != OK:
        raise SystemExit(f"stiffness: the step from [initial] ends in status {int(info.status)}")
    R = stability_function(METHODS[solver.method].tableau)
    modes, rows = M.table, []
    for i, n in enumerate(np.asarray(info.num_steps)):
        d = int(info.modes[i])
        if d < 0:
            continue
        t0, x0, T = info.t_entry[i], info.x_entry[i], info.durations[i]
        ts, ys, memory = domain_steps(modes, d, t0, x0, T, p, solver)
        dts = np.diff(np.concatenate([[float(t0)], ts]))
        J = jax.jit(jax.jacfwd(lambda t, x: modes.vector_field(d, t, x, memory, p), argnums=1))
        at = []
        for k in np.unique(np.linspace(0, len(ts) - 1, samples).astype(int)):
            ev = np.linalg.eigvals(np.asarray(J(ts[k], ys[k])))
            h = stable_step(R, ev)
            at.append({"t_minus_entry_s": float(ts[k] - t0), "step_s": float(dts[k]),
                       "fastest_abs_eigenvalue_per_s": float(np.max(np.abs(ev))), "stable_step_s": h,
                       "stable_over_step": h / float(dts[k])})
        ratios = [a["stable_over_step"] for a in at]
        rows.append({"domain": modes.names[d], "duration_s": float(T), "solver_steps_in_step_map": int(n),
                     "accepted_steps_here": int(len(ts)), "mean_step_s": float(dts.mean()),
                     "min_step_s": float(dts.min()), "stable_over_step_min": float(min(ratios)),
                     "stable_over_step_median": float(np.median(ratios)), "samples": at})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config", nargs="?", type=Path, default=ROOT / "configs" / "basin_paper.toml")
    ap.add_argument("--samples", type=int, default=8, help="states per domain at which to take eigenvalues")
    ap.add_argument("--json", type=Path, help="write every number here")
    a = ap.parse_args(argv)
    cfg = config.load(a.config)
    if cfg.initial is None or not issubclass(METHODS[cfg.solver.method], dfx.AbstractERK):
        raise SystemExit("stiffness: needs a config with [initial] and an explicit method")
    rows = measure(cfg, a.samples)
    print(f"# {a.config.name}: {cfg.solver.method} rtol {cfg.solver.rtol:g} atol {cfg.solver.atol:g}")
    for r in rows:
        fast = max(s["fastest_abs_eigenvalue_per_s"] for s in r["samples"])
        print(f"{r['domain']:>4}: {r['solver_steps_in_step_map']:5d} steps in {r['duration_s'] * 1e3:7.2f} ms, "
              f"mean step {r['mean_step_s'] * 1e3:.3f} ms; fastest |eigenvalue| {fast:8.0f} /s; "
              f"stable step / solver step: min {r['stable_over_step_min']:.1f}, median {r['stable_over_step_median']:.1f}")
    if a.json:
        a.json.write_text(json.dumps({"config": str(a.config), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
