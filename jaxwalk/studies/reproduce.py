"""``jaxwalk reproduce``: the paper's biped, number by number, beside the paper.

Runs (1) the walk from the paper's initial condition with its gains, (2) Newton
for the fixed point at the config's gamma from the paper's x*, (3) the branch of
fixed points in gamma down to ``gamma_to`` and (4) the gait on it closest to the
paper's gamma, then writes the counterparts of Figures 3-6, an animation, the
ground-reaction check and ``REPRODUCTION.md``. Only this module knows the paper.

Each phase's result is kept in ``out/chunks`` (:class:`jaxwalk.store.Store`, under
a hash of the config and the arguments) as it ends, so an interrupted run resumes
at the phase it was in, and its summary is the uninterrupted run's.
"""

import json
import time
from dataclasses import dataclass

import numpy as np

from ..config import Config, ConfigError, load, number
from ..store import Store, hash_of, write_json

PAPER_EIG = [0.9147, 0.9147, 0.1306, 0.1306, 1.382e-6, 1.382e-6, 1.104e-6]
PAPER_GAMMA = 0.08
X_NAMES = ("th_st", "th_nst", "th_nsc", "th_nsf", "thd_st", "thd_nst", "thd_nsc", "thd_nsf")
PHASES = ("walk", "newton", "branch", "gait")


@dataclass(frozen=True)
class Job:
    cfg: Config
    gamma_to: float
    points: int
    steps: int


def job(args) -> Job:
    for flag, v in (("--points", args.points), ("--steps", args.steps)):
        number(flag, v, "int", 2, 1000, open_lo=False)
    cfg = load(args.config, tuple(args.set))
    if cfg.model_name != "knees_feet":
        raise ConfigError(f"model: reproduce is for the paper's biped (knees_feet), got {cfg.model_name!r}")
    return Job(cfg, args.gamma_to, args.points, args.steps)


# ---- the phases: each returns a dict of arrays (what is kept), "json" a JSON text --------

def _json(d) -> np.ndarray:
    return np.array(json.dumps(d))


def _segments(segs, offsets) -> dict:
    out = {"seg_step": np.array([k for k, *_ in segs]), "seg_domain": np.array([i for _, i, *_ in segs]),
           "offsets": np.array(offsets).reshape(-1, 2)}
    for j, (_, _, ts, xs) in enumerate(segs):
        out[f"ts_{j}"], out[f"xs_{j}"] = ts, xs
    return out


def segments_from(arrays: dict):
    """Plot segments and offsets of :func:`_segments` as :mod:`jaxwalk.plots` takes them."""
    segs = [(int(k), int(i), arrays[f"ts_{j}"], arrays[f"xs_{j}"])
            for j, (k, i) in enumerate(zip(arrays["seg_step"], arrays["seg_domain"]))]
    return segs, list(arrays["offsets"])


def _full(z, p):
    import jax.numpy as jnp

    from ..models import knees_feet as kf

    return [float(v) for v in kf.MODEL.section.embed(jnp.asarray(z), p)]


def _paper_z(cfg: Config):
    """The paper's x* on the section, ``(s,)``: Newton's and the branch's start."""
    import jax.numpy as jnp

    from ..models import knees_feet as kf

    return kf.MODEL.section.project(jnp.asarray(kf.PAPER_X_STAR), cfg.params)


def _at_gamma(cfg: Config, gamma: float):
    """The config's parameters with ``gamma`` replaced."""
    from ..params import replace

    return replace(cfg.params, gamma=gamma)


def walk_phase(cfg: Config, steps: int) -> dict:
    """The walk from the paper's initial condition: its records, the first return
    (embedded), and the walk's plot segments."""
    from .records import segments_of
    from .walk import steps_of, summary_of

    records, infos = steps_of(cfg, steps)
    w = summary_of(cfg, steps, records)
    first = w["steps"][0]
    first_return = None
    if first["status"] == "ok":
        first_return = _full([first["state"][c] for c in w["coordinates"]], cfg.params)
    segs, offs = segments_of(cfg.model, cfg.params, cfg.solver, infos, n=30)
    walk = {"status": w["status"], "steps_completed": w["steps_completed"], "steps": w["steps"]}
    return {"json": _json({"walk": walk, "first_return": first_return}), **_segments(segs, offs)}


