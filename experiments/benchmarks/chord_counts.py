"""What a BDF step map spends: per visit its solver steps, and over the step map its
chord iterations and Jacobian evaluations (counted by host callbacks, so its times
are not worth reading; `alternate.py` times it).

    python experiments/benchmarks/chord_counts.py [CONFIG] [--runs METHOD:RTOL ...]

For each run, on the config's ``[initial]`` state: the status, the mode of each
visit with its solver steps (accepted and rejected), and for ``bdf`` the number of
root finds of its steps (one per step, two where the kept Jacobian failed and the
step evaluated it afresh), their iterations (a histogram), and the Jacobians
evaluated (at each visit's start and at every such retry). Root finds of the
guards' events (bisections, ~45 iterations) are not counted.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from alternate import parse_run  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

import jaxwalk as jw  # noqa: E402
from jaxwalk import config, multistep  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def counts(cfg, method: str, rtol: float) -> dict:
    """The numbers of one run (see the module's text)."""
    seen = collections.Counter()
    iterations = collections.Counter()
    jacobian, root_find = multistep.BDF._jacobian, multistep.optx.root_find

    def counted_jacobian(self, *a):
        jax.debug.callback(lambda: seen.update(["jacobians"]))
        return jacobian(self, *a)

    def counted_root_find(fn, solver, *a, **k):
        sol = root_find(fn, solver, *a, **k)
        if not isinstance(solver, jw.simulate._Bracketed):  # not a guard's bisection
            jax.debug.callback(lambda n: iterations.update([int(n)]), sol.stats["num_steps"])
        return sol

    multistep.BDF._jacobian, multistep.optx.root_find = counted_jacobian, counted_root_find
    try:
        solver = cfg.solver.replace(method=method, rtol=rtol, atol=rtol / 100)
        _, info = jax.jit(lambda z: jw.step(cfg.model, z, cfg.params, solver))(cfg.initial)
        jax.block_until_ready(info)
        jax.effects_barrier()
    finally:
        multistep.BDF._jacobian, multistep.optx.root_find = jacobian, root_find
    modes, steps = np.asarray(info.modes), np.asarray(info.num_steps)
    names = [cfg.model.table.names[m] for m in modes if m >= 0]
    return {"method": method, "rtol": rtol, "status": jw.STATUSES[int(info.status)],
            "visits": [[n, int(s)] for n, s in zip(names, steps)], "steps": int(steps.sum()),
            "root_finds": sum(iterations.values()), "iterations": dict(sorted(iterations.items())),
            "jacobians": seen["jacobians"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config", nargs="?", type=Path, default=ROOT / "configs" / "basin_paper.toml")
    ap.add_argument("--runs", nargs="+", type=parse_run, default=[("adams", 1e-8, None), ("bdf", 1e-8, None)])
    a = ap.parse_args(argv)
    cfg = config.load(a.config)
    for method, rtol, _ in a.runs:
        r = counts(cfg, method, rtol)
        visits = ", ".join(f"{n} {s}" for n, s in r["visits"])
        extra = (f"; {r['root_finds']} chord solves, iterations {r['iterations']}, {r['jacobians']} Jacobians"
                 if method == "bdf" else "")
        print(f"{method:>6s} {rtol:g}: {r['status']}, {r['steps']} steps ({visits}){extra}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
