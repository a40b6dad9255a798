"""A visit's event conditions, its *step checks*: the guard (the least armed edge
of the mode, root-found to its exact time) and the failures (one boolean: any armed
failure at or below zero), armed and scaled (:func:`arm`).

diffrax reads both at the start and after every solver step, where only their signs
count: there they carry no derivative, and they are evaluated once per state for
both conditions (:class:`OncePerState`, the Runge--Kutta methods), or read from the
solver's own last evaluation, carried in the state (:class:`CarriedChecks`, Adams).
The guard's root find reads the model again, with its derivative (the event time's):
:func:`root_derivative_only`.
"""

from typing import ClassVar

import diffrax as dfx
import jax
import jax.numpy as jnp

from .multistep import Adams, AdamsInterpolation


def arm(g, f, t, args):
    """A mode's edges ``(E,)`` and failures ``(F,)``, armed and scaled: each divided by
    its scale, ``max(1, |its value at entry|)``, an edge less and a failure plus a
    ramp of height 1 that decays to 0 over ``arm_time`` after the entry (``args`` as
    :func:`jaxwalk.simulate.flow` passes them). So an edge that starts on zero after a transition
    (heel strike's, a contact just released) cannot fire at entry, and a failure
    that starts at zero and goes negative fires at once."""
    scales, t0, arm_time = args[4:]
    ramp = jnp.maximum(0.0, 1.0 - (t - t0) / arm_time)
    e = g.shape[0]
    return g / scales[:e] - ramp, f / scales[e:] + ramp


def read(modes, d, t, x, memory, p, derivative: bool):
    """Mode ``d``'s ``(edges, failures)`` at ``(t, x)``. Without ``derivative`` (the
    checks at the start and after each step, and the statuses at the end): of
    stop-gradient inputs, and each made to depend on the other by a select between
    two equal values (which XLA folds away). JAX prunes a jitted function to the
    outputs each call site uses, one copy per pattern: read together, those
    evaluations are one copy of the closed loop, not three (the biped's ``step``
    12,996 -> 11,171 lines)."""
    if derivative:
        return modes.conditions(d, t, x, memory, p)
    g, f = modes.conditions(d, *jax.lax.stop_gradient((t, x, memory, p)))
    return jnp.where(jnp.isfinite(jnp.sum(f)), g, g), jnp.where(jnp.isfinite(jnp.sum(g)), f, f)


def armed(t, y, args, derivative: bool):
    modes, d, memory, p = args[:4]
    return arm(*read(modes, d, t, y, memory, p, derivative), t, args)


def _in_seconds(g, args):
    """The guard's value from the armed edges ``g``: the least, times ``arm_time``
    (see :func:`guard`)."""
    return args[-1] * jnp.min(g)


def checks_of(g, f, t, args):
    """The step checks ``(2,)`` from a mode's edges ``g`` and failures ``f`` at ``t``:
    the guard's value (as :func:`guard`'s root find) and 1 where a failure is at or
    below zero (else 0). Without derivative: only their signs are read."""
    g, f = arm(g, f, t, args)
    failed = jnp.min(f) <= 0.0 if f.shape[0] else jnp.asarray(False)
    return jax.lax.stop_gradient(jnp.stack([_in_seconds(g, args), jnp.where(failed, 1.0, 0.0)]))


class OncePerState:
    """The step checks of a state (:func:`checks_of`) evaluated once for both of
    diffrax's calls. diffrax calls each event condition on its own, at the
    start and after every solver step, with the same ``(t, y, args)`` objects; both
    read one closed loop of the model, and XLA merges the two copies when the mode
    is a constant but not when it is traced, as in the flow (the biped at N = 1000:
    3.41 against 1.70 us per lane, experiments/benchmarks/evaluation_cost.py). So
    the first call of a pair evaluates both and keeps them for the second, which is
    matched by the identity of its arguments (the same tracers: so only within the
    trace that made them) and releases them."""

    def __init__(self):
        self._kept = None

    def __call__(self, t, y, args):
        kept, self._kept = self._kept, None
        if kept is not None and kept[0] is t and kept[1] is y and kept[2] is args:
            return kept[3]
        modes, d, memory, p = args[:4]
        value = checks_of(*read(modes, d, t, y, memory, p, derivative=False), t, args)
        self._kept = (t, y, args, value)
        return value


