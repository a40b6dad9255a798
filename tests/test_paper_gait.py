"""configs/paper.toml, the stable biped gait found by ``jaxwalk optimize
configs/optimize_stable.toml``, is what it claims: a fixed point to 1e-10 whose
every step-map eigenvalue lies inside the unit circle, and 50 steps walk."""

from pathlib import Path

import numpy as np

from jaxwalk import runs
from jaxwalk.config import load
from jaxwalk.simulate import walk
from jaxwalk.status import OK

PAPER = Path(__file__).parents[1] / "configs" / "paper.toml"


def test_paper_toml_is_a_stable_fixed_point_that_walks_50_steps():
    cfg = load(PAPER)
    s, gait, info = runs.fixedpoint(cfg)  # what `jaxwalk fixedpoint configs/paper.toml` reports
    assert s["status"] == "converged"
    assert s["residual"] < 1e-10
    assert max(s["eigenvalue_magnitudes"]) < 1.0, s["eigenvalue_magnitudes"]
    zs, infos = walk(cfg.model, gait.z, cfg.params, cfg.solver, 50)
    assert len(infos) == 50 and all(int(i.status) == OK for i in infos)
    # a walk that stays on its own fixed point (rounding only, stable map)
    assert np.max(np.abs(np.asarray(zs[-1]) - np.asarray(gait.z))) < 1e-8