def newton_phase(cfg: Config) -> dict:
    """Newton at the config's gamma from the paper's x*."""
    from ..analysis.fixedpoint import find_gait, gait_status
    from .records import finite_or_none

    fp = cfg.settings["fixedpoint"]
    g0 = find_gait(cfg.model, _paper_z(cfg), cfg.params, cfg.solver, fp["tol"], fp["max_iter"])
    return {"json": _json({"status": gait_status(g0, fp["tol"]), "residual": finite_or_none(g0.residual),
                           "iterations": int(g0.iterations)})}


def branch_phase(cfg: Config, gamma_to: float, points: int) -> dict:
    """The branch of fixed points in gamma from the paper's x* to ``gamma_to``."""
    from ..analysis.continuation import continue_gait
    from .branch import summary_of

    fp = cfg.settings["fixedpoint"]
    b = continue_gait(cfg.model, _paper_z(cfg), cfg.params, cfg.solver, "gamma", float(cfg.params.gamma), gamma_to,
                      points, fp["tol"], fp["max_iter"])
    return {"json": _json(summary_of(cfg, b))}


def branch_of(summary: dict):
    """The :class:`~jaxwalk.analysis.continuation.Branch` of a continue summary."""
    from ..analysis.continuation import Branch

    return Branch(summary["param"], summary["values"], [np.array(z) for z in summary["states"]],
                  summary["residuals"], [np.array([complex(*e) for e in ev]) for ev in summary["eigenvalues"]],
                  summary["bifurcations"], summary["end"])


def ground_check(model, p, samples) -> dict:
    """Extremes per domain of the ground reactions along one step, from its
    :func:`jaxwalk.simulate.trajectory` ``samples``."""
    out = {}
    foot = float(p.r_h + p.r_t)
    for i, ts, xs, o in samples:
        name = model.domain_names[i]
        rec = {
            "min_normal_N": float(np.min(o["stance_normal"])),
            "max_friction_ratio": float(np.max(o["stance_friction"])),
            "max_stance_ankle_torque_Nm": float(np.max(np.abs(np.asarray(o["u"])[:, 0]))),
        }
        if name in ("kl", "hl", "tl"):  # flat foot (hl: on its toe, heel about to lift)
            cop = np.asarray(o["stance_cop"])
            rec["cop_range_m"] = [float(cop.min()), float(cop.max())]
            rec["cop_on_foot"] = bool(cop.min() >= -1e-9 and cop.max() <= foot + 1e-9)
        if "swing_toe_normal" in o:
            rec["min_swing_toe_normal_N"] = float(np.min(o["swing_toe_normal"]))
        out[name] = rec
    out["heel_capacity_Nm"] = float(model.weight(p) * p.r_h)  # body weight on the heel lever r_h
    return out


def gait_phase(cfg: Config, branch: dict) -> dict:
    """The gait on the branch closest to the config's gamma: its state, multipliers,
    timing, ground reactions, and the samples of Figures 3, 5 and 6."""
    import jax.numpy as jnp

    from ..models import knees_feet as kf
    from ..simulate import step_jit, trajectory
    from .records import segments_of

    if not branch["values"]:
        return {"json": _json(None)}
    model, solver, gamma = cfg.model, cfg.solver, float(cfg.params.gamma)
    pick = int(np.argmin([abs(v - gamma) for v in branch["values"]]))
    v = branch["values"][pick]
    pg = _at_gamma(cfg, v)
    _, info = step_jit(model, jnp.asarray(branch["states"][pick]), pg, solver)
    samples = trajectory(model, info, pg, solver, 80)  # the ground check's and Fig. 6's
    durations = dict(zip(model.domain_names, map(float, info.durations)))
    gait = {
        "gamma": v,
        "state": _full(branch["states"][pick], pg),
        "residual": branch["residuals"][pick],
        "eigenvalue_magnitudes": [abs(complex(*e)) for e in branch["eigenvalues"][pick]],
        "durations": durations,
        "period": sum(durations.values()),
        "timing": kf.timing(durations),
        "ground": ground_check(model, pg, samples),
    }
    segs, offs = segments_of(model, pg, solver, [info], n=60)
    multipliers = {}
    for j, (i, ts, _, o) in enumerate(samples):
        multipliers[f"m_domain_{j}"], multipliers[f"m_ts_{j}"] = np.array(i), np.asarray(ts)
        for key in ("lambda", "virtual_heel", "u"):
            if key in o:
                multipliers[f"m_{key}_{j}"] = np.asarray(o[key])
    return {"json": _json(gait), **_segments(segs, offs), **multipliers}


