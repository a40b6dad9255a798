"""The biped once more, domain by domain: an independent specification of the
model that jaxwalk's mode table (``jaxwalk.models.knees_feet``) runs, written with
the package's per-domain machinery (``jaxwalk.hybrid.mechanical``: a Lagrangian
per domain, eq. 6-8 multipliers, eq. 9-10 impacts) and the laws as the paper writes
them (eq. 11-15, each domain's own ``B`` solved at run time). ``tests/test_modes.py``
holds the two equal pointwise and through whole steps; the physics tests of
``tests/test_knees_feet.py`` check this one (energy, drift, impacts, the laws).

It was the package's own per-domain form until the model was written once, as
declarations (the chain table); it is kept here, unchanged in its physics, as the
reference the table is held to.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxwalk import linalg
from jaxwalk.hybrid import HybridModel, Mechanics, Section, coordinate_map, impact_reset, mechanical
from jaxwalk.hybrid.constraints import constraint_terms, multiplier
from jaxwalk.hybrid.domain import Entry, closed_loop, split
from jaxwalk.mechanics import Lagrangian, PointMasses
from jaxwalk.models.knees_feet import FLAT_FOOT, Params, _embed, _project, advance, chain  # noqa: F401

HALF_PI = jnp.pi / 2
_masses = lambda p: jnp.stack([p.M, p.m_t, p.m_c, p.m_f, p.m_t, p.m_c, p.m_f])  # noqa: E731

# ---------------------------------------------------------------- the laws, per domain

import abc  # noqa: E402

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


# ---------------------------------------------------------------- the domains

def _flat(q):
    return jnp.full_like(q[0], -HALF_PI)


# Each domain's coordinates -> the six link angles, and its root.
_ANGLES = {
    # (st, nst, nsc, nsf), stance foot flat
    "kl": (lambda q: jnp.stack([_flat(q), q[0], q[0], q[1], q[2], q[3]]), "heel"),
    # (sf, st, nst, nsf), both knees locked
    "hl": (lambda q: jnp.stack([q[0], q[1], q[1], q[2], q[2], q[3]]), "toe"),
    # (sf, st, nst, nsc, nsf)
    "ts": (lambda q: jnp.stack([q[0], q[1], q[1], q[2], q[3], q[4]]), "heel"),
    # the heel-strike impact model: (sf, sc, sth, nst, nsf), back knee free, swing knee locked
    "hs_impact": (lambda q: jnp.stack([q[0], q[1], q[2], q[3], q[3], q[4]]), "toe"),
}
_ANGLES["hs"] = _ANGLES["hl"]
_ANGLES["tl"] = _ANGLES["kl"]


def frame(name: str, q, p) -> dict:
    """:func:`chain` for domain ``name``'s coordinates ``q``."""
    angles, root = _ANGLES[name]
    return chain(angles(q), root, p)


def _masses(p):
    return jnp.stack([p.M, p.m_t, p.m_c, p.m_f, p.m_t, p.m_c, p.m_f])


def _lagrangian(name):
    return PointMasses(lambda q, p: frame(name, q, p)["masses"], _masses, lambda p: p.g)


LAGRANGIANS = {name: _lagrangian(name) for name in ("kl", "hl", "ts", "hs_impact")}
LAGRANGIANS["hs"] = LAGRANGIANS["hl"]
LAGRANGIANS["tl"] = LAGRANGIANS["kl"]

_JOINT_NAMES = {
    "kl": ("stance_ankle", "hip", "knee", "swing_ankle"),
    "hl": ("stance_ankle", "hip", "swing_ankle"),
    "hs": ("stance_ankle", "hip", "swing_ankle"),
    "ts": ("stance_ankle", "hip", "knee", "swing_ankle"),
    "tl": ("stance_ankle", "hip", "knee", "swing_ankle"),
}


def _relative(a):
    return {
        "stance_ankle": a[1] - a[0],
        "hip": a[3] - a[2],
        "knee": a[4] - a[3],
        "swing_ankle": a[4] - a[5],
    }


def joints(name: str):
    """``(q, p) -> (m,)``: domain ``name``'s actuated relative angles (B = d/dq^T)."""
    angles = _ANGLES[name][0]

    def phi(q, p):
        rel = _relative(angles(q))
        return jnp.stack([rel[j] for j in _JOINT_NAMES[name]])

    return phi


def _point(name, key, axis=None):
    def f(q, p):
        v = frame(name, q, p)[key]
        return v if axis is None else v[axis]

    return f


