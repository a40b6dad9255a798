"""The paper's lambda-zeroing (a ramp in time) against the time-independent
lambda law (a ramp in the hip's forward position) on the same gait.

    python experiments/lambda_law/compare.py [--config configs/paper_gamma008.toml]

1. Newton for the config's gait under the paper's law (rates a_X).
2. The phase rates matched on that gait, b_X = a_X T_X / dx_X (T_X the time spent
   in domain X, dx_X the hip's forward travel there), so that each multiplier
   moves by as much over its domain; a_X = 0. Newton from the same fixed point
   under this law; its config is written to configs/<name>_phase.toml.
3. For both: residual, |eig|, period, speed, cost of transport and the
   feasibility block (every margin on the feet). (The model without ground_checks:
   with them the step from either gait ends in ``tip`` at once, the centre of
   pressure being off the foot.)
4. ``jaxwalk basin`` on each (the survival curve of basin.toml here, the same
   samples for both), then the table ``comparison.md``, ``comparison.json`` and
   the two survival curves overlaid, ``survival.png``.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxwalk.analysis.fixedpoint import eigenvalues, find_gait
from jaxwalk.analysis.sensitivity import quantities
from jaxwalk.config import load
from jaxwalk.hybrid.domain import split
from jaxwalk.models import knees_feet as kf
from jaxwalk.params import replace
from jaxwalk.studies.records import feasibility_of

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
LZ = ("hl", "hs", "ts", "tl")


def hip_x(dom, x, p):
    """The lambda law's phase (the model's own: the hip's forward position) at ``x``."""
    return float(kf.CONTROLS[dom].correction.phase(split(jnp.asarray(x))[0], p))


def matched_rates(info, p) -> dict:
    out = {}
    for dom in LZ:
        i = kf.ORDER.index(dom)
        dx = hip_x(dom, info.x_exit[i], p) - hip_x(dom, info.x_entry[i], p)
        out[f"a_{dom}"] = 0.0
        out[f"b_{dom}"] = float(getattr(p, f"a_{dom}")) * float(info.durations[i]) / dx
    return out


QUANTITIES = ("period", "speed", "step_length", "cost_of_transport", "timing_error", "max_friction")


def gait(cfg, p, z0):
    fp = cfg.settings["fixedpoint"]
    g = find_gait(cfg.model, z0, p, cfg.solver, fp["tol"], fp["max_iter"])
    ev = eigenvalues(g.jacobian)
    q, _ = eqx.filter_jit(quantities)(cfg.model, g.z, p, cfg.solver, QUANTITIES)
    return g, {
        "residual": float(g.residual),
        "state": [float(v) for v in g.z],
        "eigenvalue_magnitudes": [float(abs(e)) for e in ev],
        "spectral_radius": float(np.max(np.abs(ev))),
        "durations": dict(zip(cfg.model.domain_names, map(float, g.info.durations))),
        **{k: float(v) for k, v in q.items()},
        "feasibility": feasibility_of(cfg.model, g.z, p, cfg.solver),
    }


def table(result) -> str:
    """The comparison as a Markdown table."""
    t, f = result["time_law"], result["phase_law"]
    rows = [("residual", "residual", ".1e"), ("spectral radius ρ", "spectral_radius", ".4f"),
            ("period [s]", "period", ".4f"), ("step length [m]", "step_length", ".4f"),
            ("speed [m/s]", "speed", ".4f"), ("cost of transport", "cost_of_transport", ".4f"),
            ("timing error [% of cycle]", "timing_error", ".3f")]
    out = ["| | paper's law (ramp in time) | time-independent law (ramp in hip position) |", "|---|---|---|"]
    out += [f"| {label} | {t[k]:{fmt}} | {f[k]:{fmt}} |" for label, k, fmt in rows]
    out.append(f"| \\|eig\\| | {', '.join(f'{m:.3f}' for m in t['eigenvalue_magnitudes'][:4])} | "
               f"{', '.join(f'{m:.3f}' for m in f['eigenvalue_magnitudes'][:4])} |")
    for d in t["durations"]:
        out.append(f"| duration {d} [s] | {t['durations'][d]:.4f} | {f['durations'][d]:.4f} |")
    for k in t["feasibility"]["margins"]:
        a, b = t["feasibility"]["margins"][k], f["feasibility"]["margins"][k]
        out.append(f"| {k} | {a:.4g} | {b:.4g} |")
    out.append(f"| feasible | {t['feasibility']['feasible']} | {f['feasibility']['feasible']} |")
    for i, r in enumerate(t.get("survival", [])):
        s = f["survival"][i]
        ci = lambda x: f"{x['fraction']:.3f} [{x['ci95'][0]:.3f}, {x['ci95'][1]:.3f}]"
        out.append(f"| survival at radius {r['radius']:g} (n = {r['n']}, Wilson 95 %) | {ci(r)} | {ci(s)} |")
    return "\n".join(out) + "\n"


