"""``jaxwalk simulate | fixedpoint | continue | reproduce | optimize | basin | search | params``: parse, call :mod:`jaxwalk.runs`, write.

Errors in the input (config, --set) print one line and exit with status 2.
"""

import argparse
import json
import os
import sys
from pathlib import Path

import jax.numpy as jnp

from . import models, plots, runs
from .config import ConfigError, load
from .params import specs


def _write_json(path: Path, data: dict):
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


def _out(args, command) -> Path:
    out = Path(args.out) if args.out else Path("out") / Path(args.config).stem / command
    out.mkdir(parents=True, exist_ok=True)
    return out


def cmd_simulate(args) -> int:
    cfg = load(args.config, tuple(args.set))
    out = _out(args, "simulate")
    summary, infos = runs.simulate(cfg, args.steps)
    _write_json(out / "summary.json", summary)
    extremes = []
    segs, offsets = runs.segments_of(cfg.model, cfg.params, cfg.solver, infos, extremes=extremes)
    for rec, ext in zip(summary["steps"], extremes):
        rec["outputs"] = ext
    _write_json(out / "summary.json", summary)
    slope = float(getattr(cfg.params, "slope", 0.0)) if cfg.model_name != "simplest" else 0.0
    plots.angles(cfg.model, segs, out / "angles.png")
    plots.strip(cfg.model, cfg.params, segs, offsets, out / "stick.png", slope=slope)
    print(f"{cfg.model.name}: {summary['steps_completed']}/{summary['steps_requested']} steps, "
          f"status {summary['status']} -> {out}/summary.json")
    return 0


def cmd_fixedpoint(args) -> int:
    cfg = load(args.config, tuple(args.set))
    out = _out(args, "fixedpoint")
    summary, gait, info = runs.fixedpoint(cfg)
    _write_json(out / "summary.json", summary)
    segs, offsets = runs.segments_of(cfg.model, cfg.params, cfg.solver, [info])
    slope = float(getattr(cfg.params, "slope", 0.0)) if cfg.model_name != "simplest" else 0.0
    plots.angles(cfg.model, segs, out / "angles.png", title=f"{cfg.model.name}: one period of the gait")
    plots.strip(cfg.model, cfg.params, segs, offsets, out / "stick.png", slope=slope, frames_per_domain=6)
    plots.spectrum([complex(*e) for e in summary["eigenvalues"]], out / "eigenvalues.png")
    mags = ", ".join(f"{m:.4g}" for m in summary["eigenvalue_magnitudes"])
    print(f"{cfg.model.name}: {summary['status']}, residual {summary['residual']:.2e}, "
          f"|eig| = [{mags}] -> {out}/summary.json")
    return 0


def cmd_continue(args) -> int:
    cfg = load(args.config, tuple(args.set))
    out = _out(args, "continue")
    summary, branch = runs.continuation(
        cfg, args.param, args.start, args.stop, args.points,
        callback=lambda s: _write_json(out / "summary.json", s),
    )
    _write_json(out / "summary.json", summary)
    plots.bifurcation(branch, cfg.model.section.coordinates, out / "bifurcation.png")
    stable = sum(summary["stable"])
    print(f"{cfg.model.name}: {len(branch.values)} points in {args.param} "
          f"[{args.start} -> {args.stop}], {stable} stable, "
          f"{len(branch.bifurcations)} bifurcations; {branch.end} -> {out}/summary.json")
    return 0


def cmd_reproduce(args) -> int:
    from .reproduction import reproduce

    cfg = load(args.config, tuple(args.set))
    if cfg.model_name != "knees_feet":
        raise ConfigError(f"model: reproduce is for the paper's biped (knees_feet), got {cfg.model_name!r}")
    out = Path(args.out) if args.out else Path("out") / Path(args.config).stem / "reproduce"
    s = reproduce(cfg, out, gamma_to=args.gamma_to, points=args.points, steps=args.steps)
    print(f"reproduce: walk {s['walk']['status']} after {s['walk']['steps_completed']} steps; "
          f"fixed point at gamma {cfg.params.gamma:.3g}: {s['fixed_point_at_gamma']['status']}; "
          f"branch: {len(s['branch']['values'])} points -> {out}/REPRODUCTION.md ({s['wall_time_s']:.0f} s)")
    return 0


