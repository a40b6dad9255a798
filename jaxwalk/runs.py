"""What each command computes, as plain data (dicts of floats, lists, strings).

The CLI parses arguments and writes files; this module runs the analyses and
shapes their results into ``summary.json`` content and plot segments.
"""

import time

import jax.numpy as jnp
import numpy as np

from .analysis.continuation import Branch, continue_gait
from .analysis.fixedpoint import eigenvalues, find_gait, gait_status
from .config import Config, ConfigError
from .simulate import approach, step_jit, trajectory, walk  # noqa: F401  (step_jit: cli)
from .status import OK, name


def _finite(v):
    """A float for JSON; ``None`` where it is not finite (e.g. the residual of a
    failed step)."""
    v = float(v)
    return v if np.isfinite(v) else None


def _named(names, values) -> dict:
    return {n: float(v) for n, v in zip(names, np.asarray(values))}


def _step_record(model, p, k, z_next, info) -> dict:
    names = model.domain_names[info.first :]
    rec = {
        "step": k,
        "status": name(info.status),
        "durations": _named(names, info.durations),
        "period": float(jnp.sum(info.durations)),
    }
    if int(info.status) == OK:
        rec["state"] = _named(model.section.coordinates, z_next)
        rec["step_length"] = float(model.step_length(info, p))
    else:
        i = int(info.failed_domain)
        d, j = model.domains[i], i - info.first
        x = info.x_exit[j]
        n = len(d.coordinates)
        rec["failure"] = {
            "domain": d.name,
            "time": float(info.t_entry[j] + info.durations[j]),
            "state": {**_named(d.coordinates, x[:n]), **_named([f"{c}_dot" for c in d.coordinates], x[n:])},
        }
    return rec


def segments_of(model, p, solver, infos, n=40, extremes=None):
    """Plot segments ``(step, domain, ts, xs)`` and stance offsets of a walk. If
    ``extremes`` is a list, one dict per step is appended to it:
    ``{domain: {output: [min, max]}}`` over the sampled trajectory, for every scalar
    output of the domain (energy, power, and for the biped the ground reactions:
    normal force, friction ratio, centre of pressure, multipliers ...)."""
    segs, offsets, t0, origin = [], [], 0.0, np.zeros(2)
    for k, info in enumerate(infos):
        offsets.append(origin.copy())
        per = {}
        for i, ts, xs, outs in trajectory(model, info, p, solver, n):
            segs.append((k, i, np.asarray(ts) + t0, np.asarray(xs)))
            per[model.domains[i].name] = {
                key: [_finite(np.min(v)), _finite(np.max(v))]
                for key, v in ((key, np.asarray(v)) for key, v in outs.items()) if v.ndim == 1
            }
        if extremes is not None:
            extremes.append(per)
        t0 += float(jnp.sum(info.durations))
        origin = origin + np.asarray(model.advance(info, p))
    return segs, offsets


def simulate(cfg: Config, steps: int | None = None):
    """Walk ``steps`` steps from the config's initial state. Returns
    ``(summary, infos)``."""
    model, p, solver = cfg.model, cfg.params, cfg.solver
    steps = steps or cfg.settings["simulate"]["steps"]
    t = time.time()
    z0, infos, records = cfg.initial, [], []
    if cfg.start is not None:  # first return to the section from a state off it
        z0, info = approach(model, cfg.start[0], cfg.start[1], p, solver)
        infos.append(info)
        records.append({**_step_record(model, p, 0, z0, info), "approach": True})
    if not records or records[0]["status"] == "ok":
        zs, more = walk(model, z0, p, solver, steps)
        infos += more
        records += [_step_record(model, p, k + 1, zs[min(k + 1, len(zs) - 1)], info) for k, info in enumerate(more)]
    status = records[-1]["status"] if records else "ok"
    summary = {
        "command": "simulate",
        "model": model.name,
        "coordinates": list(model.section.coordinates),
        "domains": list(model.domain_names),
        "initial_state": None if cfg.start else _named(model.section.coordinates, cfg.initial),
        "start": cfg.raw.get("start"),
        "steps_requested": steps,
        "steps_completed": sum(r["status"] == "ok" and not r.get("approach") for r in records),
        "status": status,
        "steps": records,
        "wall_time_s": time.time() - t,
        "config": cfg.raw,
    }
    return summary, infos


def fixedpoint(cfg: Config):
    """Newton from the config's initial state; eigenvalues at the result. Returns
    ``(summary, gait, step info at the gait)``."""
    model, p, solver = cfg.model, cfg.params, cfg.solver
    fp = cfg.settings["fixedpoint"]
    t = time.time()
    gait = find_gait(model, cfg.initial, p, solver, fp["tol"], fp["max_iter"])
    info = gait.info
    eig = eigenvalues(gait.jacobian)
    status = gait_status(gait, fp["tol"])
    summary = {
        "command": "fixedpoint",
        "model": model.name,
        "coordinates": list(model.section.coordinates),
        "state": [float(v) for v in gait.z],
        "initial_guess": [float(v) for v in cfg.initial],
        "residual": _finite(gait.residual),
        "status": status,
        "iterations": int(gait.iterations),
        "period": float(jnp.sum(info.durations)),
        "durations": _named(model.domain_names, info.durations),
        "step_length": float(model.step_length(info, p)),
        "eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
        "eigenvalue_magnitudes": [float(abs(e)) for e in eig],
        "spectral_radius": float(np.max(np.abs(eig))) if eig.size else 0.0,
        "stable": bool(status == "converged" and np.max(np.abs(eig)) < 1.0),
        "wall_time_s": time.time() - t,
        "config": cfg.raw,
    }
    return summary, gait, info


def branch_summary(cfg: Config, branch: Branch) -> dict:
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
        "config": cfg.raw,
    }


def continuation(cfg: Config, name: str, start: float, stop: float, points: int, callback=None):
    """Continue the config's gait (Newton from its initial state at ``name = start``)
    to ``name = stop``. ``callback(summary)`` after every point."""
    from .params import specs

    spec = specs(type(cfg.params))
    if name not in spec:
        raise ConfigError(f"--param {name}: not a parameter of {cfg.model_name} (one of {', '.join(spec)})")
    for label, v in (("--from", start), ("--to", stop)):
        s = spec[name]
        if not np.isfinite(v) or (s["lo"] is not None and v < s["lo"]) or (s["hi"] is not None and v > s["hi"]):
            raise ConfigError(f"{label} {v}: outside the range of params.{name} ({s['lo']}, {s['hi']}]")
    if start == stop or points < 2:
        raise ConfigError("--from and --to must differ, and --points be >= 2")
    fp = cfg.settings["fixedpoint"]
    cb = None if callback is None else (lambda b: callback(branch_summary(cfg, b)))
    branch = continue_gait(cfg.model, cfg.initial, cfg.params, cfg.solver, name, start, stop, points,
                           fp["tol"], fp["max_iter"], callback=cb)
    return branch_summary(cfg, branch), branch
