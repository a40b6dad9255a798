"""Re-run a random sample of a committed basin's states with the current core and
compare outcome, steps survived and failed step state by state (and the final
section states): the check that a faster core keeps every basin answer.

    python experiments/basin/resample.py [--n 1000] [--seed 0 | --first] [--with solver_failed ...]
        [--config configs/basin_paper.toml] [--npz experiments/basin/paper/basin.npz]
        [--set solver.method=adams ...] [--json resample.json]

``--with`` adds every state whose committed outcome is one of those named (a rare
outcome a random sample would miss); ``--first`` takes the first ``--n`` states;
``--set`` changes the config, e.g. its solver (the basin of another method's step
map, from that map's own gait). Prints the counts and writes them to ``--json``
(default ``resample.json`` beside the npz).
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from jaxwalk.analysis import find_gait
from jaxwalk.studies.basin import spec
from jaxwalk.batch import OUTCOMES, run_batch
from jaxwalk.cli import compilation_cache
from jaxwalk.config import load


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/basin_paper.toml")
    ap.add_argument("--npz", default="experiments/basin/paper/basin.npz")
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--with", dest="extra", nargs="+", default=[], choices=OUTCOMES)
    ap.add_argument("--first", action="store_true", help="the first --n states, not a random sample")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value, e.g. solver.method=adams (another solver's basin)")
    ap.add_argument("--json", help="where to write the counts (default: resample.json beside the npz)")
    a = ap.parse_args(argv)
    compilation_cache()
    cfg = load(a.config, tuple(a.set))
    ref = np.load(a.npz)
    b, fp = spec(cfg), cfg.settings["fixedpoint"]
    t = time.time()
    g = find_gait(cfg.model, cfg.initial, cfg.params, cfg.solver, fp["tol"], fp["max_iter"])
    z_star = np.asarray(g.z)
    pick = (np.arange(a.n) if a.first else
            np.random.default_rng(a.seed).choice(len(ref["states"]), a.n, replace=False))
    extra = np.flatnonzero(np.isin(ref["outcome"], [OUTCOMES.index(o) for o in a.extra]))
    pick = np.union1d(pick, extra)
    r = run_batch(cfg.model, ref["states"][pick], cfg.params, cfg.solver, b.steps, z_star, b.tol,
                  chunk=b.chunk, batch=b.batch, stop_near=b.stop_near)
    names = list(ref["outcome_names"])
    assert list(OUTCOMES[: len(names)]) == names, (names, OUTCOMES)  # new outcomes are appended
    same = r.outcome == ref["outcome"][pick]
    out = {
        "n": len(pick), "seed": None if a.first else a.seed, "first": a.first, "set": a.set, "with": a.extra, "wall_s": round(time.time() - t, 1),
        "z_star_max_diff": float(np.max(np.abs(z_star - ref["z_star"]))),
        "outcome_equal": int(same.sum()),
        "survived_equal": int((r.survived == ref["survived"][pick]).sum()),
        "failed_step_equal": int((r.failed_step == ref["failed_step"][pick]).sum()),
        "final_state_max_diff": float(np.max(np.abs(r.z - ref["final_state"][pick]))),
        "outcomes": {n: int((r.outcome == i).sum()) for i, n in enumerate(names) if (r.outcome == i).any()},
        "changed": [{"state": int(i), "was": names[ref["outcome"][i]], "now": names[o]}
                    for i, o in zip(pick[~same], r.outcome[~same])],
    }
    print(json.dumps(out, indent=1))
    Path(a.json or Path(a.npz).with_name("resample.json")).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
