"""Control laws (paper section IV) and their composition per mode (section V).

A *law* is a callable ``law(t, dyn, entry, p) -> u`` of shape ``(m,)`` (torques at
the mode's relative joints), where ``dyn`` holds the mode's equations of motion at
the current state (a :class:`~jaxwalk.hybrid.constraints.Manipulator`, or on a
chain table its :class:`~jaxwalk.hybrid.chain.ChainState`). A *correction* sees the
closed loop so far and adjusts it: ``correction(t, dyn, memory, p, u, f) -> (u,
f)`` with ``f = M^-1 (h - B u)``. Gains are read from the parameter pytree ``p`` by
field name, so they can be differentiated and changed without recompiling.

On a chain table every mode runs the same laws, each configured per mode by its
array fields (``on`` masks, gain matrices: a mode without the law has them zero,
and the law gives exactly zero there); the table stacks them over the modes and
builds the law of the mode it runs from their rows (:mod:`jaxwalk.hybrid.chain`).
So a new law is one class, and it is what the step map runs.

Laws here:

- :class:`ControlledSymmetries` (eq. 11), full actuation, ``B`` solved at run time
  (the zoo's);
- :class:`PartialControlledSymmetries` (eqs. 11, 12) with ``B``'s inverse block as a
  constant gain (every chart's ``B`` is constant): a block of coordinates and
  inputs, all of them for eq. 11;
- :class:`SpringDamper` (eq. 13) at chosen joints (the ankles);
- :class:`ScuffingPrevention` (eq. 15) at one joint (the swing ankle);
- corrections: :class:`LambdaZeroing` (eq. 14: one input drives a multiplier along a
  ramp in time or in a phase) and :class:`SaturatedAnkle` (the stance-ankle torque
  clipped to what the sole can hold).

:class:`Control` is a domain's composition in a model given by its domains (the
zoo's): the sum of its laws.
"""

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from . import linalg
from .mechanics import Lagrangian


def _gain(p, name):
    return getattr(p, name)


class AbstractLaw(eqx.Module):
    """A control law (abstract): subclass it, give the gains' parameter names as
    static string fields, and define ``__call__``. The laws below are final."""

    @abc.abstractmethod
    def __call__(self, t, dyn, entry, p):
        """**Arguments:** ``t`` time; ``dyn`` the mode's equations of motion at the
        current state; ``entry`` the domain's :class:`~jaxwalk.hybrid.domain.Entry`
        (on a chain table: the mode's entry memory); ``p`` the parameter pytree.

        **Returns:** the inputs ``u``, shape ``(m,)`` (the mode's ``B`` columns)."""


class AbstractCorrection(eqx.Module):
    """A correction of the closed loop (abstract): given the other laws' input ``u``
    and ``f = M^-1 (h - B u)``, it returns both adjusted. ``memory`` is the mode's
    entry memory ``(t0, ...)``: a correction keeps ``size`` entries of it from
    ``memory[at]`` on, which :meth:`enter` gives at the mode's entry."""

    size: eqx.AbstractClassVar[int]

    @abc.abstractmethod
    def __call__(self, t, dyn, memory, at: int, p, u, f):
        """**Returns:** ``(u (m,), f (n,))``."""

    def enter(self, dyn, u, f, p) -> tuple:
        """This correction's entries of the entry memory: ``size`` scalars."""
        return (jnp.zeros(()),) * self.size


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
    """Eqs. 11, 12 with a constant ``B``: ``u = G (N(q) - N(q + gamma s))``, where
    ``s`` ``(n,)`` is 1 on the shaped coordinates and ``G`` ``(m, n)`` places
    ``B[coordinates, inputs]^-1`` (the square block) at those inputs and
    coordinates; the other inputs get nothing. All coordinates and inputs: eq. 11;
    the paper's eq. 12 is the first ``k`` of each. With ``coordinates`` the actuated
    coordinates of a constrained mode whose other coordinates are held by the
    constraint (the stance foot in heel contact), it is controlled symmetries on
    that mode. :meth:`of` builds one from ``B``; ``dyn.gravity(q')`` is ``N`` at
    another configuration."""

    gain: Array  # (m, n)
    shift: Array  # (n,)
    gamma: str = eqx.field(static=True, default="gamma")

    @classmethod
    def of(cls, B, coordinates, inputs, gamma: str = "gamma"):
        """The law of ``B`` ``(n, m)`` (a NumPy array) on ``coordinates`` with ``inputs``."""
        import numpy as np

        B = np.asarray(B)
        gain, shift = np.zeros((B.shape[1], B.shape[0])), np.zeros(B.shape[0])
        c, i = list(coordinates), list(inputs)
        if c:
            gain[np.ix_(i, c)] = np.linalg.inv(B[np.ix_(c, i)])
            shift[c] = 1.0
        return cls(gain, shift, gamma)

    def __call__(self, t, dyn, entry, p):
        N_shifted = dyn.gravity(dyn.q + _gain(p, self.gamma) * self.shift)
        return self.gain @ (dyn.N - N_shifted)


