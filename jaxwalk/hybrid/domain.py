"""A domain of a hybrid system (paper Definition 1): its vector field, its guard,
the reset along its outgoing edge and the failures that end it early.

Every function takes ``(t, x, entry, p)``: time, state ``x = (q, qd)`` of shape
``(2n,)``, the domain's :class:`Entry` (entry time ``t0``, entry state ``x0`` and
whatever the domain remembers from its entry, e.g. ``lambda_0``), and the
parameter pytree ``p``. Guards and failures are real-valued (so event times are
differentiable): positive inside the domain, crossing zero downwards on exit.
"""

from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, PyTree

from .constraints import Mechanics


class Entry(eqx.Module):
    t0: Array
    x0: Array
    memory: PyTree = None


def _no_memory(t0, x0, p):
    return None


def _no_outputs(t, x, entry, p):
    return {}


class Domain(eqx.Module):
    """A domain given by its functions (final). :func:`mechanical` builds the
    Lagrangian ones."""

    name: str
    coordinates: tuple[str, ...]
    vector_field: Callable  # (t, x, entry, p) -> (2n,)
    guard: Callable  # (t, x, entry, p) -> scalar
    reset: Callable  # (x, p) -> state of the next domain
    failures: tuple[tuple[str, Callable], ...] = ()  # (status name, fn > 0 while fine)
    enter: Callable = _no_memory  # (t0, x0, p) -> memory
    outputs: Callable = _no_outputs  # (t, x, entry, p) -> dict of diagnostics
    max_duration: float = 10.0

    def entry(self, t0: Array, x0: Array, p) -> Entry:
        return Entry(t0, x0, self.enter(t0, x0, p))


def split(x: Array) -> tuple[Array, Array]:
    n = x.shape[0] // 2
    return x[:n], x[n:]


_SOLVES: dict = {}  # (id(mechanics), id(control)) -> (mechanics, control, solve)


def closed_loop(mechanics: Mechanics, control=None) -> Callable:
    """``(t, x, entry, p) -> (dyn, u, qdd, lambda)``: a Lagrangian domain's
    equations of motion under its control (``None``: passive). The one place the
    closed loop is solved; guards that are multipliers call it too.

    One jitted function per ``(mechanics, control)`` pair, whoever asks: the vector
    field, the guard, the failures and the outputs of a domain call the same one,
    so each transformation of a step traces it once, not at every call site (an
    RK stage, an event condition, its root find ...). XLA inlines it (the zoo's
    steps and Jacobians, and the biped's unrolled step, came out bitwise the same).
    An eager call with ``p`` or ``entry`` holding Python floats compiles once per
    value (they are static to ``eqx.filter_jit``); jaxwalk's are arrays."""
    key = (id(mechanics), id(control))
    if key not in _SOLVES:  # the pair is kept with it, so that its ids stay its own

        @eqx.filter_jit
        def jitted(t, x, entry, p):
            q, qd = split(x)
            dyn = mechanics.at(q, qd, p)
            u = jnp.zeros(dyn.B.shape[1]) if control is None else control(t, dyn, entry, p)
            qdd, lam = dyn.accelerations(u)
            return dyn, u, qdd, lam

        # t as an array: a Python float would be static, one compile per time
        _SOLVES[key] = (mechanics, control, lambda t, x, entry, p: jitted(jnp.asarray(t, float), x, entry, p))
    return _SOLVES[key][2]


def mechanical(
    name: str,
    coordinates: tuple[str, ...],
    mechanics: Mechanics,
    guard: Callable,
    reset: Callable,
    control=None,
    failures: tuple = (),
    max_duration: float = 10.0,
    diagnostics: Callable | None = None,
) -> Domain:
    """A domain whose flow is a Lagrangian system under a control law.

    ``guard`` and failures take ``(t, x, entry, p)``; ``control`` is ``None``
    (passive) or a :class:`jaxwalk.control.Control` (its laws' sum plus an optional
    correction, whose ``enter(t0, dyn, p)`` is the domain's entry memory).
    ``diagnostics``, if given, is ``(t, x, entry, p, dyn, u, qdd, lam) -> dict``;
    its entries are added to the domain's outputs (e.g. ground reactions).
    """

    solve = closed_loop(mechanics, control)

    def vector_field(t, x, entry, p):
        qdd = solve(t, x, entry, p)[2]
        return jnp.concatenate([x[x.shape[0] // 2 :], qdd])

    def outputs(t, x, entry, p):
        dyn, u, qdd, lam = solve(t, x, entry, p)
        q, qd = split(x)
        out = {
            "u": u,
            "lambda": lam,
            "energy": mechanics.lagrangian.energy(q, qd, p),
            "power": u @ (dyn.B.T @ qd),
            "joint_power": u * (dyn.B.T @ qd),  # per input: torque x joint rate
        }
        if diagnostics is not None:
            out.update(diagnostics(t, x, entry, p, dyn, u, qdd, lam))
        return out

    enter = _no_memory
    if control is not None and control.correction is not None:

        def enter(t0, x0, p):
            q, qd = split(x0)
            return control.enter(t0, mechanics.at(q, qd, p), p)

    return Domain(
        name, coordinates, vector_field, guard, reset, tuple(failures), enter, outputs, max_duration
    )
