"""Newton on many (parameter point, guess) pairs at once.

Every *lane* is one Newton of :func:`jaxwalk.analysis.fixedpoint.newton` (the
same iteration, the same stopping rule, from the host), and all lanes share one
compiled program: ``vmap`` of :func:`~jaxwalk.analysis.fixedpoint.linearise`
over ``(z, p)``, ``batch`` lanes wide. The lanes that still iterate form a pool;
each call takes the next ``batch`` of them, padded with idle lanes whose state is
NaN (a non-finite state's step integrates nothing), so a lane that has converged
or failed stops costing work at once and nothing recompiles. Every iterate is
first *screened* by the step alone (``vmap`` of ``step``, ~1/5 of the Jacobian's
cost): an iterate whose step fails ends its lane there without a Jacobian. (Most
lanes of a search fail at their guess; and a vmapped batch runs as long as its
slowest lane, such as one that crawls to a domain's step limit.)

A lane ends (``OUTCOMES``, an ``int`` code per lane):

- ``converged``: the step from its last iterate is ``ok`` and ``|P(z) - z|_inf <= tol``;
- ``not_converged``: Newton stopped (its step criterion or ``max_iter``) elsewhere;
- ``singular``: ``dP/dz - I`` was singular at an iterate;
- ``diverged``: an iterate's step ended ``ok`` with a non-finite ``P(z)`` or ``dP/dz``;
- a failure name of :mod:`jaxwalk.status` (``fall``, ``scuff``, ...): the step
  from an iterate failed there, in domain ``failed_domain``.

Where :func:`~jaxwalk.analysis.fixedpoint.find_gait` goes back to its guess when
an iterate fails, a lane keeps the iterate and names the failure. A converged
lane equals ``find_gait`` from the same guess to the vmapped program's rounding
(a few ulps per step; ``tests/test_search.py``).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..status import NEWTON, OK, STEP
from .sensitivity import mode_durations
from ..simulate import step
from .fixedpoint import at_floor, newton_step, jacobian_program, usable

OUTCOMES, OUTCOME = NEWTON.names, NEWTON.code


@eqx.filter_jit
def _linearise_lanes(model, zs, ps, solver):
    """``vmap`` of ``linearise`` over ``zs (B, s)`` and the ``(B,)`` leaves of ``ps``:
    ``(J (B, s, s), P(z) (B, s), status (B,), failed_domain (B,), durations (B, k), the
    visits' modes and edges (B, T) each)``: time in each mode, and the mode sequence."""
    def one(z, p):
        J, z1, info = jacobian_program(model, z, p, solver)
        return J, z1, info.status, info.failed_domain, mode_durations(model, info), info.modes, info.edges

    return jax.vmap(one)(zs, ps)


@eqx.filter_jit
def _screen_lanes(model, zs, ps, solver):
    """``vmap`` of the step alone: ``(status (B,), failed_domain (B,))``."""
    def one(z, p):
        info = step(model, z, p, solver)[1]
        return info.status, info.failed_domain

    return jax.vmap(one)(zs, ps)


def stack(params: list):
    """One parameter pytree with ``(n,)`` leaves from ``n`` of them."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *params)


class Lanes(eqx.Module):
    """What each lane ended with (host arrays, ``n`` lanes)."""

    z: np.ndarray  # (n, s) last iterate
    z1: np.ndarray  # (n, s) P(z) there
    jacobian: np.ndarray  # (n, s, s) dP/dz there
    outcome: np.ndarray  # (n,) code into OUTCOMES
    residual: np.ndarray  # (n,) |P(z) - z|_inf, inf where the step failed
    iterations: np.ndarray  # (n,) Newton updates made
    failed_domain: np.ndarray  # (n,) cycle index of the failing domain, -1 if none
    durations: np.ndarray  # (n, k) of the step from z


def find_gaits(model, z0s, params, solver, tol: float = 1e-10, max_iter: int = 40,
               batch: int = 64, on_round=None) -> Lanes:
    """Newton from every row of ``z0s (n, s)`` at the parameters ``params`` (one
    pytree with ``(n,)`` leaves, e.g. :func:`stack`), ``batch`` lanes per call of
    the one compiled program. ``on_round(n_done)`` after every call."""
    solver = solver.replace(adjoint="forward")
    z0s = np.asarray(z0s, float)
    n, s = z0s.shape
    k = len(model.domain_names)
    eps = tol * 1e-2
    z = z0s.copy()
    z1, J = np.zeros((n, s)), np.zeros((n, s, s))
    outcome, iters = np.full(n, -1), np.zeros(n, int)
    failed, dur = np.full(n, -1), np.zeros((n, k))
    last = np.zeros(n, bool)  # the next evaluation is the lane's last
    previous = np.full(n, np.inf)  # each lane's last residual
    sequences = [None] * n  # each lane's last iterate's (modes, edges)
    idle_p = jax.tree.map(lambda x: x[:1], params)

    def call(fn, take):
        pad = batch - len(take)
        zs = np.concatenate([z[take], np.full((pad, s), np.nan)])
        ps = jax.tree.map(lambda a, b: jnp.concatenate([a[np.asarray(take, int)], jnp.repeat(b, pad, 0)]),
                          params, idle_p)
        return [np.asarray(a) for a in fn(model, jnp.asarray(zs), ps, solver)]

    screen, ready = list(range(n)), []  # iterates to step first; iterates that stepped ok
    while screen or ready:
        if len(ready) >= batch or not screen:
            take, ready = ready[:batch], ready[batch:]
            out = call(_linearise_lanes, take)
        else:
            take, screen = screen[:batch], screen[batch:]
            st, fd = call(_screen_lanes, take)
            for j, i in enumerate(take):
                if st[j] != OK:
                    outcome[i], failed[i] = NEWTON.of(STEP, st[j]), fd[j]
                else:
                    ready.append(i)
            if on_round is not None:
                on_round(int(np.sum(outcome >= 0)))
            continue
        back = []
        for j, i in enumerate(take):
            Jj, z1j, st, fd, du, vm, ve = (a[j] for a in out)
            J[i], z1[i], failed[i], dur[i] = Jj, z1j, fd, du
            sq = (tuple(vm), tuple(ve))
            crossed = st == OK and sequences[i] is not None and sq != sequences[i]
            sequences[i] = sq
            res = float(np.max(np.abs(z1j - z[i])))
            if st != OK:
                outcome[i] = NEWTON.of(STEP, st)
            elif not usable(Jj, z1j, z[i], int(st)):
                outcome[i] = OUTCOME["diverged"]
            elif last[i] or at_floor(res, previous[i], tol):
                # Newton's last step crossed a change of the mode sequence: not one piece
                outcome[i] = OUTCOME["sequence_changed" if crossed else "converged" if res <= tol else "not_converged"]
            else:
                previous[i] = res
                it = newton_step(z[i], Jj, z1j, eps)
                if it is None:
                    outcome[i] = OUTCOME["singular"]
                    continue
                z[i], small = it
                iters[i] += 1
                last[i] = small or iters[i] >= max_iter
                back.append(i)
        screen = back + screen  # lanes in flight first: each lane's iterates are its own
        if on_round is not None:
            on_round(int(np.sum(outcome >= 0)))
    ok = [OUTCOME[k] for k in ("converged", "not_converged", "singular", "sequence_changed")]
    stepped = np.isin(outcome, ok)  # the step from z ended ok
    residual = np.where(stepped, np.max(np.abs(z1 - z), axis=1), np.inf)
    return Lanes(z, z1, J, outcome, residual, iters, failed, dur)
