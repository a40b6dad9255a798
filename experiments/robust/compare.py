"""The basin objective, verified: the gait before and after `jaxwalk optimize
configs/optimize_basin.toml`, on the same perturbations.

    python experiments/robust/compare.py [--rerun]

1. Writes ``configs/paper_robust.toml`` from the optimisation's ``optimized.toml``
   (``experiments/robust/optimize``; run that first).
2. For both gaits (``configs/paper_gamma008.toml`` and ``configs/paper_robust.toml``):
   Newton, |eig|, ``basin_radius`` (the optimisation's own settings), the failure
   margins, period, speed, and the feasibility block.
3. ``jaxwalk basin`` on each with ``basin.toml`` here (the same unit samples: seed 0),
   unless its ``summary.json`` is already there (``--rerun``: run it anyway; a run
   resumes from its chunks), then ``comparison.md``/``.json`` and ``survival.png``
   (both curves with Wilson 95 % intervals).
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import numpy as np

from jaxwalk import plots
from jaxwalk.analysis.fixedpoint import eigenvalues, find_gait
from jaxwalk.analysis.sensitivity import quantities
from jaxwalk.config import load
from jaxwalk.design import basin_of, problem
from jaxwalk.studies.records import feasibility_of

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
BEFORE, AFTER = ROOT / "configs/paper_gamma008.toml", ROOT / "configs/paper_robust.toml"
QUANTITIES = ("basin_radius", "margin_hyperextension", "margin_contact_pull", "margin_fall",
              "period", "step_length", "speed", "cost_of_transport")


def write_robust(summary: dict):
    text = (HERE / "optimize/optimized.toml").read_text().splitlines()
    f = summary["final"]
    head = ["# The robust gait: configs/paper_gamma008.toml's gait after `jaxwalk optimize",
            "# configs/optimize_basin.toml` raised its basin_radius (the Lyapunov-certified",
            f"# basin ball) from {summary['initial']['quantities']['basin_radius']:.4f} to "
            f"{f['quantities']['basin_radius']:.4f}; gains only, gamma = 0.08.",
            "# Written by experiments/robust/compare.py from experiments/robust/optimize."]
    body = [line if not line.startswith("description") else
            'description = "robust at gamma = 0.08: the basin objective optimised from paper_gamma008 (gains only)"'
            for line in text]
    AFTER.write_text("\n".join(head + body) + "\n")


def gait(path: Path, basin):
    cfg = load(path)
    fp = cfg.settings["fixedpoint"]
    g = find_gait(cfg.model, cfg.initial, cfg.params, cfg.solver, fp["tol"], fp["max_iter"])
    ev = eigenvalues(g.jacobian)
    q, _ = eqx.filter_jit(quantities)(cfg.model, g.z, cfg.params, cfg.solver, QUANTITIES, 41, basin)
    return {"config": str(path.relative_to(ROOT)), "residual": float(g.residual), "status": int(g.status),
            "eigenvalue_magnitudes": [float(abs(e)) for e in ev], "spectral_radius": float(np.max(np.abs(ev))),
            "params": {k: float(getattr(cfg.params, k)) for k in cfg.raw["params"]},
            **{k: float(v) for k, v in q.items()},
            "feasibility": feasibility_of(cfg.model, g.z, cfg.params, cfg.solver)}


def survival(config: Path, key: str, rerun: bool):
    out = HERE / f"basin_{key}"
    bcfg = HERE / f"basin_{key}.toml"
    bcfg.write_text(f'base = "{Path("../..") / config.relative_to(ROOT)}"\n' + (HERE / "basin.toml").read_text())
    if rerun or not (out / "summary.json").exists():
        subprocess.run([sys.executable, "-m", "jaxwalk.cli", "basin", str(bcfg.relative_to(ROOT)), "--out",
                        str(out.relative_to(ROOT))], check=True, cwd=ROOT)
    s = json.loads((out / "summary.json").read_text())
    return [{"radius": r["radius"], "fraction": r["fraction_converged"], "ci95": r["ci95"], "n": r["n"],
             "outcomes": {k: v for k, v in r["outcomes"].items() if v}} for r in s["survival"]["radii"]]


def table(r) -> str:
    b, a = r["before"], r["after"]
    rows = [("residual", "residual", ".1e"), ("spectral radius ρ", "spectral_radius", ".4f"),
            ("basin_radius (certified ball)", "basin_radius", ".4f"),
            ("hyperextension margin [rad]", "margin_hyperextension", ".3e"),
            ("contact-pull margin [N]", "margin_contact_pull", ".4f"), ("period [s]", "period", ".4f"),
            ("step length [m]", "step_length", ".4f"), ("speed [m/s]", "speed", ".4f"),
            ("cost of transport", "cost_of_transport", ".4f")]
    out = ["| | before (paper_gamma008) | after (paper_robust) |", "|---|---|---|"]
    out += [f"| {label} | {b[k]:{fmt}} | {a[k]:{fmt}} |" for label, k, fmt in rows]
    out.append(f"| \\|eig\\| | {', '.join(f'{m:.3f}' for m in b['eigenvalue_magnitudes'][:4])} | "
               f"{', '.join(f'{m:.3f}' for m in a['eigenvalue_magnitudes'][:4])} |")
    for k in b["params"]:
        if b["params"][k] != a["params"][k]:
            out.append(f"| {k} | {b['params'][k]:.4g} | {a['params'][k]:.4g} |")
    out.append(f"| feasible | {b['feasibility']['feasible']} ({', '.join(b['feasibility']['violated'])}) | "
               f"{a['feasibility']['feasible']} ({', '.join(a['feasibility']['violated'])}) |")
    ci = lambda x: f"{x['fraction']:.3f} [{x['ci95'][0]:.3f}, {x['ci95'][1]:.3f}]"
    for s, t in zip(b.get("survival", []), a.get("survival", [])):
        out.append(f"| survival at radius {s['radius']:g} (n = {s['n']}, Wilson 95 %) | {ci(s)} | {ci(t)} |")
    return "\n".join(out) + "\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rerun", action="store_true", help="run jaxwalk basin even where its summary exists")
    args = ap.parse_args()
    summary = json.loads((HERE / "optimize/summary.json").read_text())
    write_robust(summary)
    ocfg = load(ROOT / "configs/optimize_basin.toml")
    basin = basin_of(ocfg.model, problem(ocfg))
    result = {"before": gait(BEFORE, basin), "after": gait(AFTER, basin),
              "optimize": {"status": summary["status"], "wall_time_s": summary.get("wall_time_s")}}
    for key, c in (("before", BEFORE), ("after", AFTER)):
        result[key]["survival"] = survival(c, key, args.rerun)
    (HERE / "comparison.json").write_text(json.dumps(result, indent=2) + "\n")
    (HERE / "comparison.md").write_text(table(result))
    curves = {f"{label} (basin_radius {result[k]['basin_radius']:.3f})":
              ([r["radius"] for r in result[k]["survival"]], [r["fraction"] for r in result[k]["survival"]],
               [r["ci95"] for r in result[k]["survival"]]) for k, label in (("before", "paper_gamma008"),
                                                                            ("after", "paper_robust"))}
    plots.survival_overlay(curves, HERE / "survival.png", title="gamma = 0.08: survival before and after the basin objective")
    print(table(result))


if __name__ == "__main__":
    main()