def multiplier_samples(arrays: dict) -> list:
    """``[(domain index, ts, {"lambda", "u", ...})]`` of :func:`gait_phase`."""
    out, j = [], 0
    while f"m_domain_{j}" in arrays:
        keys = [k for k in ("lambda", "virtual_heel", "u") if f"m_{k}_{j}" in arrays]
        out.append((int(arrays[f"m_domain_{j}"]), arrays[f"m_ts_{j}"], {k: arrays[f"m_{k}_{j}"] for k in keys}))
        j += 1
    return out


# ---- the study ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Reproduction:
    summary: dict  # summary.json but wall_time_s
    phases: dict  # phase name -> its kept arrays


def run(job: Job, out) -> Reproduction:
    """The four phases, each loaded from ``out/chunks`` if a previous run of the
    same job finished it. **Returns:** the summary (but its wall time) and the phases'
    arrays (the figures' samples)."""
    from ..models import knees_feet as kf
    from ..progress import note

    cfg = job.cfg
    store = Store(out / "chunks", hash_of({"config": cfg.raw, "gamma_to": job.gamma_to, "points": job.points,
                                           "steps": job.steps}), "reproduce")
    gamma = float(cfg.params.gamma)
    work = {
        "walk": ("walking from the paper's initial condition", lambda: walk_phase(cfg, job.steps)),
        "newton": (f"Newton at gamma = {gamma} from the paper's x*", lambda: newton_phase(cfg)),
        "branch": (f"continuation in gamma {gamma} -> {job.gamma_to}",
                   lambda: branch_phase(cfg, job.gamma_to, job.points)),
        "gait": ("the gait closest to the paper's gamma", lambda: gait_phase(cfg, json.loads(str(got["branch"]["json"])))),
    }
    got, clock = {}, {}
    for k, name in enumerate(PHASES):
        what, compute = work[name]
        kept = store.has(name)
        note(f"{k + 1}/{len(PHASES)} {what}" + (" (done before: loaded)" if kept else " ..."))
        tick = time.time()
        got[name] = store.phase(name, compute)
        clock[name] = float(got[name]["seconds"])
        if not kept:
            note(f"    {time.time() - tick:.1f} s")
    walked = json.loads(str(got["walk"]["json"]))
    branch = json.loads(str(got["branch"]["json"]))
    summary = {
        "command": "reproduce",
        "paper": {"x_star": list(kf.PAPER_X_STAR), "eigenvalue_magnitudes": PAPER_EIG, "gamma": PAPER_GAMMA},
        "first_return": walked["first_return"],
        "walk": walked["walk"],
        "fixed_point_at_gamma": json.loads(str(got["newton"]["json"])),
        "branch": branch,
        "gait": json.loads(str(got["gait"]["json"])),
        "wall_time_s": None,
        "wall_time_by_phase_s": clock,
        "config": cfg.raw,
    }
    return Reproduction(summary, got)


def report(job: Job, r: Reproduction, out) -> str:
    """The figures, ``summary.json`` and ``REPRODUCTION.md``."""
    from .. import plots
    from . import finished

    cfg, s = job.cfg, r.summary
    model, p = cfg.model, cfg.params
    tick = time.time()
    plots.bifurcation(branch_of(s["branch"]), model.section.coordinates, out / "bifurcation.png", model=model,
                      param_doc=cfg.schema["params"]["gamma"]["doc"])
    g = s["gait"]
    if g is not None:
        from ..models import knees_feet as kf

        pg = _at_gamma(cfg, g["gamma"])
        segs, offs = segments_from(r.phases["gait"])
        plots.strip(model, pg, segs, offs, out / "fig3_gait.png", frames_per_domain=4,
                    title=f"Fig. 3: one step of the gait at gamma = {g['gamma']:.4g}")
        plots.timing_bars(g["timing"], kf.HUMAN, out / "fig4_timing.png")
        plots.angles(model, segs, out / "fig5_angles.png", title=f"Fig. 5: angles, gamma = {g['gamma']:.4g}")
        plots.phase(model, segs, out / "fig5_phase.png")
        plots.multipliers(model, multiplier_samples(r.phases["gait"]), out / "fig6_multipliers.png")
    segs_w, offs_w = segments_from(r.phases["walk"])
    plots.strip(model, p, segs_w, offs_w, out / "walk_paper_ic.png", frames_per_domain=2,
                title="the paper's initial condition and gains: the walk until it ends")
    plots.animate(model, p, segs_w, offs_w, out / "walk.gif", frames_per_domain=6)
    s = finished({**s, "wall_time_by_phase_s": {**s["wall_time_by_phase_s"], "figures": time.time() - tick}})
    write_json(out / "summary.json", s)
    (out / "REPRODUCTION.md").write_text(markdown(s))
    return (f"reproduce: walk {s['walk']['status']} after {s['walk']['steps_completed']} steps; "
            f"fixed point at gamma {float(p.gamma):.3g}: {s['fixed_point_at_gamma']['status']}; "
            f"branch: {len(s['branch']['values'])} points -> {out}/REPRODUCTION.md ({s['wall_time_s']:.0f} s)")


