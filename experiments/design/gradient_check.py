"""IFT gradients of the biped's gait against central differences of re-solved
fixed points (issue 4), at the start of ``configs/optimize_stable.toml``.

The tests check the same code on the compass gait (tests/test_design.py); the
biped's nested forward derivatives take ~10-20 minutes to compile on a 2-core CPU,
so its check lives here. Prints a table and writes ``gradient_check.json``.

    python experiments/design/gradient_check.py [CONFIG] [--params gamma,k,a_hl] [--h 1e-5]
"""

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk.analysis import eigenvalues, find_gait
from jaxwalk.cli import _compilation_cache
from jaxwalk.config import load
from jaxwalk.design import evaluate, problem


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("config", nargs="?", default="configs/optimize_stable.toml")
    ap.add_argument("--params", default="gamma,k,a_hl")
    ap.add_argument("--h", type=float, default=1e-5, help="central-difference step in box units")
    ap.add_argument("--out", default=str(Path(__file__).parent / "gradient_check.json"))
    args = ap.parse_args()
    _compilation_cache()
    cfg = load(args.config)
    prob = problem(cfg)
    tol = cfg.settings["fixedpoint"]["tol"]
    u0 = prob.to_u(cfg.params)
    t = time.time()
    ev = evaluate(cfg.model, prob, cfg.params, u0, cfg.initial, cfg.solver, tol)
    t_eval = time.time() - t
    # d rho / du: the objective's gradient minus the gradient of its other terms
    # (those on tuned parameters only: their derivative is explicit)
    g_rho = np.array(ev.grad)
    for term in prob.terms:
        if term.quantity in prob.names:
            i = prob.names.index(term.quantity)
            v, span = float(ev.quantities[term.quantity]), prob.hi[i] - prob.lo[i]
            d = {"value": 1.0, "target": 2 * (v - term.target),
                 "below": 2 * max(0.0, v - term.target), "above": -2 * max(0.0, term.target - v)}[term.kind]
            g_rho[i] -= term.weight * d * span
        elif term.quantity != "spectral_radius":
            raise SystemExit(f"objective term {term.quantity} not handled by this check")
    rows, t = [], time.time()
    for k in args.params.split(","):
        i = prob.names.index(k)
        fd = []
        for s in (+1, -1):
            u = u0.at[i].add(s * args.h)
            g = find_gait(cfg.model, ev.z, prob.params(cfg.params, u), cfg.solver, 1e-13)
            fd.append((np.asarray(g.z), abs(eigenvalues(g.jacobian)[0]), float(g.residual)))
        fz = (fd[0][0] - fd[1][0]) / (2 * args.h)
        fr = (fd[0][1] - fd[1][1]) / (2 * args.h)
        dz = np.asarray(ev.dz[:, i])
        rows.append({
            "param": k,
            "dz_ift": dz.tolist(), "dz_fd": fz.tolist(),
            "dz_rel_err": float(np.max(np.abs(fz - dz)) / np.max(np.abs(dz))),
            "drho_ift": float(g_rho[i]), "drho_fd": float(fr),
            "drho_rel_err": float(abs(fr - g_rho[i]) / abs(g_rho[i])),
            "fd_residuals": [fd[0][2], fd[1][2]],
        })
        print(f"{k:8s} |dz*/du| {np.max(np.abs(dz)):.4e}  rel err {rows[-1]['dz_rel_err']:.2e}   "
              f"drho/du ift {g_rho[i]: .6e} fd {fr: .6e}  rel err {rows[-1]['drho_rel_err']:.2e}", flush=True)
    out = {"config": args.config, "h_box": args.h, "spectral_radius": float(ev.quantities["spectral_radius"]),
           "evaluate_s_incl_compile": t_eval, "fd_s": time.time() - t, "rows": rows,
           "note": "derivatives in box units u = (x - lo)/(hi - lo); divide by (hi - lo) for physical units"}
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"-> {args.out}")


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    main()
