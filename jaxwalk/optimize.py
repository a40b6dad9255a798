"""``jaxwalk optimize``: optax over gains and physical constants, the gait kept valid.

Each iteration: the optimiser proposes a step in box coordinates (projected onto
``[0, 1]^n``); the fixed point is re-found from the IFT predictor
``z + dz*/du du`` (warm start); a trial that fails (no fixed point, a failed
step, a ``require`` bound broken, a non-finite gradient) is halved, up to
``max_halvings`` times, and if all fail the run stops with status ``stuck``.
Every iteration is appended to ``history.jsonl`` and the state to
``checkpoint.eqx``: the same command resumes an interrupted run. With an
``until`` table (``{quantity = [lo, hi]}``) the run stops, status ``reached``, at
the first accepted gait inside every bound (e.g. a stable one).
"""

import json
import math
import os
import sys
import time
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import optax

from .analysis.fixedpoint import eigenvalues, find_gait, gait_status
from .design import evaluate, optimiser, params_at, problem, to_u, valid
from .progress import Progress, note
from .simulate import walk
from .status import OK, name
from .store import hash_of, write_json


def _record(prob, p0, u, ev, it, accepted, halvings, why=None) -> dict:
    p = params_at(prob, p0, u)
    ev_mag = np.sort(np.abs(np.asarray(ev.eigenvalues)))[::-1]
    return {
        "iteration": it,
        "accepted": accepted,
        "halvings": halvings,
        "rejected_because": why,
        "objective": float(ev.value),
        "terms": {k: float(v) for k, v in ev.terms.items()},
        "quantities": {k: float(v) for k, v in ev.quantities.items()},
        "spectral_radius": float(ev.quantities["spectral_radius"]),
        "eigenvalue_magnitudes": [float(v) for v in ev_mag],
        "eigenvalues": [[float(e.real), float(e.imag)] for e in np.asarray(ev.eigenvalues)],
        "params": {k: float(getattr(p, k)) for k in prob.names},
        "u": [float(v) for v in u],
        "state": [float(v) for v in ev.z],
        "residual": float(ev.residual) if math.isfinite(float(ev.residual)) else None,
        "status": name(ev.status),
        "time_s": None,
    }


def verify(cfg, p, z, steps: int = 50) -> dict:
    """Re-simulate from scratch: Newton at ``p`` from ``z``, eigenvalues, then a
    walk of ``steps`` steps from the fixed point."""
    fp = cfg.settings["fixedpoint"]
    g = find_gait(cfg.model, z, p, cfg.solver, fp["tol"], fp["max_iter"])
    ev = eigenvalues(g.jacobian)
    zs, infos = walk(cfg.model, g.z, p, cfg.solver, steps)
    drift = float(np.max(np.abs(np.asarray(zs[-1]) - np.asarray(g.z))))
    return {
        "status": gait_status(g, fp["tol"]),
        "residual": float(g.residual) if math.isfinite(float(g.residual)) else None,
        "state": [float(v) for v in g.z],
        "eigenvalues": [[float(e.real), float(e.imag)] for e in ev],
        "eigenvalue_magnitudes": [float(abs(e)) for e in ev],
        "spectral_radius": float(abs(ev[0])),
        "stable": bool(abs(ev[0]) < 1),
        "walk": {"steps_requested": steps, "steps_completed": len(zs) - 1,
                 "status": name(infos[-1].status) if infos else "ok",
                 "max_drift_from_fixed_point": drift},
    }


def _hash(cfg) -> str:
    return hash_of(cfg.raw)[:16]


