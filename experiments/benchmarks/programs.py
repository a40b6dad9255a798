"""Program size and compile cost of the step map, before -> after in one run.

For each model: StableHLO lines of ``jax.jit(f).lower(...)``, Python trace seconds,
lowering seconds, XLA compile seconds, the first run and the best of 5 more, for ``f`` = ``step`` and
``jacfwd(step)``. A model with a mode table is measured twice: on its table (one
``diffeqsolve`` in a loop over the domains) and, as the baseline, on its unrolled
domains (``modes=None``: one solve per domain), in the same process.

    python experiments/benchmarks/programs.py                  # the biped, both ways
    python experiments/benchmarks/programs.py --models compass kneed simplest knees_feet
    python experiments/benchmarks/programs.py --no-compile     # sizes and trace only
    python experiments/benchmarks/programs.py --models --design configs/optimize_robust.toml  # design only

``--emitters`` runs the same measurements twice, each in a fresh process (XLA reads
``XLA_FLAGS`` when it starts): with XLA's fusion emitters (its default) and with its
elemental emitter (``--xla_cpu_use_fusion_emitters=false``, which the tests and
``jaxwalk optimize`` ask for), and prints the ratios::

    taskset -c 0 python experiments/benchmarks/programs.py --emitters --models compass knees_feet --no-baseline

``--design CONFIG ...`` adds, for each optimize config, its design program
(``jaxwalk.design.jet``: Newton, the implicit function theorem and every gait
quantity with its derivative in the tuned parameters, as one iteration of
``jaxwalk optimize`` compiles it): lines, trace + lowering, compile, run.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp

import jaxwalk as jw
from jaxwalk import models
from jaxwalk.cli import ELEMENTAL

BIPED_SOLVER = jw.Solver(rtol=1e-8, atol=1e-10)  # the basin's settings


def _rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def measure(model, p, z, solver, what: str, compile_: bool = True) -> dict:
    """One program: ``what`` is ``step`` or ``jacfwd``."""
    if what == "step":
        f = lambda z_, p_: jw.step(model, z_, p_, solver)
    else:
        f = lambda z_, p_: jax.jacfwd(lambda y: jw.step(model, y, p_, solver)[0])(z_)
    t0 = time.perf_counter()
    traced = jax.jit(f).trace(z, p)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    out = {"program": what, "stablehlo_lines": len(lowered.as_text().splitlines()),
           "trace_s": round(t1 - t0, 2), "lower_s": round(t2 - t1, 2)}
    if compile_:
        compiled = lowered.compile()
        t3 = time.perf_counter()
        jax.block_until_ready(compiled(z, p))
        t4 = time.perf_counter()
        runs = []
        for _ in range(5):  # best of 5: one run is noisy
            t5 = time.perf_counter()
            jax.block_until_ready(compiled(z, p))
            runs.append(time.perf_counter() - t5)
        out.update(compile_s=round(t3 - t2, 2), first_run_s=round(t4 - t3, 4), run_s=round(min(runs), 4))
    out["peak_rss_mb"] = round(_rss_mb())
    return out


def measure_design(path: str, compile_: bool = True) -> dict:
    """The design program of the optimize config at ``path``, at its start."""
    from jaxwalk.config import load
    from jaxwalk.design import basin_of, jet, problem, second_order, to_u

    cfg = load(path)
    prob = problem(cfg)
    second = second_order(prob) if prob.spectral_derivative == "exact" else ()
    args = (cfg.model, prob.names, cfg.params, jnp.array(prob.lo), jnp.array(prob.hi), to_u(prob, cfg.params),
            cfg.initial, cfg.solver, cfg.raw["fixedpoint"]["tol"], prob.samples, second, basin_of(cfg.model, prob))
    t0 = time.perf_counter()
    lowered = jet.lower(*args)
    t1 = time.perf_counter()
    out = {"model": cfg.model_name, "core": path, "program": f"design ({prob.spectral_derivative})",
           "stablehlo_lines": len(lowered.as_text().splitlines()), "trace_lower_s": round(t1 - t0, 2)}
    if compile_:
        compiled = lowered.compile()
        t2 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        t3 = time.perf_counter()
        out.update(compile_s=round(t2 - t1, 2), first_run_s=round(t3 - t2, 3))
    out["peak_rss_mb"] = round(_rss_mb())
    return out


def setup(name: str):
    m = models.get(name)
    solver = BIPED_SOLVER if name == "knees_feet" else jw.Solver()
    z = jnp.array([m.GUESS[c] for c in m.MODEL.section.coordinates])
    return m.MODEL, m.Params(), z, solver


def run(names, compile_=True, programs=("step", "jacfwd"), baseline=True) -> list[dict]:
    rows = []
    for name in names:
        model, p, z, solver = setup(name)
        variants = [("modes" if model.modes is not None else "domains", model)]
        if baseline and model.modes is not None:
            variants.append(("domains", eqx.tree_at(lambda m: m.modes, model, None)))
        for label, mdl in variants:
            for what in programs:
                row = {"model": name, "core": label, **measure(mdl, p, z, solver, what, compile_),
                       "xla_flags": os.environ.get("XLA_FLAGS", "")}
                rows.append(row)
                print(json.dumps(row), flush=True)
    for r in rows:
        if r["core"] == "modes":
            base = next((b for b in rows if b["model"] == r["model"] and b["program"] == r["program"]
                         and b["core"] == "domains"), None)
            if base is not None:
                ratio = {k: round(base[k] / r[k], 2) for k in ("stablehlo_lines", "trace_s", "compile_s", "run_s")
                         if k in r and r[k]}
                print(f"{r['model']} {r['program']}: domains / modes = {json.dumps(ratio)}")
    return rows


EMITTERS = {"fusion": "--xla_cpu_use_fusion_emitters=true", "elemental": ELEMENTAL}


def emitters(argv: list[str]) -> dict:
    """``{setting: rows}``: the measurements of ``argv`` in one fresh process per
    setting of ``EMITTERS``, then the ratios fusion / elemental printed."""
    rows = {}
    for label, flag in EMITTERS.items():
        kept = [f for f in os.environ.get("XLA_FLAGS", "").split() if "xla_cpu_use_fusion_emitters" not in f]
        env = {**os.environ, "XLA_FLAGS": " ".join(kept + [flag])}
        with tempfile.TemporaryDirectory() as d:
            out = Path(d) / "rows.json"
            print(f"== {label} ({flag})", flush=True)
            subprocess.run([sys.executable, __file__, *argv, "--json", str(out)], env=env, check=True)
            rows[label] = json.loads(out.read_text())
    for a, b in zip(rows["fusion"], rows["elemental"]):
        ratio = {k: round(a[k] / b[k], 2) for k in ("compile_s", "first_run_s", "run_s") if a.get(k) and b.get(k)}
        print(f"{a['model']} {a.get('core', '')} {a['program']}: fusion / elemental = {json.dumps(ratio)}")
    return rows


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="*", default=["knees_feet"])
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--programs", nargs="+", default=["step", "jacfwd"])
    ap.add_argument("--design", nargs="*", default=[], metavar="CONFIG", help="optimize configs")
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--emitters", action="store_true", help="both XLA emitters, one process each, and the ratios")
    a = ap.parse_args(argv)
    if a.emitters:
        return emitters([x for x in argv if x != "--emitters"])
    rows = run(a.models, not a.no_compile, tuple(a.programs), not a.no_baseline) if a.models else []
    for path in a.design:
        rows.append(measure_design(path, not a.no_compile))
        print(json.dumps(rows[-1]), flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return rows


if __name__ == "__main__":
    main()
