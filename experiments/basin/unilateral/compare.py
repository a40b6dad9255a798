"""The paper's basin against the same states under unilateral contacts.

    python experiments/basin/unilateral/compare.py [--sample 400]

Reads ``experiments/basin/unilateral/basin.npz`` (``jaxwalk basin
configs/basin_unilateral.toml``) and the committed ``experiments/basin/paper/basin.npz``.
Their survival samples are the same 10,000 states (checked, bitwise); the committed
slice is a 100 x 100 grid, from before resolutions had to be odd, so the 101 x 101
slice is run here again under the paper's contacts (``paper_slice.npz``, resumable
by being kept). Then:

- ``compare.json``: per committed outcome (hyperextension, contact_pull, ...), what
  the same states do under unilateral contacts; shares side by side; and, for an
  even sample of ``--sample`` states, the mode, the edge (the constraint whose
  event ended the mode) and the status each unilateral step ends with, and the
  mode sequences taken;
- ``survival_both.png``: both survival curves (converged, and the share that
  finishes a first step), Wilson 95 % intervals.
"""

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sample", type=int, default=400, help="states whose failing mode and edge are traced")
    args = ap.parse_args(argv)

    import jax

    from jaxwalk import step
    from jaxwalk.simulate import ran
    from jaxwalk.batch import OUTCOMES, run_batch
    from jaxwalk.config import load
    from jaxwalk.status import STEP
    from jaxwalk.studies.basin import spec, wilson

    uni = np.load(HERE / "basin.npz")
    old = np.load(ROOT / "experiments/basin/paper/basin.npz")
    names = list(OUTCOMES)
    assert list(uni["outcome_names"]) == names
    recode = np.array([names.index(n) for n in old["outcome_names"]])  # an older basin's codes, by name
    old = {**old, "outcome": recode[old["outcome"]]}
    g_u, g_o = list(uni["group_names"]), list(old["group_names"])
    surv_u, surv_o = uni["group"] != g_u.index("slice_0"), old["group"] != g_o.index("slice_0")
    assert np.array_equal(uni["states"][surv_u], old["states"][surv_o]), "the survival samples differ"
    assert np.array_equal(uni["z_star"], old["z_star"])

    # the paper's contacts on the unilateral basin's slice (its 101 x 101 grid)
    paper_cfg = load(ROOT / "configs/basin_paper.toml")
    sp = spec(paper_cfg)
    sl = uni["group"] == g_u.index("slice_0")
    kept = HERE / "paper_slice.npz"
    if kept.exists() and np.array_equal(np.load(kept)["states"], uni["states"][sl]):
        ps = dict(np.load(kept))
    else:
        r = run_batch(paper_cfg.model, uni["states"][sl], paper_cfg.params, paper_cfg.solver, sp.steps,
                      uni["z_star"], sp.tol, sp.chunk, sp.batch, stop_near=sp.stop_near)
        ps = {"states": uni["states"][sl], "outcome": np.asarray(r.outcome), "survived": np.asarray(r.survived),
              "failed_step": np.asarray(r.failed_step)}
        np.savez(kept, **ps)
    paper = np.empty(len(uni["outcome"]), int)  # the paper's outcome of every unilateral state
    paper[sl], paper[surv_u] = ps["outcome"], old["outcome"][surv_o]

    def counts(o):
        c = Counter(names[i] for i in o)
        return {k: c[k] for k in names if c[k]}

    by_outcome = {names[k]: {"n": int(np.sum(paper == k)), "unilateral": counts(uni["outcome"][paper == k])}
                  for k in np.unique(paper)}
    shares = {"paper": counts(paper), "unilateral": counts(uni["outcome"]),
              "committed_paper_basin (100 x 100 slice)": counts(old["outcome"])}

    # why the unilateral steps end: an even sample, unbatched steps (vmap) with their logs
    cfg = load(ROOT / "configs/basin_unilateral.toml")
    table = cfg.model.table
    idx = np.linspace(0, len(uni["outcome"]) - 1, args.sample).astype(int)
    run = jax.jit(jax.vmap(lambda z: step(cfg.model, z, cfg.params, cfg.solver)[1]))
    info = run(jax.numpy.asarray(uni["states"][idx]))
    ends, seqs = Counter(), Counter()
    for j in range(len(idx)):
        modes = [m for _, m in ran(jax.tree.map(lambda a: a[j], info))]
        e = np.asarray(info.edges[j])[len(modes) - 1] if modes else -1
        status = STEP.names[int(info.status[j])]
        where = table.names[modes[-1]] if modes else f"{table.names[table.section[0]]} (the step's start)"
        ends[f"{where} / {table.edges[e] if e >= 0 else 'failure'} / {status}"] += 1
        seqs[" ".join(table.names[m] for m in modes) or "(none)"] += 1
    agree = np.mean([STEP.names[int(s)] == names[o] for s, o in zip(np.asarray(info.status), uni["outcome"][idx])])

    out = {"n": int(len(paper)), "shares": shares, "paper_outcome_to_unilateral": by_outcome,
           "sample": {"n": len(idx), "status_equals_basin_outcome": float(agree),
                      "ends (mode / edge / status)": dict(ends.most_common()),
                      "sequences": dict(seqs.most_common())}}
    (HERE / "compare.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    radii = json.loads((HERE / "summary.json").read_text())["survival"]["radii"]
    r = np.array([x["radius"] for x in radii])
    for label, o, f, grp, gn, style in (("paper contacts", old["outcome"], old["failed_step"], old["group"], g_o, "-"),
                                        ("unilateral contacts", uni["outcome"], uni["failed_step"], uni["group"], g_u,
                                         "--")):
        for what, ok, colour in (("converged", lambda s: o[s] == 0, "C0"),
                                 ("finished step 1", lambda s: (f[s] < 0) | (f[s] > 1), "C1")):
            k = np.array([np.sum(ok(grp == gn.index(f"radius_{i}"))) for i in range(len(r))])
            n = np.array([np.sum(grp == gn.index(f"radius_{i}")) for i in range(len(r))])
            lo, hi = np.array([wilson(int(a), int(b)) for a, b in zip(k, n)]).T
            ax.errorbar(r, k / n, yerr=[k / n - lo, hi - k / n], fmt=style + "o", color=colour, ms=3,
                        capsize=2, label=f"{label}: {what}")
    ax.set_xscale("log")
    ax.set_xlabel("perturbation radius r (z = z* + r scale u, u in the unit ball)")
    ax.set_ylabel("fraction of 1,000 states per radius")
    ax.set_title("Survival of the paper.toml gait's neighbourhood")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "survival_both.png", dpi=120)


if __name__ == "__main__":
    main()