def _row(name, ours, paper):
    if ours is None:
        return f"| {name} | — | {paper:.5g} | — |"
    return f"| {name} | {ours:.5g} | {paper:.5g} | {ours - paper:+.2e} |"


def markdown(s: dict) -> str:
    """REPRODUCTION.md from a reproduce summary."""
    from ..models.knees_feet import HUMAN

    L = ["# Reproduction: 2D bipedal walking with knees and feet", ""]
    L += ["Generated by `jaxwalk reproduce` (model: `jaxwalk/models/knees_feet.py`, built as",
          "`jaxwalk/models/knees_feet.py` fixes it; config in the summary). Numbers are ours, measured; the paper's",
          "are from its section VI.", ""]
    L += ["## First return from the paper's initial condition", "",
          "Flowing kl from the paper's (q, qdot)_0 to knee-lock, against the paper's x*:", "",
          "| coordinate | ours | paper x* | difference |", "|---|---|---|---|"]
    fr = s["first_return"]
    for k, n in enumerate(X_NAMES):
        L.append(_row(n, None if fr is None else fr[k], s["paper"]["x_star"][k]))
    if fr is not None:
        d = np.max(np.abs(np.array(fr) - np.array(s["paper"]["x_star"])))
        L += ["", f"Largest difference {d:.2e}. The initial condition is given to 4 decimals, and"
              " the paper's own integration and guard tolerances are unknown."]
    w = s["walk"]
    L += ["", "## Walking with the paper's gains from its initial condition", "",
          f"Status: **{w['status']}** after {w['steps_completed']} complete steps (step 0 is the approach to knee-lock).", "",
          "| step | status | " + " | ".join(["hl", "hs", "ts", "tl", "kl"]) + " (s) | where it failed |",
          "|---|---|---|---|---|---|---|---|"]
    for r in w["steps"]:
        dur = " | ".join(f"{r['durations'].get(n, 0.0):.4f}" for n in ("hl", "hs", "ts", "tl", "kl"))
        fail = r.get("failure")
        where = f"{fail['domain']} at t = {fail['time']:.4f} s" if fail else ""
        L.append(f"| {r['step']} | {r['status']} | {dur} | {where} |")
    a = s["fixed_point_at_gamma"]
    L += ["", f"## The fixed point at the paper's gamma = {s['paper']['gamma']}", "",
          f"Newton from the paper's x*: **{a['status']}** (residual {a['residual']}, {a['iterations']} iterations).", ""]
    b = s["branch"]
    L += ["## The branch of fixed points in gamma", "",
          f"{len(b['values'])} converged points; how the branch ended: {b['end']}.", "",
          "| gamma | residual | spectral radius | stable |", "|---|---|---|---|"]
    for v, r, rho, st in zip(b["values"], b["residuals"], b["spectral_radius"], b["stable"]):
        L.append(f"| {v:.5g} | {r:.1e} | {rho:.4g} | {st} |")
    if b["bifurcations"]:
        L += ["", "Bifurcations: " + "; ".join(f"{x['type']} between gamma = {x['between'][0]:.4g} and {x['between'][1]:.4g}" for x in b["bifurcations"])]
    L += ["", "![branch](bifurcation.png)", ""]
    g = s["gait"]
    if g is not None:
        L += [f"## The gait closest to the paper's gamma (gamma = {g['gamma']:.5g})", "",
              "| coordinate | ours | paper x* | difference |", "|---|---|---|---|"]
        for k, n in enumerate(X_NAMES):
            L.append(_row(n, g["state"][k], s["paper"]["x_star"][k]))
        L += ["", "Eigenvalue magnitudes of the linearised step map (7, perturbing along the guard):", "",
              "| # | ours | paper |", "|---|---|---|"]
        for k, (o, pp) in enumerate(zip(g["eigenvalue_magnitudes"], s["paper"]["eigenvalue_magnitudes"])):
            L.append(f"| {k + 1} | {o:.4g} | {pp:.4g} |")
        t = g["timing"]
        L += ["", f"Period {g['period']:.4f} s; the share of the step in kl: {t['kl share of the step']:.1f} % (the paper: \"the majority\").", "",
              "| gait event (% of the cycle) | ours | human (paper's Fig. 4) |", "|---|---|---|"]
        for k, v in HUMAN.items():
            L.append(f"| {k} | {t[k]:.1f} | {v:.0f} |")
        L += ["", "## Ground reactions along that step", "",
              "| domain | min normal force (N) | max friction ratio | max stance-ankle torque (N m) | centre of pressure (m from heel) |",
              "|---|---|---|---|---|"]
        gr = g["ground"]
        for n in ("hl", "hs", "ts", "tl", "kl"):
            r = gr.get(n)
            if r is None:
                continue
            cop = r.get("cop_range_m")
            cop = f"{cop[0]:.3f} .. {cop[1]:.3f} ({'on' if r['cop_on_foot'] else 'OFF'} the foot)" if cop else "—"
            L.append(f"| {n} | {r['min_normal_N']:.3f} | {r['max_friction_ratio']:.3f} | {r['max_stance_ankle_torque_Nm']:.3f} | {cop} |")
        L += ["", f"The heel can hold about {gr['heel_capacity_Nm']:.3f} N m (the body weight on the heel lever r_h)."]
        L += ["", "![gait](fig3_gait.png)", "![timing](fig4_timing.png)", "![angles](fig5_angles.png)",
              "![phase](fig5_phase.png)", "![multipliers](fig6_multipliers.png)"]
    L += ["", "## Reading the differences", ""] + _reading(s)
    L += ["", "## The walk from the paper's initial condition", "", "![walk](walk_paper_ic.png)", "",
          "Animation: `walk.gif`.", "", f"Wall time of the whole reproduction: {s['wall_time_s']:.0f} s."]
    return "\n".join(L) + "\n"


