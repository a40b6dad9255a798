"""Control laws (paper section IV) and their composition per domain (section V).

A law is a callable ``law(t, dyn, entry, p) -> u`` of shape ``(m,)`` (torques at
the domain's relative joints), where ``dyn`` is the domain's
:class:`~jaxwalk.hybrid.constraints.Manipulator` at the current state. Gains are
read from the parameter pytree ``p`` by field name, so they can be differentiated
and changed without recompiling.

Laws here:

- :class:`ControlledSymmetries` (eq. 11), full actuation;
- :class:`PartialControlledSymmetries` (eq. 12), a chosen block of coordinates
  and inputs (the paper's "first k" is ``coordinates = inputs = range(k)``);
- :class:`SpringDamper` (eq. 13) on chosen joints (the ankles);
- :class:`ScuffingPrevention` (eq. 15) on one joint (the swing ankle);
- :class:`LambdaZeroing` (eq. 14), not a law but a *correction*: it is given the
  sum ``u`` of the other laws and adds one input so that a chosen multiplier
  component (of the domain's constraint, or of a virtual one) follows
  ``lambda_r = lambda_0 - a (t - t0) - b (s(q) - s(q0))``: the paper's ramp in
  time (``b = 0``), or, with ``a = 0``, a *time-independent* law whose reference
  is a function of the state through a phase ``s`` (the paper's future work).

:class:`Control` is a domain's composition: the sum of its laws plus an optional
correction; its ``enter(t0, dyn, p)`` gives the correction's ``lambda_0`` (which
:func:`~jaxwalk.hybrid.domain.mechanical` stores as ``entry.memory``).
"""

import abc
from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp

from . import linalg
from .hybrid.constraints import constraint_terms, multiplier
from .hybrid.domain import Entry
from .mechanics import Lagrangian


def _gain(p, name):
    return getattr(p, name)


class AbstractLaw(eqx.Module):
    """A control law (abstract): subclass it, give the gains' parameter names as
    static string fields, and define ``__call__``. The laws below are final."""

    @abc.abstractmethod
    def __call__(self, t, dyn, entry, p):
        """**Arguments:** ``t`` time; ``dyn`` the domain's manipulator at the current
        state; ``entry`` the domain's :class:`~jaxwalk.hybrid.domain.Entry`; ``p``
        the parameter pytree.

        **Returns:** the inputs ``u``, shape ``(m,)`` (the domain's ``B`` columns)."""


class ControlledSymmetries(AbstractLaw):
    """Eq. 11: ``u = B^-1 (N(q) - N(q + gamma 1))`` — the closed loop is the flow of
    the shaped Lagrangian ``T - V(q + gamma 1)`` (walking "down a slope" gamma).
    Needs ``B`` square and invertible (full actuation)."""

    lagrangian: Lagrangian
    gamma: str = eqx.field(static=True, default="gamma")

    def __call__(self, t, dyn, entry, p):
        gamma = _gain(p, self.gamma)
        dN = dyn.N - self.lagrangian.gravity(dyn.q + gamma, p)
        return linalg.solve(dyn.B, dN)


class PartialControlledSymmetries(AbstractLaw):
    """Eq. 12: shape only the coordinates ``coordinates`` with the inputs ``inputs``
    (the square block ``B[coordinates, inputs]``), the other inputs get nothing:

        u[inputs] = B_a^-1 (N_a(q) - N_a(q + gamma 1_a)),  N_a = N[coordinates],

    where ``1_a`` is 1 on ``coordinates`` and 0 elsewhere. The paper's form is
    ``coordinates = inputs = (0, ..., k-1)`` (top-left k x k block). With
    ``coordinates`` the actuated coordinates of a constrained domain whose other
    coordinates are held by the constraint (e.g. the stance foot angle in heel
    contact), it is controlled symmetries on that domain.
    """

    lagrangian: Lagrangian
    coordinates: tuple[int, ...] = eqx.field(static=True)
    inputs: tuple[int, ...] = eqx.field(static=True)
    gamma: str = eqx.field(static=True, default="gamma")

    def __call__(self, t, dyn, entry, p):
        c, i = jnp.array(self.coordinates), jnp.array(self.inputs)
        gamma = _gain(p, self.gamma)
        shift = jnp.zeros_like(dyn.q).at[c].set(gamma)
        dN = (dyn.N - self.lagrangian.gravity(dyn.q + shift, p))[c]
        Ba = dyn.B[c][:, i]
        return jnp.zeros(dyn.B.shape[1]).at[i].set(linalg.solve(Ba, dN))