class SpringDamper(AbstractLaw):
    """Eq. 13 at the inputs ``joints``: ``u_j = -k (Theta_j - Theta_0j) - c
    Thetadot_j`` on the mode's relative joint angles ``Theta = dyn.joints`` (the
    angles ``B = (dTheta/dq)^T`` is made of, so ``Thetadot = B^T qd``), 0 at the
    other inputs (``inputs`` in all), and 0 everywhere in a mode whose ``on`` is
    false. The rest angle ``Theta_0j`` is ``p.<theta0>``,
    plus ``p.<offsets[j]>`` where ``offsets`` names one (``()``: the paper's, one
    rest angle for every joint)."""

    joints: tuple[int, ...] = eqx.field(static=True)
    inputs: int = eqx.field(static=True)
    offsets: tuple[str | None, ...] = eqx.field(static=True, default=())
    on: Array | None = None  # () bool: where some modes of a table have none (None: on)
    k: str = eqx.field(static=True, default="k")
    c: str = eqx.field(static=True, default="c")
    theta0: str = eqx.field(static=True, default="theta0")

    def rest(self, p):
        """The rest angles ``Theta_0``, ``(inputs,)``."""
        names = self.offsets + (None,) * (self.inputs - len(self.offsets))
        return _gain(p, self.theta0) + jnp.stack([0.0 if n is None else _gain(p, n) for n in names])

    def __call__(self, t, dyn, entry, p):
        torque = -_gain(p, self.k) * (dyn.joints - self.rest(p)) - _gain(p, self.c) * (dyn.B.T @ dyn.qd)
        if self.on is not None:
            torque = jnp.where(self.on, torque, 0.0)
        return jnp.stack([torque[j] if j in self.joints else jnp.zeros(()) for j in range(self.inputs)])


class ScuffingPrevention(AbstractLaw):
    """Eq. 15: a torque ``sign * alpha exp(-rho h)`` at input ``joint`` where ``on``,
    ``h`` the height of the point ``point`` (the swing toe); ``sign`` is chosen by the
    model so that the torque lifts the toe (dorsiflexion)."""

    on: Array  # () bool
    point: str = eqx.field(static=True, default="ns_toe")
    joint: int = eqx.field(static=True, default=3)
    inputs: int = eqx.field(static=True, default=4)
    sign: float = eqx.field(static=True, default=1.0)
    alpha: str = eqx.field(static=True, default="alpha")
    rho: str = eqx.field(static=True, default="rho")

    def __call__(self, t, dyn, entry, p):
        h = jnp.where(self.on, dyn.points[self.point][1], 0.0)
        size = jnp.where(self.on, self.sign * _gain(p, self.alpha) * jnp.exp(-_gain(p, self.rho) * h), 0.0)
        return jnp.stack([size if j == self.joint else jnp.zeros(()) for j in range(self.inputs)])


