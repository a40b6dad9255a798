"""``jaxwalk simulate | fixedpoint | continue | reproduce | optimize | basin | search | params``: parse, call :mod:`jaxwalk.runs`, write.

A bad input (arguments, config, ``--set``, ``--out``) prints one line and exits 2,
before JAX is imported or anything is written. A walker with no gait is an answer
(exit 0, its status in ``summary.json``), not an error. Interrupted (Ctrl-C, SIGTERM):
one line, exit 130 / 143; basin, search and optimize resume when rerun.
"""

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from .config import SECTIONS, ConfigError, check_continuation, load
from .store import write_json

RESUMABLE = ("basin", "search", "optimize")
MAX_STEPS = SECTIONS["simulate"]["steps"][2][1]
STARTED = time.time()  # the command's start: reset by main()


def _finished(summary: dict) -> dict:
    """``summary`` with ``wall_time_s`` the whole command's so far (imports included)."""
    return {**summary, "wall_time_s": time.time() - STARTED}


def out_dir(args, command) -> Path:
    """The output folder of ``args.out`` (default ``out/<config>/<command>``), created;
    ``ConfigError`` (``--out: ...``) if it cannot be. Called once the input is
    checked and before any work, so it also turns the compilation cache on."""
    out = Path(args.out) if args.out else Path("out") / Path(args.config).stem / command
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r}: exists and is not a folder")
    above = out
    while not above.exists() and above != above.parent:
        above = above.parent
    if not above.is_dir():
        raise ConfigError(f"--out {str(out)!r}: {str(above)!r} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".jaxwalk-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"--out {str(out)!r}: cannot write there ({e.strerror or e})") from None
    _compilation_cache()
    return out


def _clear(out: Path, *names):
    """Remove figures a previous run left in ``out`` that this run does not draw."""
    for n in names:
        (out / n).unlink(missing_ok=True)


def _slope(cfg) -> float:
    return float(cfg.raw["params"].get("slope", 0.0))


def cmd_simulate(args) -> int:
    if args.steps is not None and not 1 <= args.steps <= MAX_STEPS:
        raise ConfigError(f"--steps: must be in [1, {MAX_STEPS}], got {args.steps}")
    cfg = load(args.config, tuple(args.set))
    out = out_dir(args, "simulate")
    from . import plots, runs

    summary, infos = runs.simulate(cfg, args.steps)
    extremes = []
    segs, offsets = runs.segments_of(cfg.model, cfg.params, cfg.solver, infos, extremes=extremes)
    for rec, ext in zip(summary["steps"], extremes):
        rec["outputs"] = ext
    plots.angles(cfg.model, segs, out / "angles.png")
    plots.strip(cfg.model, cfg.params, segs, offsets, out / "stick.png", slope=_slope(cfg))
    write_json(out / "summary.json", _finished(summary))
    print(f"{cfg.model.name}: {summary['steps_completed']}/{summary['steps_requested']} steps, "
          f"status {summary['status']} -> {out}/summary.json")
    return 0


def cmd_fixedpoint(args) -> int:
    cfg = load(args.config, tuple(args.set))
    out = out_dir(args, "fixedpoint")
    from . import plots, runs

    summary, gait, info = runs.fixedpoint(cfg, config_path=args.config)
    figures = ("angles.png", "stick.png", "eigenvalues.png")
    if summary["status"] != "converged":
        _clear(out, *figures)
        write_json(out / "summary.json", _finished(summary))
        print(f"{cfg.model.name}: no gait: {runs.why(summary)}; {summary['hint']} -> {out}/summary.json")
        return 0
    segs, offsets = runs.segments_of(cfg.model, cfg.params, cfg.solver, [info])
    plots.angles(cfg.model, segs, out / "angles.png", title=f"{cfg.model.name}: one period of the gait")
    plots.strip(cfg.model, cfg.params, segs, offsets, out / "stick.png", slope=_slope(cfg), frames_per_domain=6)
    plots.spectrum([complex(*e) for e in summary["eigenvalues"]], out / "eigenvalues.png")
    write_json(out / "summary.json", _finished(summary))
    mags = ", ".join(f"{m:.4g}" for m in summary["eigenvalue_magnitudes"])
    print(f"{cfg.model.name}: {summary['status']}, residual {summary['residual']:.2e}, "
          f"|eig| = [{mags}] -> {out}/summary.json")
    return 0


def cmd_continue(args) -> int:
    cfg = load(args.config, tuple(args.set))
    check_continuation(cfg, args.param, args.start, args.stop, args.points)
    out = out_dir(args, "continue")
    from . import plots, runs

    summary, branch = runs.continuation(
        cfg, args.param, args.start, args.stop, args.points,
        callback=lambda s: write_json(out / "summary.json", s),
    )
    if branch.values:
        plots.bifurcation(branch, cfg.model.section.coordinates, out / "bifurcation.png",
                          model=cfg.model, param_doc=cfg.schema["params"][args.param]["doc"])
    else:
        _clear(out, "bifurcation.png")
    write_json(out / "summary.json", _finished(summary))
    stable = sum(summary["stable"])
    print(f"{cfg.model.name}: {len(branch.values)} points in {args.param} "
          f"[{args.start} -> {args.stop}], {stable} stable, "
          f"{len(branch.bifurcations)} bifurcations; {branch.end} -> {out}/summary.json")
    return 0