class SpringDamper(AbstractLaw):
    """Eq. 13 on the joints ``joints_at`` (indices into the domain's inputs):
    ``u_j = -k (Theta_j - Theta_0j) - c Thetadot_j``. ``joints(q, p) -> (m,)`` must
    be the domain's relative joint angles (the same function that defines ``B``),
    so ``Thetadot = B^T qd``. The rest angle ``Theta_0j`` is ``p.<theta0>``, plus
    ``p.<offsets[i]>`` for the ``i``-th joint where ``offsets`` names one (``()``:
    the paper's, one rest angle for every joint)."""

    joints: Callable
    joints_at: tuple[int, ...] = eqx.field(static=True)
    k: str = eqx.field(static=True, default="k")
    c: str = eqx.field(static=True, default="c")
    theta0: str = eqx.field(static=True, default="theta0")
    offsets: tuple[str | None, ...] = eqx.field(static=True, default=())

    def rest(self, p):
        """The rest angles ``Theta_0``, ``(len(joints_at),)``."""
        names = self.offsets + (None,) * (len(self.joints_at) - len(self.offsets))
        base = _gain(p, self.theta0)
        return jnp.stack([base if n is None else base + _gain(p, n) for n in names])

    def __call__(self, t, dyn, entry, p):
        j = jnp.array(self.joints_at)
        theta = self.joints(dyn.q, p)[j]
        thetad = (dyn.B.T @ dyn.qd)[j]
        torque = -_gain(p, self.k) * (theta - self.rest(p)) - _gain(p, self.c) * thetad
        return jnp.zeros(dyn.B.shape[1]).at[j].set(torque)


class ScuffingPrevention(AbstractLaw):
    """Eq. 15: a torque ``sign * alpha exp(-rho h(q))`` at input ``joint``, where
    ``height(q, p)`` is the swing toe height and ``sign`` is chosen by the model so
    that the torque lifts the toe (dorsiflexion)."""

    height: Callable
    joint: int = eqx.field(static=True)
    sign: float = eqx.field(static=True, default=1.0)
    alpha: str = eqx.field(static=True, default="alpha")
    rho: str = eqx.field(static=True, default="rho")

    def __call__(self, t, dyn, entry, p):
        h = self.height(dyn.q, p)
        size = _gain(p, self.alpha) * jnp.exp(-_gain(p, self.rho) * h)
        return jnp.zeros(dyn.B.shape[1]).at[self.joint].set(self.sign * size)


