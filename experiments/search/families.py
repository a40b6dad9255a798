"""The families of each committed search under the current rule (neighbouring gaits
within ``family_tol``, or joined by a continuation lane), recomputed from its
``search.npz``: for the runs whose chunks are of an older config hash, whose
``summary.json`` still holds the families of the rule of their day.

    python experiments/search/families.py
"""

from pathlib import Path

import numpy as np

from jaxwalk.config import load
from jaxwalk.studies.search import continuation_links, families, neighbours, spec

HERE = Path(__file__).parent
ROOT = HERE.parents[1]

for run in ("compass", "design", "paper", "feasible", "stance_rest", "gamma"):
    a = np.load(HERE / run / "search.npz")
    sp = spec(load(ROOT / "configs" / f"search_{run}.toml", ()), ROOT / "configs")
    lanes = {"point": a["lane_point"], "source": a["lane_source"], "z0": a["lane_z0"], "z": a["lane_z"],
             "outcome": a["lane_outcome"]}
    gp, st = a["gait_point"], a["gait_state"]
    nbrs = neighbours(sp, a["points"])
    old = families(gp, st, nbrs, sp.family_tol)
    new = families(gp, st, nbrs, sp.family_tol, continuation_links(lanes, gp, st, sp.distinct_tol))
    sizes = lambda f: sorted(np.bincount(f).tolist(), reverse=True)[:5] if len(f) else []
    print(f"{run}: {len(gp)} gaits; family_tol alone {len(set(old))} families {sizes(old)}; "
          f"with continuation links {len(set(new))} {sizes(new)}")