def cmd_reproduce(args) -> int:
    for flag, v in (("--points", args.points), ("--steps", args.steps)):
        if not 2 <= v <= 1000:
            raise ConfigError(f"{flag}: must be in [2, 1000], got {v}")
    cfg = load(args.config, tuple(args.set))
    if cfg.model_name != "knees_feet":
        raise ConfigError(f"model: reproduce is for the paper's biped (knees_feet), got {cfg.model_name!r}")
    out = out_dir(args, "reproduce")
    from .reproduction import reproduce

    s = reproduce(cfg, out, gamma_to=args.gamma_to, points=args.points, steps=args.steps)
    print(f"reproduce: walk {s['walk']['status']} after {s['walk']['steps_completed']} steps; "
          f"fixed point at gamma {cfg.params.gamma:.3g}: {s['fixed_point_at_gamma']['status']}; "
          f"branch: {len(s['branch']['values'])} points -> {out}/REPRODUCTION.md ({s['wall_time_s']:.0f} s)")
    return 0


def cmd_optimize(args) -> int:
    if not 0 <= args.verify_steps <= MAX_STEPS:
        raise ConfigError(f"--verify-steps: must be in [0, {MAX_STEPS}], got {args.verify_steps}")
    cfg = load(args.config, tuple(args.set))
    from .problem import problem

    problem(cfg)  # config errors before JAX
    out = out_dir(args, "optimize")
    import jax.numpy as jnp

    from . import optimize, plots, runs
    from .params import replace
    from .simulate import step_jit

    s = optimize.run(cfg, out, verify_steps=args.verify_steps)
    if s["status"] == "invalid_start":
        _clear(out, "optimized.toml", "history.png", "eigenvalues.png", "angles_start.png", "angles_final.png")
        write_json(out / "summary.json", _finished(s))
        print(f"{cfg.model.name}: no gait to start from: {s['reason']} -> {out}/summary.json")
        return 0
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
            info = step_jit(cfg.model, jnp.asarray(rec["state"]), p, cfg.solver)[1]
            segs, _ = runs.segments_of(cfg.model, p, cfg.solver, [info])
            plots.angles(cfg.model, segs, out / f"angles_{label}.png", title=f"{label} gait: one period")
    write_json(out / "summary.json", _finished(s))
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
    part = _part(args)
    cfg = load(args.config, tuple(args.set))
    from . import basin

    basin.spec(cfg)  # config errors before any compiling
    out = out_dir(args, "basin")
    s = basin.run(cfg, out, max_chunks=args.max_chunks, part=part, started=STARTED)
    if s is None:
        print(f"basin: stopped with chunks left; run the same command again to resume -> {out}")
        return 0
    if s["status"] != "converged":
        print(f"{cfg.model.name}: no gait to map the basin of: {s['reason']} -> {out}/summary.json")
        return 0
    radii = s.get("survival", {}).get("radii", [])
    curve = ", ".join(f"{r['radius']:g}: {r['fraction_converged']:.3f}" for r in radii)
    groups = "; ".join(f"slice {i}: {sl['fraction_converged']:.3f}" for i, sl in enumerate(s["slices"]))
    print(f"{cfg.model.name}: {s['n']} states in {s['wall_time_s']:.0f} s; converged: "
          f"{groups}{'; ' if groups and curve else ''}{f'by radius {curve}' if curve else ''} -> {out}/summary.json")
    return 0


def cmd_search(args) -> int:
    part = _part(args)
    cfg = load(args.config, tuple(args.set))
    from . import search

    base_dir = Path(args.config).parent
    search.spec(cfg, base_dir)  # config errors before any compiling
    out = out_dir(args, "search")
    s = search.run(cfg, out, base_dir, part=part, max_chunks=args.max_chunks, started=STARTED)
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
    from . import models

    try:
        spec = models.schema(args.model)["params"]
    except ValueError as e:
        raise ConfigError(f"model: {e}") from None
    print(f"{'name':14s} {'default':<12s} {'range':<24s} description")
    for n, s in spec.items():
        lo = "-inf" if s["lo"] is None else f"{s['lo']:g}"
        hi = "inf" if s["hi"] is None else f"{s['hi']:g}"
        rng = f"{'(' if s['open_lo'] else '['}{lo}, {hi}]"
        print(f"{n:14s} {s['default']:<12.6g} {rng:<24s} {s['doc']}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit 2) like every other bad input."""

    def error(self, message):
        print(f"jaxwalk: error: {' '.join(message.split())} (see: {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="jaxwalk", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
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
    sp = sub.add_parser("params", help="list a model's parameters: default, allowed range, meaning and unit")
    sp.add_argument("model")
    sp.set_defaults(fn=cmd_params)
    for sp in sub.choices.values():
        sp.add_argument("--quiet", action="store_true", help="no progress on stderr (errors and warnings only)")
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


class Interrupted(BaseException):
    """SIGTERM, raised where Python next runs (like Ctrl-C's KeyboardInterrupt)."""


def _terminate(signum, frame):
    raise Interrupted()


def main(argv=None) -> int:
    global STARTED
    STARTED = time.time()
    args = parser().parse_args(argv)
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        try:
            signal.signal(signal.SIGTERM, _terminate)
        except ValueError:  # not the main thread
            pass
    from . import progress

    progress.QUIET = args.quiet
    try:
        return args.fn(args)
    except ConfigError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Interrupted) as e:
        again = "; rerun the same command to resume" if args.command in RESUMABLE else ""
        print(f"jaxwalk: interrupted{again}", file=sys.stderr)
        return 130 if isinstance(e, KeyboardInterrupt) else 143
    except OSError as e:
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        print(f"jaxwalk: error: cannot write{where}: {e.strerror or e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
