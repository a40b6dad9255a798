"""Holonomic constraints and their multipliers (paper eqs. 5, 6, 8).

Sign convention (the biped's, jaxwalk/models/knees_feet.py): ``M qdd + C qd + N = B u + A^T lambda``, so ``lambda``
is the physical contact force on the robot. With ``h = C qd + N`` and
``a = Adot qd``:

    lambda = (A M^-1 A^T)^-1 (A M^-1 (h - B u) - a)        (eq. 6)
    qdd    = M^-1 (B u - h + A^T lambda)                   (eq. 8)

Shapes: ``q, qd: (n,)``, ``u: (m,)``, ``A: (c, n)``, ``lambda: (c,)``.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from .. import linalg
from ..mechanics import Lagrangian, point_velocity_derivative


class Manipulator(eqx.Module):
    """The equations of motion of one domain, evaluated at one state."""

    q: Array
    qd: Array
    M: Array  # (n, n)
    h: Array  # (n,) C qd + N
    N: Array  # (n,)
    B: Array  # (n, m)
    A: Array  # (c, n)
    a: Array  # (c,) Adot qd
    extras: tuple | None = None  # PointMasses: (J (2k, n), Jdot qd (2k,), m (2k,))

    def multiplier(self, u: Array) -> Array:
        """Constraint force ``lambda(q, qd, u)``, ``(c,)`` (eq. 6)."""
        return multiplier(self.M, self.h - self.B @ u, self.A, self.a)

    def accelerations(self, u: Array) -> tuple[Array, Array]:
        """``(qdd, lambda)`` under input ``u`` with the constraints held (eq. 8)."""
        lam = self.multiplier(u)
        rhs = self.B @ u - self.h + self.A.T @ lam
        return linalg.spd_solve(self.M, rhs), lam


def multiplier(M: Array, f: Array, A: Array, a: Array) -> Array:
    """``(A M^-1 A^T)^-1 (A M^-1 f - a)`` for generalised force ``f = h - B u``."""
    if A.shape[0] == 0:
        return jnp.zeros((0,), M.dtype)
    MinvAT = linalg.spd_solve(M, A.T)
    return linalg.spd_solve(A @ MinvAT, MinvAT.T @ f - a)


class Mechanics(eqx.Module):
    """A domain's Lagrangian, its actuated relative joints and its holonomic constraint.

    ``joints(q, p) -> (m,)`` are the relative angles the inputs act on
    (``B = (d joints / dq)^T``); ``constraint(q, p) -> (c,)`` is ``eta``.
    """

    lagrangian: Lagrangian
    joints: Callable | None = None
    constraint: Callable | None = None

    def at(self, q: Array, qd: Array, p) -> Manipulator:
        M, Cqd, N, extras = self.lagrangian.terms(q, qd, p)
        n = q.shape[0]
        B = jnp.zeros((n, 0)) if self.joints is None else jax.jacfwd(self.joints)(q, p).T
        A, a = constraint_terms(self.constraint, q, qd, p)
        return Manipulator(q, qd, M, Cqd + N, N, B, A, a, extras)


def constraint_terms(constraint: Callable | None, q: Array, qd: Array, p):
    """``(A, Adot qd)`` of ``eta = constraint(q, p)``: ``(c, n)`` and ``(c,)``."""
    if constraint is None:
        return jnp.zeros((0, q.shape[0])), jnp.zeros((0,))
    A = jax.jacfwd(constraint)(q, p)
    return A, point_velocity_derivative(constraint, q, qd, p)