def cmd_optimize(args) -> int:
    from . import optimize
    from .params import replace

    cfg = load(args.config, tuple(args.set))
    optimize.problem(cfg)  # config errors before any compiling
    out = _out(args, "optimize")
    s = optimize.run(cfg, out, log=print, verify_steps=args.verify_steps)
    _write_json(out / "summary.json", s)
    if s["status"] == "invalid_start":
        print(f"{cfg.model.name}: no valid gait to start from: {s['reason']} -> {out}/summary.json")
        return 1
    (out / "optimized.toml").write_text(optimize.config_text(cfg, s))
    plots.history(s["history"], out / "history.png")
    fin, ini = s["final"], s["initial"]
    v = fin.get("verification") or {}
    if v:
        plots.spectrum({"start": [complex(*e) for e in ini["eigenvalues"]],
                        "final": [complex(*e) for e in v["eigenvalues"]]},
                       out / "eigenvalues.png", title="step-map eigenvalues, start and final")
        for label, rec in (("start", ini), ("final", {**fin, "state": v["state"]})):
            p = replace(cfg.params, **rec["params"])
            info = runs.step_jit(cfg.model, jnp.asarray(rec["state"]), p, cfg.solver)[1]
            segs, _ = runs.segments_of(cfg.model, p, cfg.solver, [info])
            plots.angles(cfg.model, segs, out / f"angles_{label}.png", title=f"{label} gait: one period")
    print(f"{cfg.model.name}: {s['status']}; objective {ini['objective']:.5g} -> {fin['objective']:.5g}, "
          f"spectral radius {ini['spectral_radius']:.4f} -> {fin['spectral_radius']:.4f}; re-simulated: "
          f"{v.get('status')}, {v.get('walk', {}).get('steps_completed')} steps -> {out}/summary.json")
    return 0


def _part(args):
    """``(K, P)`` of ``--part K/P`` (None without it); checks ``--max-chunks``."""
    if args.max_chunks is not None and args.max_chunks < 1:
        raise ConfigError(f"--max-chunks: must be >= 1, got {args.max_chunks}")
    if args.part is None:
        return None
    k, _, n = args.part.partition("/")
    if not (k.isdigit() and n.isdigit() and int(k) < int(n)):
        raise ConfigError(f"--part: expected K/P with 0 <= K < P (e.g. 0/2), got {args.part!r}")
    return int(k), int(n)


def cmd_basin(args) -> int:
    from . import basin

    part = _part(args)
    cfg = load(args.config, tuple(args.set))
    basin.spec(cfg)  # config errors before any compiling
    out = _out(args, "basin")
    s = basin.run(cfg, out, max_chunks=args.max_chunks, part=part)
    if s is None:
        print(f"basin: stopped with chunks left; run the same command again to resume -> {out}")
        return 0
    radii = s.get("survival", {}).get("radii", [])
    curve = ", ".join(f"{r['radius']:g}: {r['fraction_converged']:.3f}" for r in radii)
    print(f"{cfg.model.name}: {s['n']} states, {s['fraction_converged']:.3f} converged"
          f"{f' (by radius: {curve})' if curve else ''} in {s['wall_time_s']:.0f} s -> {out}/summary.json")
    return 0


def cmd_search(args) -> int:
    from . import search

    part = _part(args)
    cfg = load(args.config, tuple(args.set))
    base_dir = Path(args.config).parent
    search.spec(cfg, base_dir)  # config errors before any compiling
    out = _out(args, "search")
    s = search.run(cfg, out, base_dir, part=part, max_chunks=args.max_chunks)
    if s is None:
        print(f"search: stopped with chunks left; run the same command again to resume -> {out}")
        return 0
    best = s["best"]
    b = "no gait" if best is None else (f"most stable rho {best['spectral_radius']:.4g} at "
                                       + ", ".join(f"{k} = {v:.4g}" for k, v in best["params"].items()))
    print(f"{cfg.model.name}: {s['n_points']} points, {s['counts'].get('converged', 0)} with a gait, "
          f"{s['n_stable_points']} stable, {len(s['families'])} families; {b} "
          f"({s['wall_time_s']:.0f} s) -> {out}/summary.json")
    return 0


