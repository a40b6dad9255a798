"""Re-solve the final gait of every committed design run with the current core:
Newton from the run's ``optimized.toml`` (its fixed point as ``[initial]``), and the
state and eigenvalue magnitudes against the run's own verification (``summary.json``,
``final.verification``). The check that a faster core keeps every design answer.

    python experiments/design/recheck.py [RUN_DIR ...]   # default: every run here

Prints one line a run and writes ``recheck.json`` here.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

from jaxwalk.analysis import eigenvalues, find_gait, gait_status
from jaxwalk.cli import compilation_cache
from jaxwalk.config import load

HERE = Path(__file__).parent


def main(argv=None):
    compilation_cache()
    runs = [Path(a) for a in (argv if argv is not None else sys.argv[1:])] or sorted(
        d for d in HERE.iterdir() if (d / "optimized.toml").exists())
    out = []
    for d in runs:
        ref = json.loads((d / "summary.json").read_text())["final"]["verification"]
        cfg = load(d / "optimized.toml")
        fp = cfg.settings["fixedpoint"]
        t = time.time()
        g = find_gait(cfg.model, cfg.initial, cfg.params, cfg.solver, fp["tol"], fp["max_iter"])
        mags = np.sort(np.abs(eigenvalues(g.jacobian)))[::-1]
        row = {"run": d.name, "status": gait_status(g, fp["tol"]), "wall_s": round(time.time() - t, 1),
               "residual": float(g.residual), "iterations": int(g.iterations),
               "state_max_diff": float(np.max(np.abs(np.asarray(g.z) - ref["state"]))),
               "eig_mag_max_diff": float(np.max(np.abs(mags[:4] - np.asarray(ref["eigenvalue_magnitudes"][:4])))),
               "spectral_radius": float(mags[0]), "was": ref["spectral_radius"]}
        out.append(row)
        print(json.dumps(row), flush=True)
    (HERE / "recheck.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
