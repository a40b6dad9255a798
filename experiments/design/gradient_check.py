"""IFT gradients of the biped's gait against central differences of re-solved
fixed points (issue 4), at the start of ``configs/optimize_robust.toml`` (the stable gait of paper.toml;
the same compiled program as the three experiments that start there).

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
import numpy as np

from jaxwalk.analysis import eigenvalues, find_gait, quantities
from jaxwalk.cli import compilation_cache
from jaxwalk.config import load
from jaxwalk.design import evaluate, params_at, problem, to_u


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("config", nargs="?", default="configs/optimize_robust.toml")
    ap.add_argument("--params", default="gamma,k,a_hl")
    ap.add_argument("--h", type=float, default=1e-4, help="central-difference step in box units")
    ap.add_argument("--out", default=str(Path(__file__).parent / "gradient_check.json"))
    args = ap.parse_args()
    compilation_cache()
    cfg = load(args.config)
    prob = problem(cfg)
    tol = cfg.settings["fixedpoint"]["tol"]
    u0 = to_u(prob, cfg.params)
    t = time.time()
    ev = evaluate(cfg.model, prob, cfg.params, u0, cfg.initial, cfg.solver, tol)
    t_eval = time.time() - t
    Q = ("spectral_radius", "period", "speed", "cost_of_transport", "min_normal")
    rows, t = [], time.time()
    for k in args.params.split(","):
        i = prob.names.index(k)
        fd = []
        for s in (+1, -1):
            u = u0.at[i].add(s * args.h)
            p = params_at(prob, cfg.params, u)
            g = find_gait(cfg.model, ev.z, p, cfg.solver, 1e-13)  # fully re-solved
            q, _ = quantities(cfg.model, g.z, p, cfg.solver, Q[1:], prob.samples)
            fd.append((np.asarray(g.z), {"spectral_radius": abs(eigenvalues(g.jacobian)[0]), **q},
                       float(g.residual)))
        fz = (fd[0][0] - fd[1][0]) / (2 * args.h)
        dz = np.asarray(ev.dz[:, i])
        row = {"param": k, "dz_ift": dz.tolist(), "dz_fd": fz.tolist(),
               "dz_rel_err": float(np.max(np.abs(fz - dz)) / np.max(np.abs(dz))),
               "fd_residuals": [fd[0][2], fd[1][2]]}
        line = f"{k:8s} dz* rel err {row['dz_rel_err']:.2e}"
        for n in Q:
            a, b = float(ev.jacobian[n][i]), float((fd[0][1][n] - fd[1][1][n]) / (2 * args.h))
            row[n] = {"ift": a, "fd": b, "rel_err": abs(a - b) / abs(a)}
            line += f" | {n} {a: .4e} vs {b: .4e} ({abs(a - b) / abs(a):.1e})"
        rows.append(row)
        print(line, flush=True)
    out = {"config": args.config, "h_box": args.h, "spectral_radius": float(ev.quantities["spectral_radius"]),
           "evaluate_s_incl_compile": t_eval, "fd_s": time.time() - t, "rows": rows,
           "note": "derivatives in box units u = (x - lo)/(hi - lo); divide by (hi - lo) for physical units"}
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"-> {args.out}")


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    main()