heel_height_hl = lambda q, p: frame("hl", q, p)["s_heel"][1:2]  # eta_hl, (1,)
swing_toe_ts = _point("ts", "ns_toe")  # eta_ts, (2,)
swing_toe_tl = _point("tl", "ns_toe")  # eta_tl, (2,)

MECHANICS = {
    "kl": Mechanics(LAGRANGIANS["kl"], joints("kl")),
    "hl": Mechanics(LAGRANGIANS["hl"], joints("hl"), heel_height_hl),
    "hs": Mechanics(LAGRANGIANS["hs"], joints("hs")),
    "ts": Mechanics(LAGRANGIANS["ts"], joints("ts"), swing_toe_ts),
    "tl": Mechanics(LAGRANGIANS["tl"], joints("tl"), swing_toe_tl),
}

# ---------------------------------------------------------------- control (section V)

# Positive swing-ankle torque dorsiflexes (calf - foot grows, the foot angle falls),
# which lifts the toe of a foot near flat: d toe_y / d th_nsf = r_a cos + r_t sin < 0.
SCUFF_SIGN = 1.0

# The lambda law's phase in each domain: the hip's forward position over the
# domain's stance root (toe in hl, hs; heel in ts, tl), which grows monotonically
# while the robot walks forward.
PHASE_RATES = {n: f"b_{n}" for n in ("hl", "hs", "ts", "tl")}


def _lz(name, **kw):
    return LambdaZeroing(rate=f"a_{name}", phase=_point(name, "hip", 0), phase_rate=PHASE_RATES[name], **kw)


STANCE_REST = ("dtheta0_stance",)  # the spring-dampers act at (stance ankle, swing ankle)

CONTROLS = {
    "kl": Control(
        (
            SpringDamper(joints("kl"), (0, 3), offsets=STANCE_REST),
            ControlledSymmetries(LAGRANGIANS["kl"]),
            ScuffingPrevention(_point("kl", "ns_toe", 1), joint=3, sign=SCUFF_SIGN),
        )
    ),
    "hl": Control(
        (
            SpringDamper(joints("hl"), (0, 2), offsets=STANCE_REST),
            PartialControlledSymmetries(LAGRANGIANS["hl"], coordinates=(1, 2, 3), inputs=(0, 1, 2)),
        ),
        _lz("hl", joint=0, component=0),
    ),
    "hs": Control(
        (SpringDamper(joints("hs"), (0, 2), offsets=STANCE_REST),),
        _lz("hs", joint=0, component=0, constraint=heel_height_hl, from_zero=True),
    ),
    "ts": Control((SpringDamper(joints("ts"), (0, 3), offsets=STANCE_REST),), _lz("ts", joint=3, component=1)),
    "tl": Control(
        (
            SpringDamper(joints("tl"), (0, 3), offsets=STANCE_REST),
            PartialControlledSymmetries(LAGRANGIANS["tl"], coordinates=(0, 1, 2), inputs=(0, 1, 2)),
        ),
        _lz("tl", joint=3, component=1),
    ),
}


def solve(name: str, t, x, entry, p):
    """``(dyn, u, qdd, lambda)`` of domain ``name`` at ``(t, x)`` under its control."""
    return closed_loop(MECHANICS[name], CONTROLS[name])(t, x, entry, p)


# ---------------------------------------------------------------- ground reactions


def _cross(r, f):
    return r[..., 0] * f[..., 1] - r[..., 1] * f[..., 0]  # counter-clockwise moment


def reactions(name: str, dyn, qdd, lam, p) -> dict:
    """Ground reactions at the stance foot (and the held swing toe in ts, tl), from
    the domain's :class:`Manipulator` ``dyn`` (of :class:`PointMasses`) and its ``qdd``, ``lambda``.

    ``stance_force`` (2,) and ``stance_moment`` (about the origin, counter-clockwise)
    of the ground on the stance foot; ``cop`` its centre of pressure on y = 0
    (x, metres from the origin); ``x_heel``, ``x_toe`` the stance heel and toe x;
    ``toe_force`` (2,) at the swing toe (zero where it is free); ``heel_normal``
    (hl: the heel multiplier, else 0) and ``point_normal`` (the pinned stance point:
    toe in hl, hs; heel in ts; whole foot in kl, tl)."""
    pts = frame(name, dyn.q, p)
    J, Jdqd, m = dyn.extras  # of PointMasses: stacked mass Jacobian, Jdot qd, masses
    acc = (J @ qdd + Jdqd).reshape(-1, 2)
    f = m.reshape(-1, 2) * (acc + jnp.stack([0.0, p.g]))
    F, Mo = f.sum(0), _cross(pts["masses"], f).sum()
    toe = lam if name in ("ts", "tl") else jnp.zeros(2)
    F_st = F - toe
    M_st = Mo - _cross(pts["ns_toe"], toe)
    heel = lam[0] if name == "hl" else jnp.zeros(())
    return {
        "stance_force": F_st,
        "stance_moment": M_st,
        "cop": M_st / F_st[1],
        "x_heel": pts["s_heel"][0],
        "x_toe": pts["s_toe"][0],
        "toe_force": toe,
        "heel_normal": heel,
        "point_normal": F_st[1] - heel,
    }