def multipliers(dyn, fs: tuple, rows) -> Array:
    """Multipliers of the contact rows ``rows`` ``(R,)`` alone (the others read 0) for
    the generalised forces ``M fs``, ``fs = (M^-1 f (n, k), use_a (k,))``, with the
    ``Adot qd`` term in column ``j`` times ``use_a[j]``: eq. 6 on a chain table's
    masked rows, ``(R, k)`` (:func:`~jaxwalk.hybrid.constraints.multiplier`)."""
    f, use_a = fs
    if rows.shape[0] == 0:
        return jnp.zeros((0, f.shape[1]))
    w = jnp.where(rows, 1.0, 0.0)
    G = w[:, None] * (dyn.A @ dyn.MinvAT) * w[None, :] + jnp.diag(1.0 - w)
    rhs = w[:, None] * (dyn.A @ f - dyn.a[:, None] * use_a[None, :])
    return linalg.spd_solve(G, rhs)


class LambdaZeroing(AbstractCorrection):
    """Eq. 14 as a correction: given the other laws' input ``u``, add ``v`` at the
    input ``joint`` (one-hot ``(m,)``) so that the multiplier ``component`` (one-hot
    over the table's rows, ``(R,)``) of the rows ``rows`` (those the mode holds, or
    a *virtual* set: the multiplier that would hold them) follows

        lambda_r = lambda_0 - a (t - t0) - b (s - s0),

    ``a``, ``b`` the parameters the one-hot ``rate`` picks from the table's
    ``rates`` and ``phase_rates`` (``None``: 0), ``s`` the forward position of the
    point ``phase`` (the hip), ``t0``, ``lambda_0``, ``s0`` their values at the
    mode's entry (``lambda_0 = 0`` with ``from_zero``: carried on from a zero reached
    before). ``b = 0`` is the paper's ramp in time; ``a = 0`` with ``b != 0`` its
    time-independent version (the multiplier guards fire when the robot has moved
    ``lambda_0 / b`` along its phase, however long that took). The multiplier is
    affine in the input, ``lambda(u + v e_j) = lambda(u) + s v``, so ``v = (lambda_r -
    lambda(u)) / s`` and the *total* multiplier follows ``lambda_r`` exactly. ``switch``
    names a parameter multiplying the correction (1 on, 0 off)."""

    on: Array  # () bool
    joint: Array  # (m,) one-hot
    component: Array  # (R,) one-hot
    rows: Array  # (R,) bool
    rate: Array  # (len(rates),) one-hot
    from_zero: Array  # () bool
    rates: tuple[str | None, ...] = eqx.field(static=True, default=())
    phase_rates: tuple[str | None, ...] = eqx.field(static=True, default=())
    phase: str = eqx.field(static=True, default="hip")
    switch: str = eqx.field(static=True, default="lambda_zeroing")
    size = 2  # lambda_0, s0

    def _multiplier(self, dyn, f):
        return self.component @ multipliers(dyn, (f[:, None], jnp.ones(1)), self.rows)[:, 0]

    def enter(self, dyn, u, f, p):
        lam0 = jnp.where(self.on & ~self.from_zero, self._multiplier(dyn, f), 0.0)
        return lam0, dyn.points[self.phase][0]

    def __call__(self, t, dyn, memory, at, p, u, f):
        e = self.joint
        lz = multipliers(dyn, (jnp.stack([f, -dyn.MinvB @ e], 1), jnp.array([1.0, 0.0])), self.rows)
        lam_u, s = self.component @ lz
        rate, b = (jnp.stack([jnp.zeros(()) if n is None else _gain(p, n) for n in names]) @ self.rate
                   for names in (self.rates, self.phase_rates))
        ref = memory[at] - rate * (t - memory[0]) - b * (dyn.points[self.phase][0] - memory[at + 1])
        v = (ref - lam_u) / jnp.where(self.on, s, 1.0)
        v = jnp.where(self.on, _gain(p, self.switch) * v, 0.0)
        return u + v * e, f - v * (dyn.MinvB @ e)


