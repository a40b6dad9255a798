"""``jaxwalk optimize``: optax over gains and physical constants, the gait kept valid.

Each iteration: the optimiser proposes a step in box coordinates (projected onto
``[0, 1]^n``); the fixed point is re-found from the IFT predictor
``z + dz*/du du`` (warm start); a trial that fails (no fixed point, a failed
step, a ``require`` bound broken, a non-finite gradient) is halved, up to
``max_halvings`` times, and if all fail the run stops with status ``stuck``.
Every iteration is appended to ``history.jsonl`` and the optimiser's state kept
in ``chunks/`` (:class:`jaxwalk.store.Store`, under a hash of the config): the
same command resumes an interrupted run. With an
``until`` table (``{quantity = [lo, hi]}``) the run stops, status ``reached``, at
the first accepted gait inside every bound (e.g. a stable one).
"""

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import load, number
from ..status import name
from ..store import Store, hash_of, write_json
from . import clear, finished

FIGURES = ("optimized.toml", "history.png", "eigenvalues.png", "angles_start.png", "angles_final.png")


@dataclass(frozen=True)
class Job:
    cfg: object  # Config
    verify_steps: int  # steps walked when re-simulating the final gait (0: none)


@dataclass(frozen=True)
class Design:
    summary: dict
    segments: dict  # {"start" | "final": plot segments of one period} (empty: none)


def job(args) -> Job:
    from ..problem import problem
    from .walk import MAX_STEPS

    number("--verify-steps", args.verify_steps, "int", 0, MAX_STEPS, open_lo=False)
    cfg = load(args.config, tuple(args.set))
    problem(cfg)  # the [optimize] table, before JAX
    return Job(cfg, args.verify_steps)


def _record(prob, p0, u, ev, it, accepted, halvings, why=None) -> dict:
    from ..design import params_at
    from .records import finite_or_none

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
        "residual": finite_or_none(ev.residual),
        "status": name(ev.status),
        "time_s": None,
    }


def verify(cfg, p, z, steps: int = 50) -> tuple[dict, object]:
    """Re-simulate from scratch: Newton at ``p`` from ``z``, eigenvalues, then a
    walk of ``steps >= 1`` steps from the fixed point. **Returns:** the record and
    the :class:`~jaxwalk.simulate.StepInfo` of the walk's first step (one period)."""
    from ..analysis.fixedpoint import eigenvalues, find_gait, gait_status
    from ..simulate import walk
    from .records import finite_or_none

    fp = cfg.settings["fixedpoint"]
    g = find_gait(cfg.model, z, p, cfg.solver, fp["tol"], fp["max_iter"])
    ev = eigenvalues(g.jacobian)
    zs, infos = walk(cfg.model, g.z, p, cfg.solver, steps)
    drift = float(np.max(np.abs(np.asarray(zs[-1]) - np.asarray(g.z))))
    return {
        "status": gait_status(g, fp["tol"]),
        "residual": finite_or_none(g.residual),
        "state": [float(v) for v in g.z],
        "eigenvalues": [[float(e.real), float(e.imag)] for e in ev],
        "eigenvalue_magnitudes": [float(abs(e)) for e in ev],
        "spectral_radius": float(abs(ev[0])),
        "stable": bool(abs(ev[0]) < 1),
        "walk": {"steps_requested": steps, "steps_completed": len(zs) - 1,
                 "status": name(infos[-1].status) if infos else "ok",
                 "max_drift_from_fixed_point": drift},
    }, infos[0]


