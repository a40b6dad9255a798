"""``basin_radius``, the basin objective of ``jaxwalk optimize``: the largest ball
of perturbations that a Lyapunov function of the linearised step map proves safe
(:mod:`jaxwalk.analysis.lyapunov`). Its linear algebra on random maps, its state
derivatives on the compass gait, and its parameter derivative in both design modes."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TIGHT, gait

from jaxwalk.analysis import invariant_radius, lyapunov_matrix, quantities
from jaxwalk.analysis.sensitivity import basin_ingredients
from jaxwalk.config import ConfigError, from_dict
from jaxwalk.design import evaluate, problem, to_u


def _random_case(seed, s=6, k=3):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(s, s))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))  # the map in scaled coordinates
    scale = rng.uniform(0.2, 2.0, s)
    J = A * scale[:, None] / scale[None, :]  # dP/dz: A = diag(1/scale) J diag(scale)
    return A, J, rng.uniform(0.1, 1.0, k), rng.normal(size=(k, s)), scale, rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_ball_of_the_invariant_radius_and_all_its_images_keep_every_linearised_margin(seed):
    A, J, m, G, scale, rng = _random_case(seed)
    R = float(invariant_radius(jnp.array(J), jnp.array(m), jnp.array(G), jnp.array(scale)))
    P = np.asarray(lyapunov_matrix(jnp.array(A)))
    np.testing.assert_allclose(A.T @ P @ A - P, -np.eye(A.shape[0]), atol=1e-10)
    assert R > 0
    # points on the sphere |eta| = R, then 200 steps of the linear map: no linearised
    # margin m + G (scale eta) ever goes below zero (the ellipsoid is invariant)
    eta = rng.normal(size=(4000, A.shape[0]))
    eta *= R / np.linalg.norm(eta, axis=1, keepdims=True)
    worst = np.inf
    for _ in range(200):
        worst = min(worst, np.min(m[None, :] + (eta * scale) @ G.T))
        eta = eta @ A.T
    assert worst >= -1e-12
    # and the bound is the one the construction claims, not smaller: the ball touches
    # the ellipsoid E(L) along P's top eigenvector, and E(L) touches the active
    # margin's zero at -L P^-1 g / |g|_{P^-1}
    w, V = np.linalg.eigh(P)
    L = R * np.sqrt(w[-1])
    assert (R * V[:, -1]) @ P @ (R * V[:, -1]) == pytest.approx(L ** 2, rel=1e-12)
    g = G * scale[None, :]
    q = np.einsum("ki,ki->k", g, np.linalg.solve(P, g.T).T)
    i = np.argmin(m / np.sqrt(q))
    touch = -L * np.linalg.solve(P, g[i]) / np.sqrt(q[i])
    assert touch @ P @ touch == pytest.approx(L ** 2, rel=1e-12)
    assert abs(m[i] + g[i] @ touch) < 1e-12


def test_invariant_radius_is_zero_when_unstable_negative_when_a_margin_is_and_ignores_unused_margins():
    A, J, m, G, scale, _ = _random_case(3)
    args = lambda J_, m_: (jnp.array(J_), jnp.array(m_), jnp.array(G), jnp.array(scale))
    assert float(invariant_radius(*args(J * 1.2 / 0.9, m))) == 0.0  # |eig| = 1.2
    assert float(invariant_radius(*args(J, m * np.array([1, -1, 1])))) < 0
    R = [float(invariant_radius(*args(J, m), jnp.array(u))) for u in ([1, 1, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1])]
    assert R[0] == pytest.approx(min(R[1:]), rel=1e-14) and len(set(R[1:])) == 3


def test_margin_state_derivatives_are_central_differences_of_the_stepped_margins():
    mod, p, g = gait("compass")
    M = mod.MODEL
    ing = jax.jit(lambda z: basin_ingredients(M, z, p, TIGHT))
    J, m, G, owner = ing(g.z)
    np.testing.assert_allclose(J, g.jacobian, atol=1e-12)
    # every sample of the fall margin, each domain's entry left out; its least is the quantity
    assert m.shape == (40,) and np.all(np.asarray(owner) == 0)
    least = quantities(M, g.z, p, TIGHT, ("margin_fall",))[0]["margin_fall"]
    # the same samples from two programs: equal but for how XLA fuses each (a
    # multiply-add contracted in one and not the other moves the last bit)
    assert float(jnp.min(m)) == pytest.approx(float(least), rel=4 * np.finfo(float).eps, abs=0)
    # h = 1e-5 rad (rad/s): truncation ~h^2 m^(3) ~1e-10, solver noise (rtol 1e-12) / h ~1e-7
    h = 1e-5
    fd = np.stack([(ing(g.z.at[i].add(h))[1] - ing(g.z.at[i].add(-h))[1]) / (2 * h)
                   for i in range(g.z.shape[0])], axis=1)
    np.testing.assert_allclose(G, fd, rtol=1e-6, atol=1e-7)


def _basin_config(**extra):
    return from_dict({"model": "compass", "solver": {"rtol": 1e-12, "atol": 1e-13},
                      "optimize": {"tune": {"hip_mass": [2.0, 20.0], "a": [0.3, 0.7]}, "samples": 3,
                                   "objective": [{"quantity": "spectral_radius"},
                                                 {"quantity": "basin_radius", "weight": -1.0}],
                                   "basin_scale": {"th_st": 0.05, "thd_st": 0.5, "thd_sw": 0.5}, **extra}})


def test_central_second_order_derivatives_match_the_exact_ones():
    # "central" differences first-order programs along the IFT tangent (for models
    # whose exact second-order program is too slow to compile): O(h^2) with h = 1e-4
    # box units, plus Jacobian noise ~1e-12 / h, so ~1e-7 relative here.
    cfg = _basin_config()
    prob = problem(cfg)
    u = to_u(prob, cfg.params)
    _, _, g = gait("compass")
    exact = evaluate(cfg.model, prob, cfg.params, u, g.z, cfg.solver, 1e-12)
    central = evaluate(cfg.model, dataclasses.replace(prob, spectral_derivative="central"),
                       cfg.params, u, g.z, cfg.solver, 1e-12)
    for k in ("spectral_radius", "basin_radius"):
        assert float(central.quantities[k]) == pytest.approx(float(exact.quantities[k]), rel=1e-12), k
        assert np.all(np.abs(np.asarray(exact.jacobian[k])) > 1e-6), k
        np.testing.assert_allclose(central.jacobian[k], exact.jacobian[k], rtol=1e-6, err_msg=k)
    np.testing.assert_allclose(central.grad, exact.grad, rtol=1e-6)


@pytest.mark.parametrize("bad, field", [
    ({"basin_scale": {"nope": 1.0}}, "optimize.basin_scale"),
    ({"basin_scale": {"th_st": 0.0}}, "optimize.basin_scale.th_st"),
    ({"basin_scale": [0.1, 0.1, 0.1]}, "optimize.basin_scale"),
    ({"basin_margins": ["scuff"]}, "optimize.basin_margins"),
    ({"basin_margins": "fall"}, "optimize.basin_margins"),
])
def test_bad_basin_settings_name_the_field(bad, field):
    with pytest.raises(ConfigError, match=field):
        problem(_basin_config(**bad))
