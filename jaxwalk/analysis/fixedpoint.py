"""Periodic gaits: fixed points of the step map and their stability.

Newton on ``F(z) = P(z) - z`` in the section's free coordinates, driven from the
host on one compiled program that returns ``(dP/dz, P(z), info)`` (``jax.jacfwd``
through the event solves): the same program gives the eigenvalues of ``dP/dz`` at
the fixed point. (:func:`jaxwalk.analysis.sensitivity.fixed_point` is the
differentiable one, for the design.) A gait is *converged* when the
residual ``|P(z) - z|_inf`` is below ``tol`` and the step itself ends ``ok``.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ..hybrid.graph import HybridModel
from ..executables import program
from ..simulate import Solver, StepInfo, step
from ..status import OK, name


class Gait(eqx.Module):
    z: Array  # (s,) fixed point on the section
    residual: Array  # |P(z) - z|_inf (inf if the step from z fails)
    status: Array  # step status at z
    iterations: Array
    jacobian: Array  # (s, s)
    info: StepInfo  # of the step from z
    sequence_changed: bool = False  # Newton's last step crossed a change of the mode sequence


def sequence(info) -> tuple:
    """A step's sequence of ``(mode, edge)`` visits (host ints): what must stay the same
    for ``dP/dz`` to be the derivative of one smooth piece of the step map."""
    return tuple((int(m), int(e)) for m, e in zip(np.asarray(info.modes), np.asarray(info.edges)) if m >= 0)


@program
def jacobian_program(model, z, p, solver):
    """The compiled ``(dP/dz, P(z), info)`` with ``solver`` as given (its adjoint must
    be forward mode: :func:`linearise` sets it)."""
    def P(z_):
        z1, info = step(model, z_, p, solver)
        return z1, (z1, info)

    J, (z1, info) = jax.jacfwd(P, has_aux=True)(z)
    return J, z1, info


def linearise(model: HybridModel, z: Array, p, solver: Solver):
    """``(dP/dz (s, s), P(z), StepInfo)`` by forward mode."""
    return jacobian_program(model, z, p, solver.replace(adjoint="forward"))


def newton_step(z, J, z1, eps):
    """One host Newton iteration from ``(dP/dz, P(z))`` at ``z``: ``(z_next, small)``
    (``small``: optimistix.Newton's Cauchy termination holds), ``None`` if
    ``dP/dz - I`` is singular."""
    f = z1 - z
    try:
        diff = np.linalg.solve(J - np.eye(z.shape[0]), -f)
    except np.linalg.LinAlgError:
        return None
    small = np.max(np.abs(diff) / (eps + eps * np.abs(z))) < 1 and np.max(np.abs(f)) < eps
    return z + diff, small


def at_floor(residual: float, previous: float, tol: float) -> bool:
    """Whether Newton has reached the step map's rounding floor: the residual is within
    ``tol`` and is not below half the previous iterate's. (The Cauchy rule asks for
    ``tol / 100``; where the integrator's error in ``P`` is larger, as for the biped at
    rtol 1e-10 (~1e-10 to 1e-9), further steps only wander in the noise.)"""
    return residual <= tol and residual >= 0.5 * previous


def usable(J, z1, z, status) -> bool:
    """Whether a Newton iterate can go on: the step ended ``ok`` and all is finite."""
    return status == OK and bool(np.all(np.isfinite(z1 - z)) and np.all(np.isfinite(J)))


def stalled(residual: float, ref: tuple, k: int, stall: int | None) -> tuple:
    """The stall rule: ``(stop, ref)``, where ``ref = (r, j)`` is the residual that later
    iterates must halve and the iteration that set it. Near a root Newton squares
    its error each iteration, and even at a fold (a double root, ``dP/dz - I``
    singular) it halves the error and quarters the residual; an iteration whose
    residual has not halved in ``stall`` iterations is not converging from its
    guess (``stall=None``: never stop)."""
    if residual <= 0.5 * ref[0]:
        return False, (residual, k)
    return stall is not None and k - ref[1] >= stall, ref


def newton(model: HybridModel, z0: Array, p, solver: Solver, tol: float = 1e-10, max_iter: int = 40,
           callback=None, stall: int | None = None, seen: list | None = None):
    """Newton on ``F(z) = P(z) - z`` from the host, on the one compiled program
    :func:`linearise` (``(dP/dz, P(z), info)``) that also gives the eigenvalues: no
    Newton program of its own. The iteration and its stopping rule are
    ``optimistix.Newton(rtol=tol/100, atol=tol/100)``'s (Cauchy termination: the
    last step below ``atol + rtol |z|`` and ``|F|`` below ``atol``, max-norm), and it
    also stops at the map's rounding floor (:func:`at_floor`).

    Returns ``(z, iterations, (J, P(z), info) at z)``; ``z`` is ``z0`` where an
    iterate left the gait (a failed step) or stopped being finite. ``callback(k,
    residual, status name)`` after each evaluation (progress). ``seen``, a list, gets
    each evaluated iterate's mode sequence (:func:`sequence`; ``None`` where Newton
    went back to its guess)."""
    eps = tol * 1e-2
    z = np.asarray(z0, float)
    lin = linearise(model, jnp.asarray(z), p, solver)
    previous, ref = np.inf, (np.inf, 0)
    for k in range(max_iter):
        J, z1, info = np.asarray(lin[0]), np.asarray(lin[1]), lin[2]
        if seen is not None:
            seen.append(sequence(info))
        residual = float(np.max(np.abs(z1 - z)))
        if callback is not None:
            callback(k, residual, name(info.status))
        if not usable(J, z1, z, int(info.status)):
            z = np.asarray(z0, float)
            if seen is not None:
                seen.append(None)  # back at the guess: no Newton step to judge
            return jnp.asarray(z), k, linearise(model, jnp.asarray(z), p, solver)
        if at_floor(residual, previous, tol):
            return jnp.asarray(z), k, lin
        stop, ref = stalled(residual, ref, k, stall)
        if stop:
            return jnp.asarray(z), k, lin
        previous = residual
        it = newton_step(z, J, z1, eps)
        if it is None:
            return jnp.asarray(z), k, lin
        z, small = it
        lin = linearise(model, jnp.asarray(z), p, solver)
        if small:
            if seen is not None:
                seen.append(sequence(lin[2]))
            return jnp.asarray(z), k + 1, lin
    return jnp.asarray(z), max_iter, lin


def find_gait(model: HybridModel, z0: Array, p, solver: Solver, tol: float = 1e-10,
              max_iter: int = 40, callback=None, stall: int | None = None) -> Gait:
    """Newton from ``z0`` (:func:`newton`). Never raises for a bad guess: read
    ``status``/``residual``."""
    solver = solver.replace(adjoint="forward")
    seen = []
    z, iters, (J, z1, info) = newton(model, z0, p, solver, tol, max_iter, callback, stall, seen)
    residual = jnp.where(info.status == OK, jnp.max(jnp.abs(z1 - z)), jnp.inf)
    # Newton linearises each iterate's own piece of the map: where its last step
    # crossed to another sequence of modes, it is not known to converge in one piece
    changed = len(seen) >= 2 and None not in seen[-2:] and seen[-1] != seen[-2] and int(info.status) == OK
    return Gait(z, residual, info.status, jnp.asarray(iters), J, info, changed)


def eigenvalues(J) -> np.ndarray:
    """Eigenvalues of the linearised step map, sorted by decreasing magnitude."""
    ev = np.linalg.eigvals(np.asarray(J))
    return ev[np.argsort(-np.abs(ev))]


def gait_status(g: Gait, tol: float) -> str:
    """``converged``, the step's failure name, ``not_converged``, or
    ``sequence_changed`` (Newton's last step crossed a change of the mode sequence,
    where ``dP/dz`` jumps: not linearised across silently)."""
    if int(g.status) != OK:
        return name(g.status)
    if g.sequence_changed:
        return "sequence_changed"
    if not np.isfinite(float(g.residual)) or float(g.residual) > tol:
        return "not_converged"
    return "converged"