def run(job: Job, out: Path) -> Design:
    """Optimise (or resume), appending to ``out/history.jsonl``; the optimiser's
    state is kept in ``out/chunks``. **Returns:** the summary (``initial``,
    ``final``, ``last``, ``history``, ...) and one period of the start and final gaits."""
    import jax.numpy as jnp
    import optax

    from ..design import evaluate, optimiser, params_at, problem, to_u, valid
    from ..progress import Progress, note as log
    from ..status import OK

    cfg, verify_steps = job.cfg, job.verify_steps
    prob = problem(cfg)
    model, p0, solver = cfg.model, cfg.params, cfg.solver
    tol = cfg.settings["fixedpoint"]["tol"]
    opt = optimiser(prob)
    hist_path = out / "history.jsonl"
    store = Store(out / "chunks", hash_of(cfg.raw), "optimize")  # refuses another config's run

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
        return Design({"command": "optimize", "status": "invalid_start", "reason": why, "initial": initial,
                       "history": [], "config": cfg.raw,
                       "hint": "start from a gait: an [initial] on which `jaxwalk fixedpoint` converges"}, {})
    initial = _record(prob, p0, u, ev, 0, True, 0)
    state = opt.init(u)
    history, it = [], 0
    kept = store.load_tree("checkpoint", (u, ev.z, state, jnp.asarray(0)))
    if kept is not None and hist_path.exists():
        u, z, state, it_ = kept
        it = int(it_)
        history = [json.loads(line) for line in hist_path.read_text().splitlines()][: it + 1]
        ev = evaluate(model, prob, p0, u, z, solver, tol)
        log(f"optimize: resuming at iteration {it}")
    else:
        hist_path.write_text(json.dumps(initial) + "\n")
        history = [initial]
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
        store.save_tree("checkpoint", (u, ev.z, state, jnp.asarray(it)))
        bar.update(1, f"obj {rec['objective']:.4g}  rho {rec['spectral_radius']:.4f}" + ("" if why is None else "  stuck"))
        if status == "stuck":
            break
    bar.close()
    accepted = [h for h in history if h["accepted"]]
    best = accepted[-1] if status == "reached" else min(accepted, key=lambda h: h["objective"])
    p_best = params_at(prob, p0, jnp.array(best["u"]))
    log(f"optimize: best objective {best['objective']:.6g} at iteration {best['iteration']}; re-simulating it from scratch ...")
    check, period = verify(cfg, p_best, jnp.array(best["state"]), verify_steps) if verify_steps else (None, None)
    summary = {
        "command": "optimize",
        "model": cfg.model_name,
        "status": status,
        "tuned": {k: [a, b] for k, a, b in zip(prob.names, prob.lo, prob.hi)},
        "initial": initial,
        "final": {**best, "verification": check},
        "last": history[-1],
        "history": history,
        "config": cfg.raw,
    }
    return Design(summary, {} if period is None else _periods(cfg, initial, p_best, period))


def _periods(cfg, initial: dict, p_final, final_step) -> dict:
    """One period's plot segments of the start gait (stepped here) and of the final
    one (``final_step``: the re-simulated walk's first step, at ``p_final``)."""
    import jax.numpy as jnp

    from ..params import replace
    from ..simulate import step_jit
    from .records import segments_of

    p0 = replace(cfg.params, **initial["params"])
    start_step = step_jit(cfg.model, jnp.asarray(initial["state"]), p0, cfg.solver)[1]
    return {label: segments_of(cfg.model, p, cfg.solver, [info])[0]
            for label, p, info in (("start", p0, start_step), ("final", p_final, final_step))}


def report(job: Job, d: Design, out) -> str:
    """``optimized.toml``, the history, eigenvalues and angles, ``summary.json``."""
    from .. import plots

    cfg, s = job.cfg, d.summary
    if s["status"] == "invalid_start":
        clear(out, *FIGURES)
        write_json(out / "summary.json", finished(s))
        return f"{cfg.model.name}: no gait to start from: {s['reason']} -> {out}/summary.json"
    (out / "optimized.toml").write_text(config_text(cfg, s))
    plots.history(s["history"], out / "history.png")
    fin, ini = s["final"], s["initial"]
    v = fin.get("verification") or {}
    if v:
        plots.spectrum({"start": [complex(*e) for e in ini["eigenvalues"]],
                        "final": [complex(*e) for e in v["eigenvalues"]]},
                       out / "eigenvalues.png", title="step-map eigenvalues, start and final")
        for label, segs in d.segments.items():
            plots.angles(cfg.model, segs, out / f"angles_{label}.png", title=f"{label} gait: one period")
    write_json(out / "summary.json", finished(s))
    return (f"{cfg.model.name}: {s['status']}; objective {ini['objective']:.5g} -> {fin['objective']:.5g}, "
            f"spectral radius {ini['spectral_radius']:.4f} -> {fin['spectral_radius']:.4f}; re-simulated: "
            f"{v.get('status')}, {v.get('walk', {}).get('steps_completed')} steps -> {out}/summary.json")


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