CHECKS = OncePerState()


def guard(t, y, args, root: bool = True, **kwargs):
    """The guard's event condition, the least armed edge, in seconds of ramp (times
    ``arm_time``: in the arming window the ramp's slope is ``1 / arm_time``, and
    unscaled the value would move by ``ulp(t) / arm_time`` between adjacent floats of
    t; a positive constant changes neither the event time nor its derivative); with
    a derivative in the root find only (``root``), elsewhere one of the step checks
    (:class:`OncePerState`)."""
    if not root:
        return CHECKS(t, y, args)[0]
    return _in_seconds(armed(t, y, args, derivative=True)[0], args)


def root_derivative_only(cond):
    """A guard's event condition ``cond(t, y, args, root)`` as diffrax calls it:
    positionally, ``(t, y, args)``, at the start and after each step, where only its
    sign is read (``root=False``: the condition holds no derivative there, so a
    ``jacfwd`` of the step carries no tangent of those checks), and by keyword in
    its root find, whose implicit derivative is the event time's (``root=True``).
    Were diffrax to call its root find positionally too, the event time would lose
    its derivative: tests/test_stepmap.py pins the convention."""

    def wrapped(*pos, **kwargs):
        if pos:
            return cond(*pos[:3], root=False)
        return cond(kwargs["t"], kwargs["y"], kwargs["args"], root=True)

    return wrapped


def failed(t, y, args, **kwargs):
    """Whether any of a mode's armed, scaled failures is at or below zero: one
    boolean condition for all of them (which one, the caller finds at the end); the
    other of the step checks (:class:`OncePerState`). Apart from the guard, whose
    arming starts it at or below zero: inside the minimum that would hide a failure
    crossing in the first step."""
    return CHECKS(t, y, args)[1] > 0.0


class CarriedChecks(dfx.AbstractAdaptiveSolver):
    """An :class:`~jaxwalk.multistep.Adams` solve of ``y = (x, c)`` whose vector field
    (:func:`term_and_checks`) returns ``(dx/dt, checks)``: ``x`` is integrated, and
    ``c`` set to the checks of the step's last evaluation (at its end point, the
    corrected value), so that the event conditions read them from ``y``
    (:func:`guard_carried`, :func:`failed_carried`) instead of evaluating the model
    again after every step. ``c`` takes no part in the error (nor, by the norm, in
    the step control)."""

    solver: Adams
    term_structure: ClassVar = dfx.AbstractTerm
    interpolation_cls: ClassVar = AdamsInterpolation

    def order(self, terms):
        return self.solver.order(terms)

    def init(self, terms, t0, t1, y0, args):
        return self.solver.init(terms, t0, t1, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        y1, error, dense, state, result = self.solver.step(terms, t0, t1, y0, args, solver_state, made_jump)
        c1 = self.solver.last_evaluation(state)[1]
        # c's interpolation is never read: zero, so that the predictor's checks are dead code
        ks = dense["ks"]
        dense = dict(dense, ks=(ks[0], jnp.zeros_like(ks[1])))
        return (y1[0], c1), (error[0], jnp.zeros_like(c1)), dense, state, result

    def func(self, terms, t0, y0, args):
        return self.solver.func(terms, t0, y0, args)


def carries(solver) -> bool:
    """Whether a flow's checks come from the solver's last evaluation
    (:class:`CarriedChecks`: Adams's) or are evaluated after each step
    (:class:`OncePerState`: the Runge--Kutta methods')."""
    return solver.method == "adams"


def term_and_checks(t, y, args):
    """The vector field of a carried state ``(x, c)``: ``(dx/dt, the checks at x)``,
    from one closed loop of the model."""
    modes, d, memory, p = args[:4]
    dx, (g, f) = modes.field_and_conditions(d, t, y[0], memory, p)
    return dx, checks_of(g, f, t, args)


def guard_carried(t, y, args, root: bool = True, **kwargs):
    """:func:`guard` of a carried state ``(x, c)`` (:class:`CarriedChecks`): ``c``'s
    outside the root find."""
    if not root:
        return y[1][0]
    return guard(t, y[0], args)


def failed_carried(t, y, args, **kwargs):
    """:func:`failed` of a carried state ``(x, c)``: ``c``'s."""
    return y[1][1] > 0.0
