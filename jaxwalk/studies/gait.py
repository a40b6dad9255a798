"""``jaxwalk fixedpoint``: Newton for a periodic gait from the config's initial
state; its eigenvalues, period, durations and step length; one period's angles,
stick figures and the spectrum, and where the model has feasibility margins the
ground reactions along the step (``ground.png``). No gait is an answer: its status, where the last
step failed and what to try."""

from dataclasses import dataclass

from ..config import Config, load
from ..store import write_json
from . import clear, finished

FIGURES = ("angles.png", "stick.png", "eigenvalues.png", "ground.png")


@dataclass(frozen=True)
class Job:
    cfg: Config
    config_path: str  # the config as the user named it (for the hint)


@dataclass(frozen=True)
class GaitResult:
    summary: dict
    segments: list | None  # one period's plot segments (None: no gait)
    offsets: list | None
    ground: list | None = None  # the step's dense samples, for a model with feasibility margins


def job(args) -> Job:
    return Job(load(args.config, tuple(args.set)), str(args.config))


def run(job: Job, out=None) -> GaitResult:
    """**Returns:** the summary (``status``: ``converged`` or why not; at a gait its
    ``state``, ``eigenvalues``, ``spectral_radius``, ``period``, ``durations``,
    ``step_length``, and for a model with feasibility margins its ``feasibility``
    block, :func:`~jaxwalk.studies.records.feasibility_of`) and one period's plot
    segments."""
    import jax.numpy as jnp
    import numpy as np

    from ..analysis.fixedpoint import eigenvalues, find_gait, gait_status
    from ..progress import note
    from ..simulate import trajectory
    from .records import durations_of, failure_of, feasibility_of, finite_or_none, named, segments_of, sequence_of

    cfg = job.cfg
    model, p, solver = cfg.model, cfg.params, cfg.solver
    fp = cfg.settings["fixedpoint"]
    note(f"{model.name}: compiling the step map and its Jacobian (cached: the next run loads them) ...")

    def show(k, residual, status):
        note(f"  Newton {k}: |P(z) - z| = {residual:.3e}" + ("" if status == "ok" else f", step {status}"))

    gait = find_gait(model, cfg.initial, p, solver, fp["tol"], fp["max_iter"], callback=show)
    info = gait.info
    status = gait_status(gait, fp["tol"])
    ok = status == "converged"
    eig = eigenvalues(gait.jacobian) if ok else None
    summary = {
        "command": "fixedpoint",
        "model": model.name,
        "coordinates": list(model.section.coordinates),
        "status": status,
        "state": [float(v) for v in gait.z] if ok else None,
        "initial_guess": [float(v) for v in cfg.initial],
        "residual": finite_or_none(gait.residual),
        "iterations": int(gait.iterations),
        "failure": failure_of(model, info),
        "period": float(jnp.sum(info.durations)) if ok else None,
        "durations": durations_of(model, info) if ok else None,
        **({} if model.table.cycle else {"sequence": sequence_of(model, info) if int(info.status) == 0 else None}),
        "step_length": float(model.step_length(info, p)) if ok else None,
        "eigenvalues": [[float(e.real), float(e.imag)] for e in eig] if ok else None,
        "eigenvalue_magnitudes": [float(abs(e)) for e in eig] if ok else None,
        "spectral_radius": float(np.max(np.abs(eig))) if ok and eig.size else None,
        "stable": bool(ok and np.max(np.abs(eig)) < 1.0),
        "config": cfg.raw,
    }
    feasibility = feasibility_of(model, gait.z, p, solver) if ok else None
    if feasibility is not None:
        summary["feasibility"] = feasibility
    if not ok:
        summary["hint"] = (f"Newton from [initial] found none; give a better [initial], follow a gait from "
                           f"parameters that have one (jaxwalk continue {job.config_path} --param NAME --from A --to B) "
                           f"or look for one (jaxwalk search, a [search] table)")
        return GaitResult(summary, None, None)
    segs, offsets = segments_of(model, p, solver, [info])
    ground = None if feasibility is None else trajectory(model, info, p, solver, 60)
    return GaitResult(summary, segs, offsets, ground)


def report(job: Job, g: GaitResult, out) -> str:
    from .. import plots
    from .records import why

    cfg, s = job.cfg, g.summary
    if s["status"] != "converged":
        clear(out, *FIGURES)
        write_json(out / "summary.json", finished(s))
        return f"{cfg.model.name}: no gait: {why(s)}; {s['hint']} -> {out}/summary.json"
    plots.angles(cfg.model, g.segments, out / "angles.png", title=f"{cfg.model.name}: one period of the gait")
    plots.strip(cfg.model, cfg.params, g.segments, g.offsets, out / "stick.png", slope=cfg.model.slope(cfg.params),
                frames_per_domain=6)
    plots.spectrum([complex(*e) for e in s["eigenvalues"]], out / "eigenvalues.png")
    if g.ground is not None:
        feasible = "feasible" if s["feasibility"]["feasible"] else "not feasible: " + ", ".join(
            s["feasibility"]["violated"])
        plots.ground(cfg.model, g.ground, out / "ground.png", title=f"{cfg.model.name}: ground reactions ({feasible})")
    else:
        clear(out, "ground.png")
    write_json(out / "summary.json", finished(s))
    mags = ", ".join(f"{m:.4g}" for m in s["eigenvalue_magnitudes"])
    return (f"{cfg.model.name}: {s['status']}, residual {s['residual']:.2e}, "
            f"|eig| = [{mags}] -> {out}/summary.json")