class LambdaZeroing(eqx.Module):
    """Eq. 14 as a correction: given the other laws' input ``u``, add ``v`` at input
    ``joint`` so that the multiplier component ``component`` follows

        lambda_r = lambda_0 - a (t - t0) - b (s(q) - s(q0)),
        a = p.<rate>,  b = p.<phase_rate> (0 without a ``phase``).

    ``b = 0`` is the paper's law: the multiplier is a ramp in the time since the
    domain's entry ``t0``. ``a = 0`` is its time-independent version: the reference
    is a function of the state, through a *phase* ``s(q, p)`` that grows
    monotonically through the domain (the biped's: the hip's forward position), so
    a multiplier guard (``lambda = 0``) fires when the robot has moved ``lambda_0 /
    b`` along its phase, however long that took. A slow, perturbed step keeps its
    contact until it has got as far as a fast one; under the ramp it lets go on the
    clock. The flow is then autonomous given the entry state (no clock in it),
    which is what a phase-based (hybrid zero dynamics style) controller is.

    The multiplier is affine in the input, ``lambda(u + v e_j) = lambda(u) + s v``
    with ``s = d lambda / d u_j``, so ``v = (lambda_r - lambda(u)) / s`` and the
    *total* multiplier follows ``lambda_r`` exactly.

    ``constraint``: ``None`` uses the domain's own constraint (``dyn.A``,
    ``dyn.a``); a function ``(q, p) -> (c,)`` makes it *virtual*: the multiplier
    that would hold that constraint (the domain does not enforce it).
    ``lambda_0``: at entry, the multiplier with this correction at zero and every
    other law on; with ``from_zero=True`` it is 0 (the multiplier is carried on
    from a zero reached in the previous domain). ``switch`` names a parameter
    multiplying the correction (1 on, 0 off; ``None``: always on).
    """

    joint: int = eqx.field(static=True)
    component: int = eqx.field(static=True)
    rate: str = eqx.field(static=True)
    constraint: Callable | None = None
    from_zero: bool = eqx.field(static=True, default=False)
    switch: str | None = eqx.field(static=True, default="lambda_zeroing")
    phase: Callable | None = None
    phase_rate: str | None = eqx.field(static=True, default=None)

    def terms(self, dyn, p):
        """``(A, Adot qd)`` of the constraint whose multiplier is controlled."""
        if self.constraint is None:
            return dyn.A, dyn.a
        return constraint_terms(self.constraint, dyn.q, dyn.qd, p)

    def multiplier(self, dyn, u, p):
        """The controlled multiplier component under total input ``u``."""
        A, a = self.terms(dyn, p)
        return multiplier(dyn.M, dyn.h - dyn.B @ u, A, a)[self.component]

    def reference(self, t, dyn, entry, p):
        """``lambda_r`` at time ``t`` and configuration ``dyn.q``."""
        ref = entry.memory - _gain(p, self.rate) * (t - entry.t0)
        if self.phase is None:
            return ref
        s0 = self.phase(entry.x0[: dyn.q.shape[0]], p)
        return ref - _gain(p, self.phase_rate) * (self.phase(dyn.q, p) - s0)

    def enter(self, t0, dyn, p, u):
        if self.from_zero:
            return jnp.zeros(())
        return self.multiplier(dyn, u, p)

    def __call__(self, t, dyn, entry, p, u):
        A, a = self.terms(dyn, p)
        lam = multiplier(dyn.M, dyn.h - dyn.B @ u, A, a)[self.component]
        e = jnp.zeros(dyn.B.shape[1]).at[self.joint].set(1.0)
        # d lambda / d u_j: the multiplier of the force -B e_j with no Adot qd term.
        s = multiplier(dyn.M, -dyn.B @ e, A, jnp.zeros_like(a))[self.component]
        v = (self.reference(t, dyn, entry, p) - lam) / s
        if self.switch is not None:
            v = _gain(p, self.switch) * v
        return v * e


class Control(eqx.Module):
    """A domain's control: the sum of its laws, plus an optional correction
    (:class:`LambdaZeroing`) that sees that sum as a known input."""

    laws: tuple[AbstractLaw, ...]
    correction: LambdaZeroing | None = None

    def __check_init__(self):
        for law in self.laws:
            if not isinstance(law, AbstractLaw):
                raise TypeError(f"Control: {type(law).__name__} is not a control law (subclass jaxwalk.control.AbstractLaw)")

    def base(self, t, dyn, entry, p):
        """The sum of the laws (without the correction)."""
        u = jnp.zeros(dyn.B.shape[1])
        for law in self.laws:
            u = u + law(t, dyn, entry, p)
        return u

    def __call__(self, t, dyn, entry, p):
        u = self.base(t, dyn, entry, p)
        if self.correction is not None:
            u = u + self.correction(t, dyn, entry, p, u)
        return u

    def enter(self, t0, dyn, p):
        """Entry memory: the correction's ``lambda_0`` (``None`` without one)."""
        if self.correction is None:
            return None
        entry = Entry(t0, jnp.concatenate([dyn.q, dyn.qd]), None)
        return self.correction.enter(t0, dyn, p, self.base(t0, dyn, entry, p))