class SaturatedAnkle(AbstractCorrection):
    """The stance-ankle torque clipped to what the sole can hold: input ``joint`` is
    changed by the least amount that keeps the centre of pressure of the stance
    foot's reaction between its heel and toe, ``p.<margin>`` inside each, at the
    normal force that results (where ``on``: a mode whose stance foot is flat).

    The reaction's normal force ``F_y`` and moment ``M`` (about the origin, the
    ground's on the stance foot: all of it less the held rows ``off`` ``(R,)``, those
    on the other foot) are affine in the input, as the multipliers are, so the two
    bounds ``M - (x_heel + m) F_y >= 0`` and ``(x_toe - m) F_y - M >= 0`` are affine in
    the change and the least change that meets both is exact; where none does (the
    foot cannot hold the body at all) the centre of pressure is put midway between
    the two bounds. ``reaction(dyn, qdd, lam, p, off)`` is the table's
    (:func:`jaxwalk.hybrid.chain.reaction`)."""

    on: Array  # () bool
    off: Array  # (R,) bool
    reaction: object = eqx.field(static=True)
    joint: int = eqx.field(static=True, default=0)
    heel: str = eqx.field(static=True, default="s_heel")
    toe: str = eqx.field(static=True, default="s_toe")
    margin: str = eqx.field(static=True, default="sole_margin")
    size = 0

    def __call__(self, t, dyn, memory, at, p, u, f):
        e = jnp.zeros(u.shape[0]).at[self.joint].set(1.0)
        df = -(dyn.MinvB @ e)
        held = dyn.row["held"]
        lam = multipliers(dyn, (jnp.stack([f, df], 1), jnp.array([1.0, 0.0])), held)
        qdd = -jnp.stack([f, df], 1) + dyn.MinvAT @ lam
        F, M = self.reaction(dyn, qdd[:, 0], lam[:, 0], p, self.off)
        F1, M1 = self.reaction(dyn, qdd[:, 0] + qdd[:, 1], lam[:, 0] + lam[:, 1], p, self.off)
        dF, dM = F1 - F, M1 - M  # the change per unit of torque (affine: exact)
        m = _gain(p, self.margin)
        xh, xt = dyn.points[self.heel][0] + m, dyn.points[self.toe][0] - m
        g = jnp.stack([M - xh * F[1], xt * F[1] - M])
        s = jnp.stack([dM - xh * dF[1], xt * dF[1] - dM])
        bound = -g / jnp.where(s == 0.0, 1.0, s)
        lo = jnp.max(jnp.where(s > 0.0, bound, -jnp.inf))
        hi = jnp.min(jnp.where(s < 0.0, bound, jnp.inf))
        mid = (g[1] - g[0]) / jnp.where(s[0] == s[1], 1.0, s[0] - s[1])
        v = jnp.where(lo <= hi, jnp.clip(0.0, lo, hi), mid)
        v = jnp.where(self.on & jnp.isfinite(v), v, 0.0)
        return u + v * e, f + v * df


class Push(eqx.Module):
    """An external force on the robot at one of its point masses (not a control law:
    it pushes from outside, so the ground's reaction is what remains of the momentum
    balance without it): ``F = p.<size> (t - p.<start>)^+ direction`` at mass
    ``mass`` (``t`` the time since the step began), where ``on``. A chain table adds
    ``J_mass^T F`` to the generalised forces (:mod:`jaxwalk.hybrid.chain`)."""

    on: Array  # () bool
    mass: int = eqx.field(static=True)
    direction: tuple[float, float] = eqx.field(static=True)
    size: str = eqx.field(static=True, default="push")
    start: str | None = eqx.field(static=True, default=None)

    def force(self, t, p):
        """The force ``(2,)`` at time ``t``."""
        since = t if self.start is None else jnp.maximum(t - _gain(p, self.start), 0.0)
        return jnp.where(self.on, _gain(p, self.size) * since, 0.0) * jnp.asarray(self.direction)


class Control(eqx.Module):
    """A domain's control in a model given by its domains: the sum of its laws."""

    laws: tuple[AbstractLaw, ...]

    def __check_init__(self):
        for law in self.laws:
            if not isinstance(law, AbstractLaw):
                raise TypeError(f"Control: {type(law).__name__} is not a control law (subclass jaxwalk.control.AbstractLaw)")

    def __call__(self, t, dyn, entry, p):
        u = jnp.zeros(dyn.B.shape[1])
        for law in self.laws:
            u = u + law(t, dyn, entry, p)
        return u