def cmd_params(args) -> int:
    try:
        module = models.get(args.model)
    except ValueError as e:
        raise ConfigError(f"model: {e}") from None
    for n, s in specs(module.Params).items():
        print(f"{n:14s} {s['default']:<14.6g} {s['doc']}")
    return 0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="jaxwalk", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    for name, fn, helptext in (
        ("simulate", cmd_simulate, "walk some steps from the config's initial state"),
        ("fixedpoint", cmd_fixedpoint, "Newton for a periodic gait; its eigenvalues"),
    ):
        sp = sub.add_parser(name, help=helptext)
        sp.add_argument("config", help="TOML config (see configs/)")
        sp.add_argument("--out", help="output folder (default out/<config>/<command>)")
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config value, e.g. params.slope=0.05")
        sp.set_defaults(fn=fn)
    sub.choices["simulate"].add_argument("--steps", type=int, help="number of steps (overrides simulate.steps)")
    sp = sub.add_parser("continue", help="continue the gait in one parameter; bifurcation picture")
    sp.add_argument("config")
    sp.add_argument("--param", required=True, help="a params field, e.g. gamma or slope")
    sp.add_argument("--from", dest="start", type=float, required=True)
    sp.add_argument("--to", dest="stop", type=float, required=True)
    sp.add_argument("--points", type=int, default=21, help="nominal number of points (default 21)")
    sp.add_argument("--out", help="output folder (default out/<config>/continue)")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    sp.set_defaults(fn=cmd_continue)
    sp = sub.add_parser("reproduce", help="the paper's biped beside the paper: figures and REPRODUCTION.md")
    sp.add_argument("config", nargs="?", default="configs/paper_original.toml")
    sp.add_argument("--out", help="output folder (default out/<config>/reproduce)")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    sp.add_argument("--gamma-to", type=float, default=0.04, help="end of the gamma branch (default 0.04)")
    sp.add_argument("--points", type=int, default=9, help="nominal points on the branch (default 9)")
    sp.add_argument("--steps", type=int, default=10, help="steps to walk from the initial condition")
    sp.set_defaults(fn=cmd_reproduce)
    sp = sub.add_parser("optimize", help="tune gains and physical constants with optax ([optimize] table)")
    sp.add_argument("config")
    sp.add_argument("--out", help="output folder (default out/<config>/optimize)")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    sp.add_argument("--verify-steps", type=int, default=50,
                    help="steps walked when re-simulating the final gait from scratch (default 50; 0: none)")
    sp.set_defaults(fn=cmd_optimize)
    for name, fn, helptext, part in (
        ("basin", cmd_basin, "basins of attraction: 2-D slices, survival curve ([basin] table)",
         "split a run over independent jobs; the one that finds no chunk missing writes the outputs"),
        ("search", cmd_search, "batched Newton over a box of parameters: where gaits exist, are stable, "
         "and their families ([search] table)", "of each pass; rerun once every part is done to go on"),
    ):
        sp = sub.add_parser(name, help=helptext)
        sp.add_argument("config")
        sp.add_argument("--out", help=f"output folder (default out/<config>/{name}); rerun to resume")
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
        sp.add_argument("--max-chunks", type=int, help="stop after this many new chunks (resume later)")
        sp.add_argument("--part", metavar="K/P", help=f"run only the chunks i with i mod P = K ({part})")
        sp.set_defaults(fn=fn)
    sp = sub.add_parser("params", help="list a model's parameters, defaults and bounds")
    sp.add_argument("model")
    sp.set_defaults(fn=cmd_params)
    return ap


def _compilation_cache():
    """Keep every compiled program on disk, however fast it compiled (a run has
    a hundred small ones besides the step map): ``$JAXWALK_CACHE`` (default
    ``~/.cache/jaxwalk/xla``; empty: off)."""
    import jax

    path = os.environ.get("JAXWALK_CACHE", str(Path.home() / ".cache" / "jaxwalk" / "xla"))
    if path and not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    _compilation_cache()
    try:
        if getattr(args, "steps", None) is not None and args.steps < 1:
            raise ConfigError(f"--steps: must be >= 1, got {args.steps}")
        return args.fn(args)
    except ConfigError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