def run(cfg, out: Path, log=note, verify_steps: int = 50) -> dict:
    """Optimise; write ``history.jsonl``, ``checkpoint.eqx``, ``summary.json``.
    Returns the summary (``initial``, ``final``, ``last``, ``history``, ...)."""
    prob = problem(cfg)
    model, p0, solver = cfg.model, cfg.params, cfg.solver
    tol = cfg.settings["fixedpoint"]["tol"]
    opt = optimiser(prob)
    out.mkdir(parents=True, exist_ok=True)
    hist_path, ck_path, meta_path = out / "history.jsonl", out / "checkpoint.eqx", out / "run.json"
    key = _hash(cfg)
    t_start = time.time()
    try:
        other = json.loads(meta_path.read_text()).get("config")
    except (OSError, ValueError):
        other = None
    if other not in (None, key):  # before any work
        print(f"jaxwalk: warning: optimize: {out} holds a run of another config (hash {str(other)[:12]} != "
              f"{key[:12]}); it is replaced (use another --out to keep it)", file=sys.stderr)

    u = to_u(prob, p0)
    log(f"optimize: compiling and evaluating the start ({len(prob.names)} parameters) ...")
    ev = evaluate(model, prob, p0, u, cfg.initial, solver, tol)
    why = valid(prob, ev)
    if why is not None:
        initial = _record(prob, p0, u, ev, 0, False, 0, why)
        r = initial["residual"]
        if int(ev.status) != OK or r is None or r > prob.accept_tol:
            # no gait: what was evaluated at the guess is not a gait's (never reported as one)
            initial.update(objective=None, terms=None, quantities=None, spectral_radius=None,
                           eigenvalue_magnitudes=None, eigenvalues=None, state=None)
        return {"command": "optimize", "status": "invalid_start", "reason": why, "initial": initial,
                "history": [], "config": cfg.raw,
                "hint": "start from a gait: an [initial] on which `jaxwalk fixedpoint` converges"}
    initial = _record(prob, p0, u, ev, 0, True, 0)
    state = opt.init(u)
    history, it = [], 0
    if meta_path.exists() and ck_path.exists() and json.loads(meta_path.read_text()).get("config") == key:
        template = (u, ev.z, state, jnp.asarray(0))
        u, z, state, it_ = eqx.tree_deserialise_leaves(ck_path, template)
        it = int(it_)
        history = [json.loads(line) for line in hist_path.read_text().splitlines()][: it + 1]
        ev = evaluate(model, prob, p0, u, z, solver, tol)
        log(f"optimize: resuming at iteration {it}")
    else:
        hist_path.write_text(json.dumps(initial) + "\n")
        history = [initial]
        write_json(meta_path, {"config": key})
    def reached(ev):
        return bool(prob.until) and all(a <= float(ev.quantities[k]) <= b for k, a, b in prob.until)

    status = "reached" if reached(ev) else "iterations_done"
    bar = Progress(prob.iterations, unit="iteration", label="optimize", done=it)
    while it < prob.iterations and status != "reached":
        tick = time.time()
        updates, new_state = opt.update(ev.grad, state, u)
        du = optax.projections.projection_box(u + updates, 0.0, 1.0) - u
        first_why = None
        for halvings in range(prob.max_halvings + 1):
            trial = u + du
            z_guess = ev.z + ev.dz @ du
            tr = evaluate(model, prob, p0, trial, z_guess, solver, tol)
            why = valid(prob, tr)
            if why is not None:  # the predictor may overshoot: retry from the last fixed point
                tr = evaluate(model, prob, p0, trial, ev.z, solver, tol)
                why = valid(prob, tr)
            if why is None:
                break
            first_why = first_why or why
            du = du / 2
        it += 1
        if why is not None:
            rec = _record(prob, p0, u, ev, it, False, halvings, why)
            status = "stuck"
        else:
            u, ev, state = trial, tr, new_state
            rec = _record(prob, p0, u, ev, it, True, halvings)
            status = "reached" if reached(ev) else status
        rec["first_rejection"] = first_why
        rec["time_s"] = time.time() - tick
        history.append(rec)
        with hist_path.open("a") as f:
            f.write(json.dumps(rec) + "\n")
        tmp = ck_path.with_suffix(".tmp")
        eqx.tree_serialise_leaves(tmp, (u, ev.z, state, jnp.asarray(it)))
        os.replace(tmp, ck_path)
        bar.update(1, f"obj {rec['objective']:.4g}  rho {rec['spectral_radius']:.4f}" + ("" if why is None else "  stuck"))
        if status == "stuck":
            break
    bar.close()
    accepted = [h for h in history if h["accepted"]]
    best = accepted[-1] if status == "reached" else min(accepted, key=lambda h: h["objective"])
    p_best = params_at(prob, p0, jnp.array(best["u"]))
    log(f"optimize: best objective {best['objective']:.6g} at iteration {best['iteration']}; re-simulating it from scratch ...")
    check = verify(cfg, p_best, jnp.array(best["state"]), verify_steps) if verify_steps else None
    return {
        "command": "optimize",
        "model": cfg.model_name,
        "status": status,
        "tuned": {k: [a, b] for k, a, b in zip(prob.names, prob.lo, prob.hi)},
        "initial": initial,
        "final": {**best, "verification": check},
        "last": history[-1],
        "history": history,
        "wall_time_s": time.time() - t_start,
        "config": cfg.raw,
    }


def config_text(cfg, summary: dict) -> str:
    """A config of the final gait (``configs/paper.toml`` is one): the start's
    model, options and solver, the tuned parameters and the fixed point as guess."""
    fin = summary["final"]
    params = {**cfg.raw["params"], **fin["params"]}
    state = (fin.get("verification") or {}).get("state") or fin["state"]
    lines = [f'model = "{cfg.model_name}"',
             f'description = "optimised by jaxwalk optimize: spectral radius {fin["spectral_radius"]:.4f}"', ""]
    if cfg.raw.get("options"):
        lines += ["[options]"] + [f"{k} = {str(v).lower()}" for k, v in cfg.raw["options"].items()] + [""]
    lines += ["[params]"] + [f"{k} = {float(v)!r}" for k, v in params.items()] + [""]
    lines += ["[initial]  # the fixed point"]
    lines += [f"{c} = {float(v)!r}" for c, v in zip(cfg.model.section.coordinates, state)] + [""]
    for s in ("solver", "fixedpoint"):
        lines += [f"[{s}]"] + [f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"'
                               for k, v in cfg.raw[s].items()] + [""]
    return "\n".join(lines)

