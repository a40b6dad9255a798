"""configs/paper.toml, the stable biped gait found by ``jaxwalk optimize
configs/optimize_stable.toml``, is what it claims: a fixed point to 1e-10 whose
every step-map eigenvalue lies inside the unit circle, that walks 50 steps, and
that pulls a perturbed state back (stability seen by simulation, not only by the
linearisation)."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxwalk.analysis import eigenvalues, linearise
from jaxwalk.config import load
from jaxwalk.simulate import walk
from jaxwalk.status import OK

PAPER = Path(__file__).parents[1] / "configs" / "paper.toml"


def test_paper_toml_is_a_stable_fixed_point_that_walks_50_steps():
    # the stored fixed point itself (`jaxwalk fixedpoint configs/paper.toml` runs
    # Newton from it as well: its program takes ~9 minutes to compile here, so the
    # test checks the result directly; the Newton path is tested on the compass)
    cfg = load(PAPER)
    z = jnp.asarray(cfg.initial)
    J, z1, info = linearise(cfg.model, z, cfg.params, cfg.solver)
    assert int(info.status) == OK
    assert float(jnp.max(jnp.abs(z1 - z))) < 1e-10
    mags = np.abs(eigenvalues(J))
    rho = float(mags.max())
    assert rho < 1.0, mags
    zs, infos = walk(cfg.model, z, cfg.params, cfg.solver, 50)
    assert len(infos) == 50 and all(int(i.status) == OK for i in infos)
    # a walk that stays on its own fixed point (rounding only, stable map)
    assert np.max(np.abs(np.asarray(zs[-1]) - np.asarray(z))) < 1e-8
    # a 1e-4 perturbation of the stance-leg rate (small against the knee's 2e-4 rad
    # clearance at toe strike) decays: after 30 steps the linear prediction is
    # rho^30 |d| (rho = 0.83: ~4e-3 |d|); allow 10x that for the other modes' transient
    d = 1e-4
    zs, infos = walk(cfg.model, z.at[3].add(d), cfg.params, cfg.solver, 30)
    assert len(infos) == 30 and all(int(i.status) == OK for i in infos)
    err = float(jnp.max(jnp.abs(zs[-1] - z)))
    assert err < 10 * rho**30 * d, err


def test_the_searched_gait_at_the_papers_gamma_is_stable_and_walks():
    """configs/paper_gamma008.toml, the most stable point of ``jaxwalk search
    configs/search_paper.toml`` re-solved at rtol 1e-10: at the paper's gamma = 0.08,
    a fixed point to 1e-10, every eigenvalue inside the unit circle, 50 steps walked
    (the same compiled programs as the test above: only parameters change)."""
    cfg = load(PAPER.with_name("paper_gamma008.toml"))
    assert float(cfg.params.gamma) == 0.08
    z = jnp.asarray(cfg.initial)
    J, z1, info = linearise(cfg.model, z, cfg.params, cfg.solver)
    assert int(info.status) == OK and float(jnp.max(jnp.abs(z1 - z))) < 1e-10
    assert float(np.abs(eigenvalues(J)).max()) < 1.0
    zs, infos = walk(cfg.model, z, cfg.params, cfg.solver, 50)
    assert len(infos) == 50 and all(int(i.status) == OK for i in infos)
    assert np.max(np.abs(np.asarray(zs[-1]) - np.asarray(z))) < 1e-8


def test_the_gait_under_the_time_independent_lambda_law_is_a_stable_fixed_point_that_walks():
    """configs/paper_gamma008_phase.toml: the searched gait's gains with every
    lambda-zeroing ramp in time replaced by the phase law (a = 0, b != 0 in every
    domain that has one): a stable fixed point to 1e-10 that walks 50 steps."""
    cfg = load(PAPER.with_name("paper_gamma008_phase.toml"))
    p = cfg.params
    for d in ("hl", "hs", "ts", "tl"):
        assert float(getattr(p, f"a_{d}")) == 0.0 and float(getattr(p, f"b_{d}")) != 0.0
    z = jnp.asarray(cfg.initial)
    J, z1, info = linearise(cfg.model, z, p, cfg.solver)
    assert int(info.status) == OK and float(jnp.max(jnp.abs(z1 - z))) < 1e-10
    assert float(np.abs(eigenvalues(J)).max()) < 1.0
    zs, infos = walk(cfg.model, z, p, cfg.solver, 50)
    assert len(infos) == 50 and all(int(i.status) == OK for i in infos)
    assert np.max(np.abs(np.asarray(zs[-1]) - np.asarray(z))) < 1e-8
