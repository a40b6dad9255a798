"""Batched step maps of several solvers timed in turns, for A/B ratios on a noisy machine.

    python experiments/benchmarks/alternate.py [CONFIG] [--runs RUN ...] [--n N] [--repeats R] [--json PATH]

A ``RUN`` is ``METHOD:RTOL`` or ``METHOD:RTOL:ICOEFF`` (the integral gain of the step
control in place of the method's :data:`jaxwalk.simulate.STEP_CONTROL`; atol = rtol
/ 100). Every run's ``jit(vmap(step))`` on the same ``N`` states (the config's
``[initial]``, then ``z* + 1e-3 N(0, 1)``) is compiled first; then each is timed
once per round, ``R`` rounds in turn, so that a machine that slows down for a while
slows every run alike (on the 2-core machines here, one run's time moves by 20 %
between rounds). Prints, per run: the solver steps of one step map (mean over the
lanes), the sum over the visits of the most steps any lane took in that visit (the
batched loop's iterations), and the median of the rounds' ms per lane-step; then
each run's median ratio to the first run, per round (ratios of the same round).

    python experiments/benchmarks/alternate.py configs/basin_paper.toml \\
        --runs tsit5:1e-8 adams:1e-8:1.0 adams:1e-8 adams:3e-8 --n 1000 --repeats 6
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # its neighbours, _pin and throughput
if __name__ == "__main__":  # before JAX creates its thread pool
    import _pin

    _pin.pin()

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

import jaxwalk as jw  # noqa: E402
from jaxwalk import config, simulate  # noqa: E402
from throughput import perturbed  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def parse_run(text: str) -> tuple[str, float, float | None]:
    """``METHOD:RTOL[:ICOEFF]`` -> ``(method, rtol, icoeff or None)``."""
    parts = text.split(":")
    if len(parts) not in (2, 3) or parts[0] not in simulate.METHODS:
        raise argparse.ArgumentTypeError(f"expected METHOD:RTOL[:ICOEFF] with METHOD one of "
                                         f"{sorted(simulate.METHODS)}, got {text!r}")
    return parts[0], float(parts[1]), (float(parts[2]) if len(parts) == 3 else None)


def compile_run(cfg, run, zs):
    """The compiled batched step map of ``run`` on states ``zs`` ``(N, 2n)``, and its
    steps: ``(mean per lane, sum over visits of the max over lanes)``."""
    method, rtol, icoeff = run
    solver = cfg.solver.replace(method=method, rtol=rtol, atol=rtol / 100)
    saved = dict(simulate.STEP_CONTROL)
    if icoeff is not None:  # read when the flow is traced, i.e. by lower() below
        simulate.STEP_CONTROL[method] = {**saved.get(method, {}), "icoeff": icoeff}
    try:
        fn = jax.jit(jax.vmap(lambda z: jw.step(cfg.model, z, cfg.params, solver))).lower(zs).compile()
    finally:
        simulate.STEP_CONTROL.clear()
        simulate.STEP_CONTROL.update(saved)
    _, info = jax.block_until_ready(fn(zs))
    steps = np.asarray(info.num_steps)
    return fn, float(steps.sum(1).mean()), int(steps.max(0).sum())


def alternate(cfg, runs, n: int, repeats: int, log=print) -> list[dict]:
    """One row per run (see the module's text); ``ratio_to_first`` is the median over
    the rounds of (the first run's time / this run's) in the same round."""
    zs = perturbed(cfg.initial, n, 1e-3)
    rows = []
    for run in runs:
        fn, mean, loop = compile_run(cfg, run, zs)
        rows.append({"run": ":".join(str(x) for x in run if x is not None), "fn": fn, "steps_mean": mean,
                     "loop_iterations": loop, "ms_per_lane_step": []})
    for r in range(repeats):
        for row in rows:
            t = time.perf_counter()
            jax.block_until_ready(row["fn"](zs))
            row["ms_per_lane_step"].append((time.perf_counter() - t) / n * 1e3)
        log(f"  round {r}: " + ", ".join(f"{row['run']} {row['ms_per_lane_step'][-1]:.4g}" for row in rows))
    first = np.asarray(rows[0]["ms_per_lane_step"])
    for row in rows:
        del row["fn"]
        times = np.asarray(row["ms_per_lane_step"])
        row["median_ms_per_lane_step"] = float(np.median(times))
        row["ratio_to_first"] = float(np.median(first / times))
        log(f"{row['run']:>18s}: {row['steps_mean']:7.1f} steps, {row['loop_iterations']:5d} loop iterations, "
            f"{row['median_ms_per_lane_step']:7.4g} ms per lane-step (median of {repeats}), "
            f"first / this {row['ratio_to_first']:.2f}")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config", nargs="?", type=Path, default=ROOT / "configs" / "basin_paper.toml")
    ap.add_argument("--runs", nargs="+", type=parse_run, default=[("tsit5", 1e-8, None), ("adams", 1e-8, None)])
    ap.add_argument("--n", type=int, default=1000, help="lanes")
    ap.add_argument("--repeats", type=int, default=5, help="rounds")
    ap.add_argument("--json", type=Path, help="write every number here")
    ap.add_argument("--cores", choices=("one", "all"), default="one", help="see throughput.py")
    a = ap.parse_args(argv)
    cfg = config.load(a.config)
    if cfg.initial is None:
        raise SystemExit(f"alternate: {a.config} has no [initial] state")
    print(f"# {a.config.name}: N = {a.n}, {a.repeats} rounds", flush=True)
    rows = alternate(cfg, a.runs, a.n, a.repeats, log=lambda *s: print(*s, flush=True))
    if a.json:
        a.json.write_text(json.dumps({"config": str(a.config), "n": a.n, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
