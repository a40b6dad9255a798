"""Issue 4's four experiments in one process, so the biped's design program is
compiled once (about 30 minutes on the 2-core CPU; JAX's persistent cache does not
keep it, see README).

    python experiments/design/run_experiments.py [--iterations N] [--only NAME ...] [--set K=V ...]

1. ``jaxwalk optimize configs/optimize_stable.toml --out experiments/design/stable``;
2. if its re-simulated final gait is stable, ``configs/paper.toml`` is written from
   its ``optimized.toml``;
3. ``robust``, ``human`` and ``physical`` (``configs/optimize_<name>.toml``, all
   ``base = "paper.toml"``) with ``--set optimize.iterations=N`` and the ``--set``
   overrides given.

Every run resumes from its checkpoint when restarted with the same command.
"""

import argparse
import json
from pathlib import Path

from jaxwalk import cli

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


def optimize(name: str, *sets: str) -> dict:
    out = HERE / name
    args = ["optimize", str(ROOT / f"configs/optimize_{name}.toml"), "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    rc = cli.main(args)
    s = json.loads((out / "summary.json").read_text())
    v = s["final"].get("verification") or {}
    print(f"== {name}: rc {rc}, status {s['status']}, objective {s['initial']['objective']:.6g} -> "
          f"{s['final']['objective']:.6g}, rho {s['initial']['spectral_radius']:.4f} -> "
          f"{s['final']['spectral_radius']:.4f}; re-simulated: {v.get('status')}, rho "
          f"{v.get('spectral_radius')}, walk {v.get('walk')}", flush=True)
    return s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=10, help="iterations of each follow-up")
    ap.add_argument("--only", nargs="*", default=["stable", "robust", "human", "physical"])
    ap.add_argument("--set", action="append", default=[], help="override for the follow-ups")
    a = ap.parse_args(argv)
    if "stable" in a.only:
        s = optimize("stable")
        v = s["final"].get("verification") or {}
        if not (v.get("stable") and v.get("status") == "converged"
                and v["walk"]["steps_completed"] == v["walk"]["steps_requested"]):
            print("no stable gait: configs/paper.toml not written")
            return 1
        text = (HERE / "stable" / "optimized.toml").read_text()
        (ROOT / "configs/paper.toml").write_text(
            "# The paper's biped at a stable gait: written by experiments/design/run_experiments.py\n"
            "# from `jaxwalk optimize configs/optimize_stable.toml` (see experiments/design/README.md).\n"
            + text)
    for name in ("robust", "human", "physical"):
        if name in a.only:
            optimize(name, f"optimize.iterations={a.iterations}", *a.set)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