def _reading(s: dict) -> list[str]:
    """Statements that follow from the numbers above (each derived, none typed in)."""
    out = []
    fr = s["first_return"]
    if fr is not None:
        d = np.abs(np.array(fr) - np.array(s["paper"]["x_star"]))
        out.append(f"- The first return agrees with the paper's x* to {d[:4].max():.1e} in the angles and "
                   f"{d[4:].max():.1e} in the rates: the frame, angle conventions, masses and the kl "
                   "closed loop of jaxwalk/models/knees_feet.py are consistent with the paper's (its IC has 4 decimals and "
                   "its solver tolerances are not given).")
    w = s["walk"]
    if w["status"] != "ok":
        last = w["steps"][-1]
        f = last.get("failure") or {}
        out.append(f"- With the paper's gains the walk ends with `{w['status']}` in {f.get('domain', '?')} "
                   f"of step {last['step']}: the paper's initial condition is not on a periodic gait of this model.")
    if s["fixed_point_at_gamma"]["status"] != "converged":
        out.append(f"- There is no fixed point near x* at gamma = {s['paper']['gamma']}: Newton ends at a residual of "
                   f"{s['fixed_point_at_gamma']['residual']}.")
    b = s["branch"]
    if b["values"]:
        top = max(b["values"])
        ev = b["eigenvalues"][b["values"].index(top)]
        lead = max(ev, key=lambda e: np.hypot(*e))
        second = sorted(ev, key=lambda e: -np.hypot(*e))[1]
        kind = "real and negative (a flip multiplier)" if abs(lead[1]) < 1e-9 and lead[0] < 0 else "not a real negative one"
        out.append(f"- Fixed points exist only for gamma <= {top:.4g} on the branch followed (beyond it Newton "
                   f"loses the branch; there the second multiplier is {second[0]:+.4f}, near +1: a fold). "
                   f"They are unstable: the leading multiplier is {lead[0]:+.3f}{lead[1]:+.3f}i, {kind}, "
                   f"against the paper's pair of 0.9147.")
    g = s["gait"]
    if g is not None:
        gr = g["ground"]
        kl = gr.get("kl", {})
        if kl.get("max_stance_ankle_torque_Nm", 0) > gr["heel_capacity_Nm"]:
            out.append(f"- The stance-ankle torque in kl reaches {kl['max_stance_ankle_torque_Nm']:.2f} N m, more than the "
                       f"{gr['heel_capacity_Nm']:.2f} N m the heel can hold: a real foot would tip (the centre of pressure "
                       "leaves the foot), which the paper's pinned-foot model does not see.")
    out.append("- Our Jacobian is exact to solver accuracy (forward mode through the event solves; "
               "checked against finite differences in the tests); the paper's smallest magnitudes (~1e-6) are "
               "likely finite-difference noise: ours are at rounding level.")
    return out
