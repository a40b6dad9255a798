"""``jaxwalk simulate``: walk some steps from the config's initial state (or from
its ``[start]``, a state off the section); each step's durations, state, failure
and the extremes of every domain output; the angles, a stick-figure strip and an
animation of the first steps (``walk.gif``)."""

from dataclasses import dataclass

from ..config import SECTIONS, Config, ConfigError, load
from ..store import write_json
from . import clear, finished

MAX_STEPS = SECTIONS["simulate"]["steps"][2][1]
GIF_STEPS = 5  # walk.gif shows the first steps only (a GIF of 200 steps takes minutes to write)


@dataclass(frozen=True)
class Job:
    cfg: Config
    steps: int  # steps to walk


@dataclass(frozen=True)
class Walk:
    summary: dict
    segments: list  # (step, domain, ts, xs) per domain of each step (jaxwalk.plots)
    offsets: list  # stance-foot position per step


def job(args) -> Job:
    if args.steps is not None and not 1 <= args.steps <= MAX_STEPS:
        raise ConfigError(f"--steps: must be in [1, {MAX_STEPS}], got {args.steps}")
    cfg = load(args.config, tuple(args.set))
    return Job(cfg, args.steps or cfg.settings["simulate"]["steps"])


def steps_of(cfg: Config, steps: int) -> tuple[list, list]:
    """Walk ``steps`` steps from ``cfg``'s initial state (after the approach from its
    ``[start]``, if any). **Returns:** ``(records, infos)``: a plain-data record and
    the :class:`~jaxwalk.simulate.StepInfo` of each step, until one fails."""
    from ..simulate import approach, walk
    from .records import step_record

    model, p, solver = cfg.model, cfg.params, cfg.solver
    z0, infos, records = cfg.initial, [], []
    if cfg.start is not None:  # first return to the section from a state off it
        z0, info = approach(model, cfg.start[0], cfg.start[1], p, solver)
        infos.append(info)
        records.append({**step_record(model, p, 0, z0, info), "approach": True})
    if not records or records[0]["status"] == "ok":
        zs, more = walk(model, z0, p, solver, steps)
        infos += more
        records += [step_record(model, p, k + 1, zs[min(k + 1, len(zs) - 1)], info) for k, info in enumerate(more)]
    return records, infos


def summary_of(cfg: Config, steps: int, records: list) -> dict:
    from .records import named

    model = cfg.model
    return {
        "command": "simulate",
        "model": model.name,
        "coordinates": list(model.section.coordinates),
        "domains": list(model.domain_names),
        "initial_state": None if cfg.start else named(model.section.coordinates, cfg.initial),
        "start": cfg.raw.get("start"),
        "steps_requested": steps,
        "steps_completed": sum(r["status"] == "ok" and not r.get("approach") for r in records),
        "status": records[-1]["status"] if records else "ok",
        "steps": records,
        "config": cfg.raw,
    }


def run(job: Job, out=None) -> Walk:
    """**Returns:** the summary (``steps_completed``, ``status``, per-step records with
    ``outputs``: ``{domain: {output: [min, max]}}``; for a model with feasibility
    margins the first step's ``feasibility`` block) and the walk's plot segments."""
    from ..progress import note
    from .records import feasibility_of, segments_of

    cfg = job.cfg
    note(f"{cfg.model.name}: compiling the step map (cached: the next run loads it) and walking {job.steps} steps ...")
    records, infos = steps_of(cfg, job.steps)
    extremes = []
    segs, offsets = segments_of(cfg.model, cfg.params, cfg.solver, infos, extremes=extremes)
    for rec, ext in zip(records, extremes):
        rec["outputs"] = ext
    summary = summary_of(cfg, job.steps, records)
    if cfg.start is None and records and records[0]["status"] == "ok":  # the first step's, from [initial]
        feasibility = feasibility_of(cfg.model, cfg.initial, cfg.params, cfg.solver)
        if feasibility is not None:
            summary["feasibility"] = feasibility
    return Walk(summary, segs, offsets)


def report(job: Job, w: Walk, out) -> str:
    from .. import plots

    cfg, s = job.cfg, w.summary
    plots.angles(cfg.model, w.segments, out / "angles.png")
    plots.strip(cfg.model, cfg.params, w.segments, w.offsets, out / "stick.png", slope=cfg.model.slope(cfg.params))
    first = [g for g in w.segments if g[0] < GIF_STEPS]
    if first:
        plots.animate(cfg.model, cfg.params, first, w.offsets, out / "walk.gif", slope=cfg.model.slope(cfg.params),
                      frames_per_domain=6)
    else:
        clear(out, "walk.gif")
    write_json(out / "summary.json", finished(s))
    return (f"{cfg.model.name}: {s['steps_completed']}/{s['steps_requested']} steps, "
            f"status {s['status']} -> {out}/summary.json")
