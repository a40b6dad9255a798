"""Lagrangian mechanics by autodiff.

A mechanical system is given by its kinetic energy ``T(q, qd, p)`` and potential
energy ``V(q, p)`` (:class:`Lagrangian`), or by point masses (:class:`PointMasses`). Everything else —
the mass matrix ``M(q)``, the Coriolis/centripetal term ``C(q, qd) qd``, the gravity
vector ``N(q) = dV/dq`` and point Jacobians — is derived with JAX autodiff; no
matrix is ever typed in by hand.

Shapes: ``q, qd: (n,)``; positions ``(k, 2)``; ``M: (n, n)``.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array


def point_mass_energies(positions: Callable, masses: Callable, gravity: Callable):
    """``(T, V)`` of point masses.

    ``positions(q, p) -> (k, 2)`` (x, y of each mass), ``masses(p) -> (k,)``,
    ``gravity(p) -> scalar`` (g). ``T = sum m |v|^2 / 2``, ``V = sum m g y``.
    """

    def kinetic(q, qd, p):
        _, v = jax.jvp(lambda q_: positions(q_, p), (q,), (qd,))
        return 0.5 * jnp.sum(masses(p) * jnp.sum(v**2, axis=-1))

    def potential(q, p):
        return gravity(p) * jnp.sum(masses(p) * positions(q, p)[:, 1])

    return kinetic, potential


class Lagrangian(eqx.Module):
    """``L = T(q, qd) - V(q)``; ``T`` must be quadratic in ``qd``."""

    kinetic: Callable  # (q, qd, p) -> scalar
    potential: Callable  # (q, p) -> scalar

    def mass_matrix(self, q: Array, p) -> Array:
        """``M(q)``, ``(n, n)``: the Hessian of ``T`` in ``qd``."""
        return jax.hessian(lambda qd: self.kinetic(q, qd, p))(jnp.zeros_like(q))

    def coriolis(self, q: Array, qd: Array, p) -> Array:
        """``C(q, qd) qd``, ``(n,)`` = ``d/dt(dT/dqd)|_{qdd=0} - dT/dq``."""
        dT_dqd = lambda q_: jax.grad(self.kinetic, 1)(q_, qd, p)
        _, mdot_qd = jax.jvp(dT_dqd, (q,), (qd,))
        return mdot_qd - jax.grad(self.kinetic, 0)(q, qd, p)

    def gravity(self, q: Array, p) -> Array:
        """``N(q) = dV/dq``, ``(n,)``."""
        return jax.grad(self.potential, 0)(q, p)

    def energy(self, q: Array, qd: Array, p) -> Array:
        """Total mechanical energy ``T + V``, scalar."""
        return self.kinetic(q, qd, p) + self.potential(q, p)

    def terms(self, q: Array, qd: Array, p):
        """``(M, C qd, N, extras)`` at one state (``extras`` is ``None`` here)."""
        return self.mass_matrix(q, p), self.coriolis(q, qd, p), self.gravity(q, p), None


class PointMasses(Lagrangian):
    """Point masses (``positions(q, p) -> (k, 2)``, ``masses(p) -> (k,)``,
    ``gravity(p) -> g``), with ``M``, ``C qd`` and ``N`` from the stacked position
    Jacobian ``J`` ``(2k, n)`` in forward mode only (cheaper to compile than the
    generic Hessian path, and exactly equal):
    ``M = J^T m J``, ``C qd = J^T m (Jdot qd)``, ``N = J^T m (0, g)``."""

    positions: Callable
    masses: Callable
    g: Callable

    def __init__(self, positions: Callable, masses: Callable, gravity: Callable):
        self.kinetic, self.potential = point_mass_energies(positions, masses, gravity)
        self.positions, self.masses, self.g = positions, masses, gravity

    def _flat(self, q, p):
        return self.positions(q, p).reshape(-1)

    def terms(self, q: Array, qd: Array, p):
        """``(M, C qd, N, extras)`` with ``extras = (J (2k, n), Jdot qd (2k,), m (2k,))``."""
        J = jax.jacfwd(self._flat)(q, p)
        Jdqd = point_velocity_derivative(self._flat, q, qd, p)
        return point_mass_terms(J, Jdqd, self.masses(p), self.g(p))

    def mass_matrix(self, q, p):
        return self.terms(q, jnp.zeros_like(q), p)[0]

    def coriolis(self, q, qd, p):
        return self.terms(q, qd, p)[1]

    def gravity(self, q, p):
        return self.terms(q, jnp.zeros_like(q), p)[2]


def point_mass_terms(J: Array, Jdqd: Array, masses: Array, g) -> tuple:
    """``(M, C qd, N, (J, Jdot qd, m))`` of point masses from their stacked position
    Jacobian ``J`` ``(2k, n)``, ``Jdot qd`` ``(2k,)``, ``masses`` ``(k,)`` and ``g``:
    ``M = J^T m J``, ``C qd = J^T m (Jdot qd)``, ``N = J^T m (0, g)``."""
    m = jnp.repeat(masses, 2)
    gy = jnp.tile(jnp.stack([jnp.zeros(()), jnp.asarray(g)]), m.shape[0] // 2)
    return J.T @ (m[:, None] * J), J.T @ (m * Jdqd), J.T @ (m * gy), (J, Jdqd, m)


def point_velocity_derivative(point: Callable, q: Array, qd: Array, p) -> Array:
    """``Jdot(q, qd) qd`` of a point, ``(d,)``: its acceleration when ``qdd = 0``."""
    vel = lambda q_: jax.jvp(lambda r: point(r, p), (q_,), (qd,))[1]
    return jax.jvp(vel, (q,), (qd,))[1]


def unit(theta: Array) -> Array:
    """Unit vector ``e(theta) = (sin theta, cos theta)`` of a link at absolute angle
    ``theta`` (from the upward vertical, positive towards +x). Shape ``(..., 2)``."""
    return jnp.stack([jnp.sin(theta), jnp.cos(theta)], axis=-1)
