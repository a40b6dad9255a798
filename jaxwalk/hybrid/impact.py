"""Kinematic constraints and plastic impacts (paper eqs. 9, 10).

A reset through an impact is ``R = (J pi) o P o iota``: embed the source state
(``iota``, velocities by its pushforward), make the velocities of ``kappa`` zero
with the plastic impact map ``P`` in the embedded model, then project and relabel
(``pi`` and ``J``, one map ``project``, velocities by its pushforward).

Shapes: source state ``x = (q, qd)``, ``(2 n_s,)``; target ``(2 n_t,)``.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from ..mechanics import Lagrangian


def plastic_impact(M: Array, E: Array, qd: Array, rows: Array | None = None) -> Array:
    """``P(q, qd) = qd - M^-1 E^T (E M^-1 E^T)^-1 E qd`` (eq. 9), ``(n,)``. With
    ``rows`` (``(d,)`` booleans) only those rows of ``E`` are impacted (the others
    are zeroed; none: the identity), as a mode table's resets need."""
    if rows is not None:
        E = jnp.where(rows[:, None], E, 0.0)
    MinvET = jnp.linalg.solve(M, E.T)
    G = E @ MinvET if rows is None else E @ MinvET + jnp.diag(jnp.where(rows, 0.0, 1.0))
    return qd - MinvET @ jnp.linalg.solve(G, E @ qd)


def push(f: Callable, q: Array, qd: Array, p) -> tuple[Array, Array]:
    """A configuration map and its pushforward: ``(f(q), df/dq qd)``."""
    return jax.jvp(lambda q_: f(q_, p), (q,), (qd,))


def _identity(q, p):
    return q


class ImpactReset(eqx.Module):
    """The reset ``x -> R(x)`` of eq. 10.

    ``lagrangian`` and ``kappa(q, p) -> (d,)`` live in the embedded coordinates;
    ``embed(q_s, p)`` is ``iota`` and ``project(q_e, p)`` is ``J pi``.
    """

    lagrangian: Lagrangian
    kappa: Callable
    embed: Callable = _identity
    project: Callable = _identity

    def impact(self, x: Array, p):
        """``(q_e, qd_e before, qd_e after)`` in the embedded coordinates."""
        n = x.shape[0] // 2
        q, qd = push(self.embed, x[:n], x[n:], p)
        E = jax.jacfwd(self.kappa)(q, p)
        return q, qd, plastic_impact(self.lagrangian.mass_matrix(q, p), E, qd)

    def __call__(self, x: Array, p) -> Array:
        q, _, qd = self.impact(x, p)
        return jnp.concatenate(push(self.project, q, qd, p))


def impact_reset(lagrangian, kappa, embed=None, project=None) -> ImpactReset:
    return ImpactReset(lagrangian, kappa, embed or _identity, project or _identity)


def coordinate_map(f: Callable) -> Callable:
    """A reset with no impact: ``x -> (f(q), df/dq qd)`` (identity resets, drops)."""

    def reset(x: Array, p) -> Array:
        n = x.shape[0] // 2
        return jnp.concatenate(push(f, x[:n], x[n:], p))

    return reset