def write_config(path: Path, base: Path, rates: dict, z, coords):
    lines = [f"# The gait of {base.name} under the time-independent lambda law: every",
             "# lambda-zeroing ramp in time (a_X) replaced by one in the hip's forward position",
             "# (b_X [N/m], matched on that gait: b_X = a_X T_X / dx_X). Written by",
             "# experiments/lambda_law/compare.py.",
             f'base = "{base.name}"',
             f'description = "{base.stem} under the time-independent lambda law (phase: hip position)"',
             "", "[params]"]
    lines += [f"{k} = {v!r}" for k, v in rates.items()]
    lines += ["", "[initial]  # the fixed point under this law"]
    lines += [f"{c} = {float(v)!r}" for c, v in zip(coords, z)]
    path.write_text("\n".join(lines) + "\n")


def basin(config: Path, out: Path):
    cmd = [sys.executable, "-m", "jaxwalk.cli", "basin", str(config), "--out", str(out)]
    subprocess.run(cmd, check=True, cwd=ROOT)
    return json.loads((out / "summary.json").read_text())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/paper_gamma008.toml")
    ap.add_argument("--no-basin", action="store_true")
    args = ap.parse_args()
    base = (ROOT / args.config).resolve()
    cfg = load(base)
    p = cfg.params
    g_time, time_law = gait(cfg, p, cfg.initial)
    rates = matched_rates(g_time.info, p)
    p_phase = replace(p, **rates)
    g_phase, phase_law = gait(cfg, p_phase, g_time.z)
    phase_cfg = base.with_name(base.stem + "_phase.toml")
    write_config(phase_cfg, base, rates, g_phase.z, cfg.model.section.coordinates)
    result = {"config": str(base.relative_to(ROOT)), "phase_config": str(phase_cfg.relative_to(ROOT)),
              "rates": rates, "time_law": time_law, "phase_law": phase_law}
    if not args.no_basin:
        for key, c in (("time_law", base), ("phase_law", phase_cfg)):
            bcfg = HERE / f"basin_{key}.toml"
            bcfg.write_text(f'base = "{Path("../..") / c.relative_to(ROOT)}"\n' + (HERE / "basin.toml").read_text())
            s = basin(bcfg.relative_to(ROOT), HERE / f"basin_{key}")
            result[key]["survival"] = [
                {"radius": r["radius"], "fraction": r["fraction_converged"], "ci95": r["ci95"], "n": r["n"]}
                for r in s["survival"]["radii"]]
            result[key]["basin_fixed_point_spectral_radius"] = s["fixed_point"]["spectral_radius"]
    (HERE / "comparison.json").write_text(json.dumps(result, indent=2) + "\n")
    (HERE / "comparison.md").write_text(table(result))
    if not args.no_basin:
        from jaxwalk import plots

        curves = {label: ([r["radius"] for r in result[k]["survival"]], [r["fraction"] for r in result[k]["survival"]],
                          [r["ci95"] for r in result[k]["survival"]])
                  for k, label in (("time_law", "paper's law (time)"), ("phase_law", "time-independent (hip position)"))}
        plots.survival_overlay(curves, HERE / "survival.png", title=f"{base.stem}: survival under the two lambda laws")
    print(table(result))


if __name__ == "__main__":
    main()