def _diagnostics(name):
    def diagnostics(t, x, entry, p, dyn, u, qdd, lam):
        r = reactions(name, dyn, qdd, lam, p)
        pts = frame(name, split(x)[0], p)
        F = r["stance_force"]
        out = {
            "stance_normal": F[1],
            "stance_friction": jnp.abs(F[0]) / F[1],
            # centre of pressure, metres ahead of the stance heel's x; on the foot
            # iff 0 <= cop <= r_h + r_t (meaningful where the foot is flat)
            "stance_cop": r["cop"] - r["x_heel"],
            "foot_flat": jnp.asarray(float(name in FLAT_FOOT)),  # 1: the stance sole on the ground
            "sole_length": p.r_h + p.r_t,  # heel to toe [m]
            "friction_limit": p.mu,
            "point_normal": r["point_normal"],
            "hip_height": pts["hip"][1],
            "swing_toe_height": pts["ns_toe"][1],
            "swing_heel_height": pts["ns_heel"][1],
        }
        if name == "hl":
            out["heel_normal"] = r["heel_normal"]
        if name == "hs":  # the multiplier lambda-zeroing drives: as if the heel were held
            out["virtual_heel"] = CONTROLS["hs"].correction.multiplier(dyn, u, p)
        if name in ("ts", "tl"):
            T = r["toe_force"]
            out["swing_toe_normal"] = T[1]
            out["swing_toe_friction"] = jnp.abs(T[0]) / T[1]
        return out

    return diagnostics


# ---------------------------------------------------------------- guards and failures


def _guard(name):
    solve_ = closed_loop(MECHANICS[name], CONTROLS[name])
    if name == "kl":
        return lambda t, x, entry, p: x[2] - x[1]  # knee-lock
    if name == "hl":
        return lambda t, x, entry, p: solve_(t, x, entry, p)[3][0]  # lambda_heel
    if name == "hs":
        return lambda t, x, entry, p: frame("hs", split(x)[0], p)["ns_heel"][1]  # heel-strike
    if name == "ts":
        return lambda t, x, entry, p: frame("ts", split(x)[0], p)["s_toe"][1]  # toe-strike
    return lambda t, x, entry, p: solve_(t, x, entry, p)[3][1]  # toe-lift: lambda_toe_y


# free foot points that must stay above the ground, per domain
_FREE_POINTS = {
    "kl": ("ns_toe", "ns_heel"),
    "hl": ("ns_toe", "ns_heel"),
    "hs": ("ns_toe", "s_heel"),  # the swing heel is hs's guard
    "ts": ("ns_heel",),  # the stance toe is ts's guard, the swing toe is held
    "tl": ("ns_heel",),
}


