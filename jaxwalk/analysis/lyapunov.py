"""A differentiable size of a gait's basin: the largest ball of section
perturbations that a quadratic Lyapunov function of the linearised step map
proves safe.

In scaled coordinates ``eta = (z - z*) / scale`` the linearised map is
``eta' = A eta`` with ``A = diag(1/scale) dP/dz diag(scale)``. If ``|eig A| < 1``,
``P`` solving ``A^T P A - P = -I`` makes every ellipsoid ``E(L) = {eta^T P eta <= L^2}``
forward invariant: a state inside stays inside on every later step. A margin
``m_i`` (a failure function at one sample of the step, > 0 away from it; every
sample is its own margin, so that a dip that is not the least at ``z*`` but falls
fast with the state counts) is linearised as ``m_i + g_i . eta``
(``g_i = scale * dm_i/dz``); its least value
on ``E(L)`` is ``m_i - L sqrt(g_i^T P^{-1} g_i)``. So ``E(L)`` with
``L = min_i m_i / sqrt(g_i^T P^{-1} g_i)`` is the largest invariant ellipsoid on
which no linearised margin reaches zero, and the ball ``|eta| <= R`` with
``R = L / sqrt(lambda_max(P))`` is the largest one inside it. ``R`` is in the
units of ``jaxwalk basin``'s survival radii (``z = z* + r scale u``): to first
order, every perturbation of radius below ``R`` returns without failing.

It is a lower bound of the linearisation, not of the robot: it knows only the
margins it is given (a fall that no failure function measures is not in it) and
trusts the linear map over the whole ellipsoid. ``jaxwalk basin`` is the check.
"""

import jax.numpy as jnp
from jaxtyping import Array


def lyapunov_matrix(A: Array) -> Array:
    """``P (s, s)``, symmetric, solving ``A^T P A - P = -I`` (the Kronecker form
    ``(I - A^T (x) A^T) vec P = vec I``, one dense solve). Positive definite iff
    every ``|eig A| < 1``."""
    s = A.shape[0]
    K = jnp.eye(s * s) - jnp.kron(A.T, A.T)
    P = jnp.linalg.solve(K, jnp.eye(s).reshape(-1)).reshape(s, s)
    return 0.5 * (P + P.T)


def invariant_radius(J: Array, m: Array, G: Array, scale: Array, use: Array | None = None) -> Array:
    """``R``, the radius (in ``scale`` units) of the largest ball of perturbations
    inside the largest invariant Lyapunov ellipsoid on which no linearised margin
    reaches zero (module docstring). Negative if a margin is already negative at
    the fixed point; 0 if the map is not stable (no such ellipsoid).

    **Arguments:** ``J (s, s)`` = ``dP/dz`` at the fixed point; ``m (k,)`` the
    margins there; ``G (k, s)`` = ``dm/dz``; ``scale (s,)`` > 0; ``use (k,)``
    bool, the margins that count (default all).

    **Returns:** a scalar, differentiable in all four where the map is stable.
    """
    stable = jnp.max(jnp.abs(jnp.linalg.eigvals(J))) < 1.0
    A = J * scale[None, :] / scale[:, None]
    A = jnp.where(stable, A, 0.0)  # a safe operand where there is no Lyapunov function
    P = lyapunov_matrix(A)
    g = G * scale[None, :]
    q = jnp.einsum("ki,ki->k", g, jnp.linalg.solve(P, g.T).T)
    # a margin that does not move with the state bounds nothing (unless already < 0)
    use = jnp.ones(m.shape, bool) if use is None else jnp.asarray(use, bool)
    L = jnp.min(jnp.where(~use, jnp.inf, jnp.where(q > 0, m / jnp.sqrt(jnp.where(q > 0, q, 1.0)), jnp.where(m < 0, -jnp.inf, jnp.inf))))
    R = L / jnp.sqrt(jnp.linalg.eigvalsh(P)[-1])
    return jnp.where(stable, R, 0.0)
