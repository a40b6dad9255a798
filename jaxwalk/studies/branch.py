"""``jaxwalk continue``: follow the config's gait in one parameter (natural
continuation, the step size adapted); each point's fixed point and eigenvalues,
the bifurcations between points, the bifurcation picture. The summary is
rewritten after every point, so an interrupted run keeps the branch so far."""

import math
from dataclasses import dataclass

from ..config import Config, ConfigError, load, number
from ..store import write_json
from . import clear, finished


@dataclass(frozen=True)
class Job:
    cfg: Config
    param: str
    start: float
    stop: float
    points: int


def check(cfg: Config, name: str, start: float, stop: float, points: int):
    """``ConfigError`` unless ``--param name --from start --to stop --points points`` make sense."""
    spec = cfg.schema["params"]
    if name not in spec:
        raise ConfigError(f"--param {name}: not a parameter of {cfg.model_name} (one of {', '.join(spec)})")
    for label, v in (("--from", start), ("--to", stop)):
        s = spec[name]
        if not math.isfinite(v) or (s["lo"] is not None and v < s["lo"]) or (s["hi"] is not None and v > s["hi"]):
            raise ConfigError(f"{label} {v}: outside the range of params.{name} ({s['lo']}, {s['hi']}]")
    if start == stop:
        raise ConfigError("--from and --to must differ")
    number("--points", points, "int", 2, 10_000, open_lo=False)


def job(args) -> Job:
    cfg = load(args.config, tuple(args.set))
    check(cfg, args.param, args.start, args.stop, args.points)
    return Job(cfg, args.param, args.start, args.stop, args.points)


def summary_of(cfg: Config, branch) -> dict:
    """A :class:`~jaxwalk.analysis.continuation.Branch` as ``summary.json`` content."""
    import numpy as np

    return {
        "command": "continue",
        "model": cfg.model.name,
        "param": branch.param,
        "coordinates": list(cfg.model.section.coordinates),
        "values": branch.values,
        "states": [[float(v) for v in z] for z in branch.states],
        "residuals": branch.residuals,
        "eigenvalues": [[[float(e.real), float(e.imag)] for e in ev] for ev in branch.eigenvalues],
        "spectral_radius": [float(np.max(np.abs(ev))) for ev in branch.eigenvalues],
        "stable": [bool(np.max(np.abs(ev)) < 1) for ev in branch.eigenvalues],
        "bifurcations": branch.bifurcations,
        "end": branch.end,
        **({} if branch.values else {"hint": "no gait on the whole interval: start where `jaxwalk fixedpoint` "
                                              "converges (--from that value), or give a better [initial]"}),
        "config": cfg.raw,
    }


def run(job: Job, out=None):
    """Continue the config's gait (Newton from its initial state at ``param = start``)
    to ``param = stop``. With ``out``, the summary so far is written there after
    every point. **Returns:** the :class:`~jaxwalk.analysis.continuation.Branch`."""
    import numpy as np

    from ..analysis.continuation import continue_gait
    from ..progress import note

    cfg, name = job.cfg, job.param
    fp = cfg.settings["fixedpoint"]
    note(f"{cfg.model.name}: continuing in {name} from {job.start:g} to {job.stop:g} (the first point compiles) ...")

    def cb(b):
        if b.values:
            rho = [float(np.max(np.abs(e))) for e in b.eigenvalues]
            note(f"  {len(b.values)} points, {name} in [{min(b.values):.6g}, {max(b.values):.6g}], "
                 f"spectral radius {min(rho):.4f} to {max(rho):.4f}")
        if out is not None:
            write_json(out / "summary.json", summary_of(cfg, b))

    return continue_gait(cfg.model, cfg.initial, cfg.params, cfg.solver, name, job.start, job.stop, job.points,
                         fp["tol"], fp["max_iter"], callback=cb)


def report(job: Job, branch, out) -> str:
    from .. import plots

    cfg, s = job.cfg, summary_of(job.cfg, branch)
    if branch.values:
        plots.bifurcation(branch, cfg.model.section.coordinates, out / "bifurcation.png",
                          model=cfg.model, param_doc=cfg.schema["params"][job.param]["doc"])
    else:
        clear(out, "bifurcation.png")
    write_json(out / "summary.json", finished(s))
    return (f"{cfg.model.name}: {len(branch.values)} points in {job.param} "
            f"[{job.start} -> {job.stop}], {sum(s['stable'])} stable, "
            f"{len(branch.bifurcations)} bifurcations; {branch.end} -> {out}/summary.json")