def _failures(name, ground_checks=False):
    solve_ = closed_loop(MECHANICS[name], CONTROLS[name])

    def _reactions_at(name, t, x, entry, p):
        dyn, _, qdd, lam = solve_(t, x, entry, p)
        return reactions(name, dyn, qdd, lam, p)

    def fall(t, x, entry, p):
        return frame(name, split(x)[0], p)["hip"][1] - p.fall_height * p.l

    def scuff(t, x, entry, p):
        pts = frame(name, split(x)[0], p)
        return jnp.min(jnp.stack([pts[k][1] for k in _FREE_POINTS[name]]))

    def contact_pull(t, x, entry, p):
        # the stance foot's total normal force (and, in ts, the held swing toe's)
        r = _reactions_at(name, t, x, entry, p)
        out = r["stance_force"][1]
        if name == "ts":
            out = jnp.minimum(out, r["toe_force"][1])
        return out

    def slip(t, x, entry, p):  # friction cone at the stance foot (and the held toe)
        r = _reactions_at(name, t, x, entry, p)
        F, T = r["stance_force"], r["toe_force"]
        margin = p.mu * F[1] - jnp.abs(F[0])
        if name in ("ts", "tl"):
            margin = jnp.minimum(margin, p.mu * T[1] - jnp.abs(T[0]))
        return margin

    def tip(t, x, entry, p):
        # flat stance foot (kl, hl, tl): centre of pressure between heel and toe, in
        # moment form (x_p - x_heel) F_y >= 0 and (x_toe - x_p) F_y >= 0. In hl the
        # first is (x_toe - x_heel) * (pinned toe's normal force): the toe pulling.
        r = _reactions_at(name, t, x, entry, p)
        Fy, Mst = r["stance_force"][1], r["stance_moment"]
        return jnp.minimum(Mst - r["x_heel"] * Fy, r["x_toe"] * Fy - Mst) / p.l

    def hyperextension(t, x, entry, p):
        q = split(x)[0]
        return q[3] - q[2] if name == "ts" else q[2] - q[1]

    out = [("fall", fall), ("scuff", scuff), ("contact_pull", contact_pull)]
    if name in ("ts", "tl"):
        out.append(("hyperextension", hyperextension))
    if ground_checks:
        out.append(("slip", slip))
        if name in ("kl", "hl", "tl"):
            out.append(("tip", tip))
    return tuple(out)


# ---------------------------------------------------------------- resets

_ident = coordinate_map(lambda q, p: q)

RESETS = {
    # knee-lock: plastic knee impact in kl coordinates, then (th_sf = -pi/2, st, nst, nsf)
    "kl": impact_reset(
        LAGRANGIANS["kl"],
        kappa=lambda q, p: (q[2] - q[1])[None],
        project=lambda q, p: jnp.stack([_flat(q), q[0], q[1], q[3]]),
    ),
    "hl": _ident,
    # heel-strike: iota_hs (back knee unlocks), impact of the front heel in the
    # 5-coordinate model rooted at the back toe, then J = antidiag (leg swap)
    "hs": impact_reset(
        LAGRANGIANS["hs_impact"],
        kappa=_point("hs_impact", "ns_heel"),
        embed=lambda q, p: jnp.stack([q[0], q[1], q[1], q[2], q[3]]),
        project=lambda q, p: q[::-1],
    ),
    # toe-strike: E = d(stance toe y, swing toe x, swing toe y)/dq, then drop th_sf
    "ts": impact_reset(
        LAGRANGIANS["ts"],
        kappa=lambda q, p: jnp.concatenate([frame("ts", q, p)["s_toe"][1:2], frame("ts", q, p)["ns_toe"]]),
        project=lambda q, p: q[1:],
    ),
    "tl": _ident,
}

COORDINATES = {
    "kl": ("th_st", "th_nst", "th_nsc", "th_nsf"),
    "hl": ("th_sf", "th_st", "th_nst", "th_nsf"),
    "hs": ("th_sf", "th_st", "th_nst", "th_nsf"),
    "ts": ("th_sf", "th_st", "th_nst", "th_nsc", "th_nsf"),
    "tl": ("th_st", "th_nst", "th_nsc", "th_nsf"),
}


def _enter(name):
    """The domain's entry memory: its lambda law's ``lambda_0`` (``None`` without one)."""
    control = CONTROLS[name]
    if control.correction is None:
        return None
    return lambda t0, x0, p: control.enter(t0, MECHANICS[name].at(*split(x0), p), p)


def _domain(name, ground_checks=False):
    return mechanical(
        name,
        COORDINATES[name],
        MECHANICS[name],
        guard=_guard(name),
        reset=RESETS[name],
        control=CONTROLS[name],
        failures=_failures(name, ground_checks),
        max_duration=2.0,
        diagnostics=_diagnostics(name),
        enter=_enter(name),
    )


DOMAINS = {name: _domain(name) for name in ("kl", "hl", "hs", "ts", "tl")}
ORDER = ("hl", "hs", "ts", "tl", "kl")


def build(ground_checks: bool = False) -> HybridModel:
    """The walker domain by domain (:class:`jaxwalk.hybrid.DomainModes` runs it)."""
    from jaxwalk.models import knees_feet as kf

    domains = DOMAINS if not ground_checks else {n: _domain(n, True) for n in DOMAINS}
    return HybridModel(name="knees_feet_reference", domains=tuple(domains[n] for n in ORDER),
                       section=Section(kf.SECTION, _embed, _project), skeleton=kf.skeleton, advance=advance)


MODEL = build()

