"""What each command computes, as plain data (dicts of floats, lists, strings).

The CLI parses arguments and writes files; this module runs the analyses and
shapes their results into ``summary.json`` content and plot segments.
"""

import time

import jax.numpy as jnp
import numpy as np

from .analysis.continuation import Branch, continue_gait
from .analysis.fixedpoint import eigenvalues, find_gait, gait_status
from .config import Config, check_continuation
from .simulate import approach, trajectory, walk
from .progress import note
from .status import OK, name


def finite_or_none(v):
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
                key: [finite_or_none(np.min(v)), finite_or_none(np.max(v))]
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
    note(f"{model.name}: compiling the step map (cached: the next run loads it) and walking {steps} steps ...")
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


def failure_of(model, info) -> dict | None:
    """``{"domain", "time", "state"}`` where a step failed (``None`` if it did not)."""
    if int(info.status) == OK:
        return None
    return _step_record(model, None, 0, None, info)["failure"]


def fixedpoint(cfg: Config, config_path: str = "CONFIG"):
    """Newton from the config's initial state; eigenvalues at the result. Returns
    ``(summary, gait, step info at the gait)``. Without a gait (``status`` not
    ``converged``) the eigenvalues, period and step length are ``None``, ``failure``
    says where the step from the last iterate failed and ``hint`` what to try."""
    model, p, solver = cfg.model, cfg.params, cfg.solver
    fp = cfg.settings["fixedpoint"]
    t = time.time()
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
        "durations": _named(model.domain_names, info.durations) if ok else None,
        "step_length": float(model.step_length(info, p)) if ok else None,
        "eigenvalues": [[float(e.real), float(e.imag)] for e in eig] if ok else None,
        "eigenvalue_magnitudes": [float(abs(e)) for e in eig] if ok else None,
        "spectral_radius": float(np.max(np.abs(eig))) if ok and eig.size else None,
        "stable": bool(ok and np.max(np.abs(eig)) < 1.0),
        "wall_time_s": time.time() - t,
        "config": cfg.raw,
    }
    if not ok:
        summary["hint"] = (f"Newton from [initial] found none; give a better [initial], follow a gait from "
                           f"parameters that have one (jaxwalk continue {config_path} --param NAME --from A --to B) "
                           f"or look for one (jaxwalk search, a [search] table)")
    return summary, gait, info


def why(summary: dict) -> str:
    """One phrase: why a summary holds no gait (its status, the failure's domain and time)."""
    f = summary.get("failure")
    if f:
        return f"{summary['status']} in domain {f['domain']} at t = {f['time']:.3g} s"
    r = summary.get("residual")
    return f"{summary['status']} (residual {r:.3g})" if r is not None else summary["status"]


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
        **({} if branch.values else {"hint": "no gait on the whole interval: start where `jaxwalk fixedpoint` "
                                              "converges (--from that value), or give a better [initial]"}),
        "config": cfg.raw,
    }


def continuation(cfg: Config, name: str, start: float, stop: float, points: int, callback=None):
    """Continue the config's gait (Newton from its initial state at ``name = start``)
    to ``name = stop``. ``callback(summary)`` after every point."""
    check_continuation(cfg, name, start, stop, points)
    fp = cfg.settings["fixedpoint"]
    note(f"{cfg.model.name}: continuing in {name} from {start:g} to {stop:g} (the first point compiles) ...")

    def cb(b):
        if b.values:
            rho = [float(np.max(np.abs(e))) for e in b.eigenvalues]
            note(f"  {len(b.values)} points, {name} in [{min(b.values):.6g}, {max(b.values):.6g}], "
                 f"spectral radius {min(rho):.4f} to {max(rho):.4f}")
        if callback is not None:
            callback(branch_summary(cfg, b))

    branch = continue_gait(cfg.model, cfg.initial, cfg.params, cfg.solver, name, start, stop, points,
                           fp["tol"], fp["max_iter"], callback=cb)
    return branch_summary(cfg, branch), branch
