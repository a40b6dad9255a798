"""What unilateral contacts cost: a config's step map under ``contacts = "paper"``
and ``"unilateral"``, side by side in one process.

For each: StableHLO lines of ``jax.jit(step).lower(...)``, trace + lowering and
XLA compile seconds, the best of ``--runs`` runs of one step from ``[initial]``
(after a first), the solver steps it took, ms per solver step, the visits it made
and how it ended; then the ratios unilateral / paper. The two steps need not take
the same path (under unilateral contacts the physics picks the modes, and a step
may end early by a named failure, and its transitions, each a complementarity
check over several candidates, weigh more in a short step), so the cost per
evaluation is the like-for-like one and ms per step what a user waits.

    python experiments/benchmarks/contacts.py [--config configs/paper.toml] [--runs 5]
        [--set solver.rtol=1e-8 ...] [--json FILE]
"""

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def measure(cfg, runs: int) -> dict:
    from jaxwalk import step
    from jaxwalk.status import STEP

    f = jax.jit(lambda z, p: step(cfg.model, z, p, cfg.solver))
    t0 = time.perf_counter()
    lowered = f.trace(cfg.initial, cfg.params).lower()
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    _, info = jax.block_until_ready(compiled(cfg.initial, cfg.params))
    best = []
    for _ in range(runs):
        t = time.perf_counter()
        jax.block_until_ready(compiled(cfg.initial, cfg.params))
        best.append(time.perf_counter() - t)
    ms = 1e3 * min(best)
    evals = _per_evaluation(cfg, info)
    steps = int(np.sum(np.asarray(info.num_steps)))
    table = cfg.model.table
    return {"model": cfg.model.name, "stablehlo_lines": len(lowered.as_text().splitlines()),
            "trace_lower_s": round(t1 - t0, 2), "compile_s": round(t2 - t1, 2), "ms_per_step": round(ms, 2),
            "solver_steps": steps, "ms_per_solver_step": round(ms / max(steps, 1), 4),
            "visits": [table.names[int(m)] for m in np.asarray(info.modes) if m >= 0],
            "status": STEP.names[int(info.status)], **evals}


def _per_evaluation(cfg, info, n: int = 2000) -> dict:
    """Microseconds per evaluation of the closed loop (``vector_field``) and of the
    conditions (edges and failures) in the step's first mode at its entry state, one
    state, no ``vmap``, each from ``n`` dependent evaluations in one ``fori_loop`` (no dispatch
    counted; ``evaluation_cost.per_lane_us``): the like-for-like cost of the two
    tables, apart from their transitions."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from evaluation_cost import per_lane_us

    us = per_lane_us(cfg.model.table, info.modes[0], info.t_entry[0], info.x_entry[0], cfg.params,
                     cfg.solver.arm_time, None, kinds=("vf", "conditions"), calls=n, runs=3)
    return {"vector_field_us": round(us["vf"], 2), "conditions_us": round(us["conditions"], 2)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper.toml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    from jaxwalk.config import load

    rows = {}
    for contacts in ("paper", "unilateral"):
        cfg = load(args.config, (*args.set, f"options.contacts={contacts}"))
        rows[contacts] = measure(cfg, args.runs)
        print(json.dumps({"contacts": contacts, **rows[contacts]}), flush=True)
    a, b = rows["unilateral"], rows["paper"]
    ratio = {k: round(a[k] / b[k], 2) for k in ("stablehlo_lines", "trace_lower_s", "compile_s", "ms_per_step",
                                                 "ms_per_solver_step", "vector_field_us", "conditions_us") if b[k]}
    print(f"unilateral / paper: {json.dumps(ratio)}")
    out = {"config": args.config, "set": args.set, "rows": rows, "ratio": ratio, "python": sys.version.split()[0],
           "jax": jax.__version__}
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return out


if __name__ == "__main__":
    main()
