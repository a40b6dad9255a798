"""The written-out small solves: LAPACK's answers and derivatives, no LAPACK call."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import linalg
from jaxwalk.hybrid.constraints import Manipulator, multiplier

from conftest import compass_field_hlo

EPS = np.finfo(float).eps
RNG = np.random.default_rng(0)


def _spd(n):
    X = RNG.normal(size=(n, n))
    return X @ X.T + 0.5 * np.eye(n)


def _backward_error(A, x, b):
    """``|A x - b| / (|A| |x| + |b|)``: what a backward-stable solve keeps at a few
    ``n eps`` whatever ``A``'s condition number."""
    return np.max(np.abs(A @ x - b)) / (np.linalg.norm(A, np.inf) * np.max(np.abs(x)) + np.max(np.abs(b)))


@pytest.mark.parametrize("n", [1, 2, 3, 5, 6])
def test_spd_solve_is_backward_stable_and_equals_lapack(n):
    K, b, B = _spd(n), RNG.normal(size=n), RNG.normal(size=(n, 3))
    for rhs in (b, B):
        x = np.asarray(linalg.spd_solve(jnp.asarray(K), jnp.asarray(rhs)))
        assert x.shape == rhs.shape
        assert _backward_error(K, x, rhs) <= 4 * n * EPS
        ref = np.linalg.solve(K, rhs)  # forward error: the condition number times that
        assert np.max(np.abs(x - ref)) <= 4 * n * EPS * np.linalg.cond(K) * np.max(np.abs(ref))


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_solve_pivots_and_equals_lapack(n):
    # a permutation times a well-scaled matrix: unpivoted elimination meets a zero
    # (or tiny) leading entry; partial pivoting must not
    A = np.eye(n)[RNG.permutation(n)] @ (np.eye(n) + 0.1 * RNG.normal(size=(n, n)))
    if n > 1:
        A[0, 0] = 0.0
    b, B = RNG.normal(size=n), RNG.normal(size=(n, 2))
    for rhs in (b, B):
        x = np.asarray(linalg.solve(jnp.asarray(A), jnp.asarray(rhs)))
        assert x.shape == rhs.shape
        assert _backward_error(A, x, rhs) <= 4 * n * EPS
        ref = np.linalg.solve(A, rhs)
        assert np.max(np.abs(x - ref)) <= 4 * n * EPS * np.linalg.cond(A) * np.max(np.abs(ref))


def test_spd_solve_of_an_indefinite_matrix_is_nan_not_a_number():
    x = linalg.spd_solve(jnp.array([[1.0, 2.0], [2.0, 1.0]]), jnp.ones(2))
    assert np.all(np.isnan(np.asarray(x)))


@pytest.mark.parametrize("solve", [linalg.spd_solve, linalg.solve])
def test_the_solves_differentiate_like_lapack(solve):
    K0, b0 = jnp.asarray(_spd(3)), jnp.asarray(RNG.normal(size=3))

    def sym(f):  # a perturbation of K's lower triangle, mirrored (spd_solve reads only it)
        return lambda L, b: f(K0 + L + L.T, b0 + b)

    dL, db = jnp.asarray(np.tril(RNG.normal(size=(3, 3)))), jnp.asarray(RNG.normal(size=3))
    zero = (jnp.zeros((3, 3)), jnp.zeros(3))
    _, ours = jax.jvp(sym(solve), zero, (dL, db))
    _, ref = jax.jvp(sym(jnp.linalg.solve), zero, (dL, db))
    assert np.allclose(ours, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))


def test_the_compass_vector_field_makes_no_lapack_call():
    """Its mass-matrix and controlled-symmetries solves are elementwise operations
    that vectorise over a vmapped batch, not LAPACK calls made once per lane (the
    marker is the one ``jnp.linalg.solve`` lowers to here)."""
    assert "lapack" in jax.jit(jnp.linalg.solve).lower(jnp.eye(2), jnp.ones(2)).as_text().lower()
    assert "lapack" not in compass_field_hlo()


def test_a_domains_multiplier_solves_equal_lapack():
    """The constraint force and accelerations of a Manipulator (eqs. 6, 8) against
    NumPy's dense solves of the same equations."""
    n, c, m = 5, 2, 3
    M, A = jnp.asarray(_spd(n)), jnp.asarray(RNG.normal(size=(c, n)))
    h, B, a, u = (jnp.asarray(RNG.normal(size=s)) for s in (n, (n, m), c, m))
    dyn = Manipulator(jnp.zeros(n), jnp.zeros(n), M, h, h, B, A, a)
    qdd, lam = dyn.accelerations(u)
    Mi = np.linalg.inv(np.asarray(M))
    lam_ref = np.linalg.solve(A @ Mi @ A.T, A @ Mi @ (h - B @ u) - a)
    qdd_ref = Mi @ (B @ u - h + A.T @ lam_ref)
    assert np.allclose(lam, lam_ref, rtol=1e-12, atol=0)
    assert np.allclose(qdd, qdd_ref, rtol=1e-12, atol=1e-13)
    assert np.allclose(multiplier(M, h - B @ u, A, a), lam_ref, rtol=1e-12, atol=0)
