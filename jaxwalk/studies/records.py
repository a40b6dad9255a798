"""Records shared by the studies: a step as plain data, where a step failed, why
there is no gait, and the sampled trajectory a figure draws (plain NumPy and
floats, ready for ``summary.json``)."""

import jax.numpy as jnp
import numpy as np

from ..simulate import ran, trajectory
from ..status import NEWTON, OK, name


def finite_or_none(v):
    """A float for JSON; ``None`` where it is not finite (e.g. the residual of a
    failed step)."""
    v = float(v)
    return v if np.isfinite(v) else None


def named(names, values) -> dict:
    return {n: float(v) for n, v in zip(names, np.asarray(values))}


def durations_of(model, info) -> dict:
    """``{mode: seconds}`` over a step's visits (a mode visited twice: the sum), in
    the order first visited."""
    out = {}
    for j, i in ran(info):
        n = model.domain_names[i]
        out[n] = out.get(n, 0.0) + float(info.durations[j])
    return out


def sequence_of(model, info) -> list:
    """The step's visits: ``[{"mode", "entry" (s since the step began), "duration"}, ...]``."""
    return [{"mode": model.domain_names[i], "entry": float(info.t_entry[j]), "duration": float(info.durations[j])}
            for j, i in ran(info)]


def step_record(model, p, k, z_next, info) -> dict:
    rec = {
        "step": k,
        "status": name(info.status),
        "durations": durations_of(model, info),
        "period": float(jnp.sum(info.durations)),
    }
    if not model.table.cycle:
        rec["sequence"] = sequence_of(model, info)
    if int(info.status) == OK:
        rec["state"] = named(model.section.coordinates, z_next)
        rec["step_length"] = float(model.step_length(info, p))
    else:
        rec["failure"] = failure_of(model, info)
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
            per[model.domain_names[i]] = {
                key: [finite_or_none(np.min(v)), finite_or_none(np.max(v))]
                for key, v in ((key, np.asarray(v)) for key, v in outs.items()) if v.ndim == 1
            }
        if extremes is not None:
            extremes.append(per)
        t0 += float(jnp.sum(info.durations))
        origin = origin + np.asarray(model.advance(info, p))
    return segs, offsets


def failure_of(model, info) -> dict | None:
    """``{"domain", "time", "state"}`` where a step failed (``None`` if it did not)."""
    if int(info.status) == OK:
        return None
    j, i = ran(info)[-1]  # the last visit: the one that failed
    modes = model.table
    coords, x = modes.coordinates[i], np.asarray(modes.unpad(info.x_exit[j], i))
    n = len(coords)
    return {
        "domain": modes.names[i],
        "time": float(info.t_entry[j] + info.durations[j]),
        "state": {**named(coords, x[:n]), **named([f"{c}_dot" for c in coords], x[n:])},
    }


def why(summary: dict) -> str:
    """One phrase: why a summary holds no gait (its status and what that means, the
    failure's domain and time)."""
    st = summary["status"]
    said = f"{st} ({NEWTON.message(st)})" if st in NEWTON.code else st
    f = summary.get("failure")
    if f:
        return f"{said} in domain {f['domain']} at t = {f['time']:.3g} s"
    r = summary.get("residual")
    return f"{said}, residual {r:.3g}" if r is not None else said


def feasibility_of(model, z, p, solver, n: int = 41) -> dict | None:
    """The gait's ``feasibility`` block at section state ``z`` (``None`` for a model
    that declares no feasibility margins): ``margins`` (each exact minimum over the
    step's ``n`` samples per domain, >= 0 where feasible), ``smooth`` (their
    softmins, at most the margin), ``violated`` (the margins below 0, or not
    finite) and ``feasible``."""
    import equinox as eqx

    from ..analysis.sensitivity import quantities

    names = () if model.measures is None else model.measures.feasibility
    if not names:
        return None
    every = tuple(names) + tuple(f"smooth_{k}" for k in names)
    q, extra = eqx.filter_jit(quantities)(model, z, p, solver, every, n)
    margins = {k: finite_or_none(q[k]) for k in names}
    violated = [k for k, v in margins.items() if v is None or v < 0.0]
    return {"feasible": int(extra["status"]) == OK and not violated, "violated": violated, "margins": margins,
            "smooth": {k: finite_or_none(q[f"smooth_{k}"]) for k in names}}
