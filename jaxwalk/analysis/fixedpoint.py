"""Periodic gaits: fixed points of the step map and their stability.

Newton (``optimistix.Newton``, Jacobian by forward mode through the event solves;
:func:`jaxwalk.analysis.sensitivity.fixed_point`) on ``F(z) = P(z) - z`` in the section's free coordinates; eigenvalues of
``dP/dz`` at the fixed point by ``jax.jacfwd``. A gait is *converged* when the
residual ``|P(z) - z|_inf`` is below ``tol`` and the step itself ends ``ok``.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ..hybrid.graph import HybridModel
from ..simulate import Solver, step
from ..status import OK, name
from .sensitivity import fixed_point


class Gait(eqx.Module):
    z: Array  # (s,) fixed point on the section
    residual: Array  # |P(z) - z|_inf (inf if the step from z fails)
    status: Array  # step status at z
    iterations: Array
    jacobian: Array  # (s, s)


_fixed_point = eqx.filter_jit(fixed_point)


@eqx.filter_jit
def _jacobian(model, z, p, solver):
    def P(z_):
        z1, info = step(model, z_, p, solver)
        return z1, (z1, info)

    J, (z1, info) = jax.jacfwd(P, has_aux=True)(z)
    return J, z1, info


def linearise(model: HybridModel, z: Array, p, solver: Solver):
    """``(dP/dz (s, s), P(z), StepInfo)`` by forward mode."""
    return _jacobian(model, z, p, solver.replace(adjoint="forward"))


def find_gait(model: HybridModel, z0: Array, p, solver: Solver, tol: float = 1e-10,
              max_iter: int = 40) -> Gait:
    """Newton from ``z0``. Never raises for a bad guess: read ``status``/``residual``."""
    solver = solver.replace(adjoint="forward")
    z, iters = _fixed_point(model, jnp.asarray(z0, float), p, solver, tol, max_iter)
    if not bool(jnp.all(jnp.isfinite(z))):
        z = jnp.asarray(z0, float)
    J, z1, info = linearise(model, z, p, solver)
    residual = jnp.where(info.status == OK, jnp.max(jnp.abs(z1 - z)), jnp.inf)
    return Gait(z, residual, info.status, iters, J)


def eigenvalues(J) -> np.ndarray:
    """Eigenvalues of the linearised step map, sorted by decreasing magnitude."""
    ev = np.linalg.eigvals(np.asarray(J))
    return ev[np.argsort(-np.abs(ev))]


def gait_status(g: Gait, tol: float) -> str:
    """``converged``, the step's failure name, or ``not_converged``."""
    if int(g.status) != OK:
        return name(g.status)
    if not np.isfinite(float(g.residual)) or float(g.residual) > tol:
        return "not_converged"
    return "converged"
