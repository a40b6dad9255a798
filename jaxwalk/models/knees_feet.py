"""Biped with locking knees and feet (the paper: "2D Bipedal Walking with Knees and
Feet: A Hybrid Control Approach"). What the paper leaves open is fixed here; the
modes, their constraints, laws and transitions are the tables below
(``docs/model.md`` says it in prose).

Frame: x forward, y up, ground y = 0. Angles are absolute from the upward
vertical, positive clockwise; leg links point ankle -> knee -> hip on both legs;
a foot at angle ``thf`` has forward axis ``d = -e(thf)`` (heel -> toe) and up axis
``n = e(thf + pi/2)``; flat is ``thf = -pi/2``.

One kinematic chain serves every mode (:data:`CHAIN`): six link angles
``a = (sf, sc, sth, nst, nsc, nsf)`` (stance foot, stance calf, stance thigh,
swing thigh, swing calf, swing foot) and a *root*, the stance-foot point placed at
the origin (heel or toe). A mode's :class:`~jaxwalk.hybrid.chain.Chart` maps its
coordinates to ``a`` (a locked knee copies one angle to thigh and calf; a flat
stance foot is ``sf = -pi/2``).

Inputs (torques at relative joints, in this order in every mode; a locked knee's
column of ``B`` is zero): stance ankle ``calf - foot``, hip ``swing thigh - stance
thigh``, swing knee ``calf - thigh``, swing ankle ``calf - foot``.

**The paper's cycle** (``contacts = "paper"``, :func:`build`), ``ORDER = (hl, hs,
ts, tl, kl)`` so that the Poincare section is kl's knee-lock guard:

======  ===============================  ====  ===============  =========================
mode    coordinates                      root  held rows        guard (edge)
======  ===============================  ====  ===============  =========================
hl      (th_sf, th_st, th_nst, th_nsf)   toe   stance heel y    lambda_heel = 0
hs      (th_sf, th_st, th_nst, th_nsf)   toe   -                swing heel height = 0
ts      (th_sf, th_st, th_nst, th_nsc,   heel  swing toe x, y   stance toe height = 0
         th_nsf)
tl      (th_st, th_nst, th_nsc, th_nsf)  heel  swing toe x, y   lambda_toe_y = 0
kl      (th_st, th_nst, th_nsc, th_nsf)  heel  -                knee angle = 0 (section)
======  ===============================  ====  ===============  =========================

Impacts: kl's plastic knee impact (``E = dh/dq``) in kl coordinates, then hl's
(``th_sf = -pi/2``); hs: ``iota_hs`` (the back knee unlocks), the swing heel's
impact in the 5-coordinate model rooted at the back toe, the leg swap; ts:
``E = d(stance toe y, swing toe x, swing toe y)/dq``, then ``th_sf`` dropped; hl
and tl: identity.

**Laws** (paper section V, :mod:`jaxwalk.control`): spring-dampers at both ankles
in every mode; controlled symmetries in kl (full), hl (on ``th_st, th_nst,
th_nsf`` with the stance ankle, hip and swing ankle: the heel row holds
``th_sf``) and tl (partial, the first three coordinates); scuffing prevention in
kl; lambda-zeroing in hl (stance ankle, ``lambda_heel``), hs (stance ankle, the
virtual ``lambda_heel``, from 0), ts and tl (swing ankle, ``lambda_toe_y``). The
lambda law in mode X drives its multiplier along ``lambda_0 - a_X (t - t0) - b_X
(s - s0)``, ``s`` the hip's forward position over the mode's stance root:
``b_X = 0`` (the default) is the paper's ramp in time, ``a_X = 0`` with ``b_X !=
0`` the time-independent law. ``dtheta0_stance`` (default 0) shifts the stance
ankle's rest angle alone.

**Ground reactions** (outputs, and failures): the total ground force on the robot
is ``sum m_i (a_i + g y)`` and its moment about the origin ``sum r_i x m_i (a_i +
g y)`` (point masses, no link inertia); less the held swing toe's it is the stance
foot's, whose centre of pressure on ``y = 0`` is ``moment / normal``.

Failures (every mode): ``fall`` (hip below ``fall_height * l``), ``scuff`` (a
free toe or heel below the ground), ``contact_pull`` (the stance foot's total
normal force, and in ts the held toe's, below zero); ``hyperextension`` (ts, tl:
swing knee past straight). ``build(ground_checks=True)`` adds ``slip`` and ``tip``
(centre of pressure off a flat stance foot in kl, hl, tl; in hl this is the
pinned toe having to pull).

The section: kl's knee-lock guard, ``z = (th_st, th_nst, th_nsf, thd_st, thd_nst,
thd_nsc, thd_nsf)`` (``th_nsc = th_nst`` there). :func:`advance` (new stance heel -
old one) reads the heel-strike state from the step's log.
"""

import functools
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..control import (LambdaZeroing, PartialControlledSymmetries, SaturatedAnkle, ScuffingPrevention, SpringDamper,
                       multipliers)
from ..hybrid import HybridModel, Measures, Section, contacts, impact_reset, softmin
from ..hybrid.chain import Chain, Chart, Impact, Mode, angles_of, compile, constant_B, reaction, virtual_work
from ..hybrid.contacts import Edge, Unilateral
from ..mechanics import unit
from ..params import fall_height, gravity, mass, param, small_angle
from ..status import OK

HALF_PI = jnp.pi / 2


class Params(eqx.Module):
    M: float = mass(0.5, "hip mass [kg]")
    m_t: float = mass(0.5, "thigh mass [kg]")
    m_c: float = mass(0.05, "calf mass [kg]")
    m_f: float = mass(0.0025, "foot mass [kg]")
    l: float = param(1.0, "leg length, hip to ankle [m] (thigh and calf l/2 each)", lo=1e-2, hi=100.0, open_lo=False)
    l_t: float = param(0.175, "thigh mass distance above the knee [m]", lo=0.0, hi=100.0, open_lo=False)
    l_c: float = param(0.375, "calf mass distance above the ankle [m]", lo=0.0, hi=100.0, open_lo=False)
    r_h: float = param(0.05, "heel distance behind the ankle along the foot [m]", lo=0.0, hi=100.0, open_lo=False)
    r_t: float = param(0.15, "toe distance ahead of the ankle along the foot [m]", lo=0.0, hi=100.0, open_lo=False)
    r_f: float = param(0.05, "foot mass distance ahead of the ankle [m]", lo=0.0, hi=100.0, open_lo=False)
    r_a: float = param(0.05, "ankle height above the sole [m]", lo=0.0, hi=100.0, open_lo=False)
    g: float = gravity()
    gamma: float = small_angle(0.08, "controlled-symmetries shift gamma [rad]")
    k: float = param(2.0, "ankle spring constant [N m/rad]", lo=0.0, hi=1e4, open_lo=False)
    c: float = param(0.01, "ankle damping [N m s/rad]", lo=0.0, hi=1e3, open_lo=False)
    theta0: float = param(HALF_PI, "ankle spring rest angle, calf - foot [rad]", lo=0.0, hi=jnp.pi)
    dtheta0_stance: float = param(0.0, "the stance ankle's rest angle less theta0 (0: the paper's, one rest "
                                  "angle for both ankles) [rad]", lo=-1.0, hi=1.0, open_lo=False)
    a_hl: float = param(200.0, "lambda-zeroing rate in hl [N/s]", lo=-1e6, hi=1e6, open_lo=False)
    a_hs: float = param(60.0, "lambda-zeroing rate in hs (virtual heel multiplier) [N/s]", lo=-1e6, hi=1e6, open_lo=False)
    a_ts: float = param(-150.0, "lambda-zeroing rate in ts (negative: pushes harder) [N/s]", lo=-1e6, hi=1e6, open_lo=False)
    a_tl: float = param(65.0, "lambda-zeroing rate in tl [N/s]", lo=-1e6, hi=1e6, open_lo=False)
    # the time-independent lambda law (the module docstring): 0 is the paper's ramp in time
    b_hl: float = param(0.0, "lambda law phase rate in hl, per metre the hip moves forward [N/m]", lo=-1e6, hi=1e6, open_lo=False)
    b_hs: float = param(0.0, "lambda law phase rate in hs [N/m]", lo=-1e6, hi=1e6, open_lo=False)
    b_ts: float = param(0.0, "lambda law phase rate in ts [N/m]", lo=-1e6, hi=1e6, open_lo=False)
    b_tl: float = param(0.0, "lambda law phase rate in tl [N/m]", lo=-1e6, hi=1e6, open_lo=False)
    alpha: float = param(1.0, "scuffing prevention strength [N m]", lo=0.0, hi=1e4, open_lo=False)
    rho: float = param(100.0, "scuffing prevention decay [1/m]", lo=0.0, hi=1e5, open_lo=False)
    lambda_zeroing: float = param(1.0, "lambda-zeroing switch (1 on, 0 off)", lo=0.0, hi=1.0, open_lo=False,
                                  tunable=False)
    fall_height: float = fall_height()
    mu: float = param(0.8, "friction coefficient (the 'slip' failure: unilateral contacts, or ground_checks)",
                      lo=0.0, hi=10.0)
    sole_margin: float = param(0.01, "the saturated stance-ankle law keeps the centre of pressure this far inside "
                               "the heel and the toe [m]", lo=0.0, hi=1.0, open_lo=False)


# The paper's initial condition in kl and its fixed point on the knee-lock guard.
PAPER_Q0 = (0.0712, -0.2986, -0.2942, -1.8629)
PAPER_QD0 = (0.8787, -0.0412, -7.3957, -7.3118)
PAPER_X_STAR = (0.07222, -0.29912, -0.29912, -1.86777, 0.88512, -0.03234, -7.41687, -7.35685)

SECTION = ("th_st", "th_nst", "th_nsf", "thd_st", "thd_nst", "thd_nsc", "thd_nsf")
GUESS = dict(zip(SECTION, (PAPER_X_STAR[i] for i in (0, 1, 3, 4, 5, 6, 7))))  # x* on the section

# ---------------------------------------------------------------- kinematics


def _foot_axes(th):
    """Forward (heel -> toe) and up (sole -> ankle) axes of a foot at angle ``th``."""
    return -unit(th), unit(th + HALF_PI)


def chain(a, root, p) -> dict:
    """Every point of the robot for link angles ``a = (sf, sc, sth, nst, nsc, nsf)``,
    with the stance ``root`` (``"heel"`` or ``"toe"``, or a boolean: heel) at the origin. Keys: the
    landmarks ``hip, s_knee, s_ankle, s_heel, s_toe, ns_knee, ns_ankle, ns_heel,
    ns_toe`` (each ``(2,)``) and ``masses`` ``(7, 2)``: hip, stance thigh, stance
    calf, stance foot, swing thigh, swing calf, swing foot."""
    sf, sc, sth, nst, nsc, nsf = (a[i] for i in range(6))
    half = p.l / 2
    ds, ns = _foot_axes(sf)
    dn, nn = _foot_axes(nsf)
    s_ankle = jnp.zeros(2, a.dtype)
    s_knee = s_ankle + half * unit(sc)
    hip = s_knee + half * unit(sth)
    ns_knee = hip - half * unit(nst)
    ns_ankle = ns_knee - half * unit(nsc)
    pts = {
        "hip": hip,
        "s_knee": s_knee,
        "s_ankle": s_ankle,
        "s_heel": s_ankle - p.r_a * ns - p.r_h * ds,
        "s_toe": s_ankle - p.r_a * ns + p.r_t * ds,
        "ns_knee": ns_knee,
        "ns_ankle": ns_ankle,
        "ns_heel": ns_ankle - p.r_a * nn - p.r_h * dn,
        "ns_toe": ns_ankle - p.r_a * nn + p.r_t * dn,
    }
    masses = jnp.stack(
        [
            hip,
            s_knee + p.l_t * unit(sth),
            s_ankle + p.l_c * unit(sc),
            s_ankle + p.r_f * ds,
            ns_knee + p.l_t * unit(nst),
            ns_ankle + p.l_c * unit(nsc),
            ns_ankle + p.r_f * dn,
        ]
    )
    if isinstance(root, str):
        root = root == "heel"
    origin = jnp.where(root, pts["s_heel"], pts["s_toe"])
    out = {k: v - origin for k, v in pts.items()}
    out["masses"] = masses - origin
    return out


def _masses(p):
    return jnp.stack([p.M, p.m_t, p.m_c, p.m_f, p.m_t, p.m_c, p.m_f])


INPUTS = ("stance_ankle", "hip", "knee", "swing_ankle")


def relative(a):
    """The inputs' relative angles ``(4,)`` of the link angles: (stance ankle, hip,
    knee, swing ankle)."""
    return jnp.stack([a[1] - a[0], a[3] - a[2], a[4] - a[3], a[4] - a[5]])


# contact rows a mode may hold with a multiplier: stance heel y, swing toe x, y
ROWS = (("s_heel", 1), ("ns_toe", 0), ("ns_toe", 1))
CHAIN = Chain(chain, _masses, lambda p: p.g, relative, ROWS, fixed=-HALF_PI)
HEEL, TOE = True, False

# ---------------------------------------------------------------- the paper's modes

# link angles (sf, sc, sth, nst, nsc, nsf) <- coordinates; -1: the flat foot
KL = Chart(("th_st", "th_nst", "th_nsc", "th_nsf"), (-1, 0, 0, 1, 2, 3), HEEL)
HL = Chart(("th_sf", "th_st", "th_nst", "th_nsf"), (0, 1, 1, 2, 2, 3), TOE)
TS = Chart(("th_sf", "th_st", "th_nst", "th_nsc", "th_nsf"), (0, 1, 1, 2, 3, 4), HEEL)
HS_IMPACT = Chart(("th_sf", "th_sc", "th_sth", "th_nst", "th_nsf"), (0, 1, 2, 3, 3, 4), TOE)  # back knee free
_N = 5  # coordinates of the largest mode (ts)

ORDER = ("hl", "hs", "ts", "tl", "kl")
CHARTS = {"hl": HL, "hs": HL, "ts": TS, "tl": KL, "kl": KL}
COORDINATES = {n: c.coordinates for n, c in CHARTS.items()}
HELD = {"hl": (1, 0, 0), "hs": (0, 0, 0), "ts": (0, 1, 1), "tl": (0, 1, 1), "kl": (0, 0, 0)}
FLAT_FOOT = ("kl", "hl", "tl")  # the modes whose stance sole lies on the ground (hl: held by the heel row)

# The inputs each mode's own outputs list (a locked knee has none).
_JOINT_NAMES = {n: tuple(j for j in INPUTS if j != "knee" or n in ("kl", "ts", "tl")) for n in ORDER}

# Controlled symmetries per mode: the coordinates shaped and the inputs that shape them.
SYMMETRIES = {"kl": ((0, 1, 2, 3), (0, 1, 2, 3)), "hl": ((1, 2, 3), (0, 1, 3)), "tl": ((0, 1, 2), (0, 1, 2)),
              "hs": ((), ()), "ts": ((), ())}
# lambda-zeroing per mode: (input, the row its multiplier is, the rows of that
# multiplier (virtual where the mode holds none: hs), from zero); kl: none
LAMBDA = {"hl": (0, 0, (1, 0, 0), False), "hs": (0, 0, (1, 0, 0), True), "ts": (3, 2, (0, 1, 1), False),
          "tl": (3, 2, (0, 1, 1), False)}
SCUFF_SIGN = 1.0  # a positive swing-ankle torque dorsiflexes: lifts the toe of a foot near flat

# The impact out of each mode: embed (the coordinate each impact coordinate copies),
# the impact model's chart, which impact rows (kappa: knee, swing heel x, y, stance
# toe y, swing toe x, y) take an impulse, project (-1: the flat foot, -2: none).
IMPACTS = {
    "hl": Impact((0, 1, 2, 3, 4), HL, (0,) * 6, (0, 1, 2, 3, -2)),
    "hs": Impact((0, 1, 1, 2, 3), HS_IMPACT, (0, 1, 1, 0, 0, 0), (4, 3, 2, 1, 0)),
    "ts": Impact((0, 1, 2, 3, 4), TS, (0, 0, 0, 1, 1, 1), (1, 2, 3, 4, -2)),
    "tl": Impact((0, 1, 2, 3, 4), KL, (0,) * 6, (0, 1, 2, 3, -2)),
    "kl": Impact((0, 1, 2, 3, 4), KL, (1, 0, 0, 0, 0, 0), (-1, 0, 1, 3, -2)),
}
GUARDS = ("knee", "lambda_heel", "swing_heel_height", "stance_toe_height", "lambda_toe_y")
GUARD = {"hl": "lambda_heel", "hs": "swing_heel_height", "ts": "stance_toe_height", "tl": "lambda_toe_y", "kl": "knee"}
# free foot points that must stay above the ground (swing toe, swing heel, stance heel)
SCUFF_POINTS = {"hl": (1, 1, 0), "hs": (1, 0, 1), "ts": (0, 1, 0), "tl": (0, 1, 0), "kl": (1, 1, 0)}
FAILURES = ("fall", "scuff", "contact_pull", "hyperextension", "slip", "tip")


class Spec(NamedTuple):
    """What a table of modes declares besides its modes' charts: for each mode its
    rows held (over ``chain.rows``), the paper mode whose laws it takes (``like``),
    the coordinates and inputs of its controlled symmetries, its lambda law
    ``(input, the row whose multiplier it drives, that multiplier's rows, from
    zero)`` (none where the multiplier does not exist)."""

    modes: tuple
    charts: dict
    held: dict
    like: dict
    symmetries: dict
    lambdas: dict
    chain: Chain


PAPER = Spec(ORDER, CHARTS, HELD, {m: m for m in ORDER}, SYMMETRIES, LAMBDA, CHAIN)
LAWS = ("spring_damper", "symmetries", "scuffing", "lambda_zeroing", "saturated_ankle")


def default_laws(spec: Spec) -> dict:
    """Each mode's laws by name: the paper's section V for the paper mode it is like
    (kl: spring-dampers, controlled symmetries, scuffing prevention; hl and tl:
    spring-dampers, controlled symmetries, lambda-zeroing; hs and ts: spring-dampers,
    lambda-zeroing), each where the mode has it (symmetries on some coordinates,
    a lambda law's multiplier)."""
    out = {}
    for m in spec.modes:
        like = spec.like[m]
        names = ("spring_damper",) + (("symmetries",) if like in ("kl", "hl", "tl") and spec.symmetries[m][0] else ())
        names += (("scuffing",) if like == "kl" else ()) + (("lambda_zeroing",) if m in spec.lambdas else ())
        out[m] = names
    return out


def _laws(spec: Spec, name: str, laws: dict):
    """Mode ``name``'s laws and corrections, configured for its chart; ``laws`` is
    every mode's law names (the table has a slot for a law some mode uses)."""
    own, R, n = laws[name], len(spec.chain.rows), len(spec.modes)
    B = constant_B(spec.chain, spec.charts[name], _N)
    coords, inputs = spec.symmetries[name] if "symmetries" in own else ((), ())
    j, c, rows, zero = spec.lambdas[name] if "lambda_zeroing" in own else (0, 0, (0,) * R, False)
    onehot = lambda i, k: np.eye(k)[i]  # noqa: E731
    lam = lambda m: "lambda_zeroing" in laws[m]  # noqa: E731
    lz = LambdaZeroing(np.asarray("lambda_zeroing" in own), onehot(j, 4), onehot(c, R), np.asarray(rows, bool),
                       onehot(spec.modes.index(name), n), np.asarray(zero),
                       tuple(f"a_{spec.like[m]}" if lam(m) else None for m in spec.modes),
                       tuple(f"b_{spec.like[m]}" if lam(m) else None for m in spec.modes))
    every = all("spring_damper" in v for v in laws.values())
    law = (SpringDamper((0, 3), 4, offsets=("dtheta0_stance",), on=None if every else np.asarray("spring_damper" in own)),
           PartialControlledSymmetries.of(B, coords, inputs),
           ScuffingPrevention(np.asarray("scuffing" in own), "ns_toe", 3, 4, SCUFF_SIGN))
    corrections = (lz,)
    if any("saturated_ankle" in v for v in laws.values()):  # a slot only where some mode has it
        off = np.asarray([pt.startswith("ns_") for pt, _ in spec.chain.rows])
        corrections += (SaturatedAnkle(np.asarray("saturated_ankle" in own), off, _reaction(spec.chain)),)
    return law, corrections


@functools.cache
def _reaction(chain_):
    """The stance foot's reaction on ``chain_`` (one object per chain: a law's static field)."""
    return functools.partial(reaction, chain_)


def _failing(name, ground_checks):
    return ("fall", "scuff", "contact_pull") + (("hyperextension",) if name in ("ts", "tl") else ()) + \
        (("slip",) + (("tip",) if name in FLAT_FOOT else ()) if ground_checks else ())


def _paper_mode(name, ground_checks, laws):
    law, corrections = _laws(PAPER, name, laws)
    failing = _failing(name, ground_checks)
    _, c, rows, _ = LAMBDA[name] if "lambda_zeroing" in laws[name] else (0, 0, (0, 0, 0), False)
    columns = dict(guard_sel=np.eye(len(GUARDS))[GUARDS.index(GUARD[name])], points=SCUFF_POINTS[name],
                   cp_toe=name == "ts", failing=[f in failing for f in FAILURES],
                   foot_flat=float(name in FLAT_FOOT), lz_sel=np.eye(3)[c], lz_rows=np.asarray(rows, bool))
    return Mode(name, CHARTS[name], tuple(bool(h) for h in HELD[name]), law, corrections,
                tuple(f for f in FAILURES if f in failing), columns, IMPACTS[name])


# ---------------------------------------------------------------- conditions and outputs


def _cross(r, f):
    return r[..., 0] * f[..., 1] - r[..., 1] * f[..., 0]  # counter-clockwise moment


def _stance_reaction(dyn, qdd, lam, p):
    """``(force (2,), moment about the origin, toe force (2,))``: the ground's on the
    stance foot (all ground force less the held swing toe's, 0 where it is free),
    from the point masses' momentum balance."""
    J, Jdqd, m = dyn.extras
    f = m.reshape(-1, 2) * ((J @ qdd + Jdqd).reshape(-1, 2) + jnp.stack([0.0, p.g]))
    toe = lam[1:]
    return f.sum(0) - toe, _cross(dyn.points["masses"], f).sum() - _cross(dyn.points["ns_toe"], toe), toe


def _conditions(dyn, u, qdd, lam, p):
    """The paper's guard (one edge) and failures of a mode (``FAILURES`` order, 1
    where the mode checks none)."""
    r, pts = dyn.row, dyn.points
    a = angles_of(r["angles"], dyn.q, CHAIN.fixed)
    knee = a[4] - a[3]
    guard = jnp.stack([knee, lam[0], pts["ns_heel"][1], pts["s_toe"][1], lam[2]]) @ r["guard_sel"]
    F, Mst, toe = _stance_reaction(dyn, qdd, lam, p)
    heights = jnp.stack([pts["ns_toe"][1], pts["ns_heel"][1], pts["s_heel"][1]])
    held_toe = r["held"][2]
    n = r["failing"].shape[0]
    values = jnp.stack([
        pts["hip"][1] - p.fall_height * p.l,
        jnp.min(jnp.where(r["points"], heights, jnp.inf)),
        jnp.where(r["cp_toe"], jnp.minimum(F[1], toe[1]), F[1]),
        knee,
        jnp.where(held_toe, jnp.minimum(p.mu * F[1] - jnp.abs(F[0]), p.mu * toe[1] - jnp.abs(toe[0])),
                  p.mu * F[1] - jnp.abs(F[0])),
        jnp.minimum(Mst - pts["s_heel"][0] * F[1], pts["s_toe"][0] * F[1] - Mst) / p.l,
    ])[:n]
    return guard[None], jnp.where(r["failing"], values, 1.0)


def _outputs(dyn, u, qdd, lam, p):
    """Every mode's outputs: the inputs, multipliers, energy and power, and the
    ground reactions (``stance_normal``, ``stance_friction``, ``stance_cop`` (m ahead
    of the heel), ``point_normal`` (the pinned point's), ``heel_normal``,
    ``virtual_heel`` (hs's lambda law multiplier), the held swing toe's)."""
    r, pts, qd = dyn.row, dyn.points, dyn.qd
    J, _, m = dyn.extras
    masses = m[::2]
    F, moment, toe = _stance_reaction(dyn, qdd, lam, p)
    heel = lam[0]  # 0 where free
    rates = dyn.B.T @ qd
    v = (J @ qd).reshape(-1, 2)
    f_final = dyn.Minvh - dyn.MinvB @ u  # the lambda law's multiplier at the input applied
    virtual = r["lz_sel"] @ multipliers(dyn, (f_final[:, None], jnp.ones(1)), r["lz_rows"])[:, 0]
    return {
        "u": u, "lambda": lam, "power": u @ rates, "joint_power": u * rates,
        "energy": 0.5 * jnp.sum(masses * jnp.sum(v**2, axis=-1)) + p.g * jnp.sum(masses * pts["masses"][:, 1]),
        "stance_normal": F[1], "stance_friction": jnp.abs(F[0]) / F[1],
        "stance_cop": moment / F[1] - pts["s_heel"][0],
        "foot_flat": r["foot_flat"], "sole_length": p.r_h + p.r_t, "friction_limit": p.mu,
        "point_normal": F[1] - heel, "hip_height": pts["hip"][1], "swing_toe_height": pts["ns_toe"][1],
        "swing_heel_height": pts["ns_heel"][1], "heel_normal": heel, "virtual_heel": virtual,
        "swing_toe_normal": toe[1], "swing_toe_friction": jnp.abs(toe[0]) / toe[1],
    }


_SWING_TOE = ("swing_toe_normal", "swing_toe_friction")
_OWN = ("heel_normal", "virtual_heel") + _SWING_TOE  # outputs of some modes only


def _own_outputs(d: int, out):
    name = ORDER[d]
    inputs = np.asarray([INPUTS.index(j) for j in _JOINT_NAMES[name]])
    held = np.flatnonzero(HELD[name])  # the contact rows the mode holds: its multipliers
    own = {"hl": ("heel_normal",), "hs": ("virtual_heel",), "ts": _SWING_TOE, "tl": _SWING_TOE}.get(name, ())
    mine = {k: v for k, v in out.items() if k not in _OWN or k in own}
    return {**mine, "u": out["u"][..., inputs], "joint_power": out["joint_power"][..., inputs],
            "lambda": out["lambda"][..., held]}


def _kappa(a, f, p):
    """The impact rows: knee, swing heel x, y, stance toe y, swing toe x, y."""
    return jnp.concatenate([(a[4] - a[3])[None], f["ns_heel"], f["s_toe"][1:2], f["ns_toe"]])


def _knee_lock(modes):
    """Knee-lock, where a step starts: the plastic knee impact written in kl's own
    coordinates, then hl's."""
    lagrangian = modes.lagrangian(jnp.asarray(KL.angles), HEEL)
    return impact_reset(lagrangian, kappa=lambda q, p: (q[2] - q[1])[None],
                        project=lambda q, p: jnp.stack([jnp.full_like(q[0], -HALF_PI), q[0], q[1], q[3]]))


def _start(modes, x, p):
    y = _knee_lock(modes)(modes.unpad(x, ORDER.index("kl")), p)
    return jnp.asarray(0), modes.pad(y, 0), jnp.asarray(OK)


def cycle(ground_checks: bool = False, laws: dict | None = None):
    """The paper's five modes as one table (:func:`jaxwalk.hybrid.chain.compile`);
    ``laws``: each mode's law names (default :func:`default_laws`)."""
    laws = {**default_laws(PAPER), **(laws or {})}
    modes = tuple(_paper_mode(n, ground_checks, laws) for n in ORDER)
    failures = FAILURES if ground_checks else FAILURES[:4]
    return compile(CHAIN, modes, edges=("guard",), failures=failures, section=(ORDER.index("kl"), 0),
                   conditions=_conditions, outputs=_outputs, own_outputs=_own_outputs, kappa=_kappa,
                   start=_start)


# ---------------------------------------------------------------- unilateral contacts
#
# contacts = "unilateral": the feet's heels and toes and each knee's stop at straight
# are unilateral constraints (jaxwalk.hybrid.contacts): active, with a force >= 0,
# or not, with a gap >= 0. A mode is a set of them; every mode has one edge per
# constraint (its force falling to 0, or its gap closing), and which mode follows an
# edge is complementarity's answer among the candidates EDGES declares. The paper's
# five modes are five of these sets; the step map runs from kl's knee-lock to the
# next one through whatever modes the physics takes.

CONTACTS = Unilateral(
    points=(("s_heel", "stance"), ("s_toe", "stance"), ("ns_heel", "swing"), ("ns_toe", "swing")),
    stops=(("s_knee", (1, 2)), ("ns_knee", (4, 3))),  # calf - thigh >= 0 on each leg
    swap=(5, 4, 3, 2, 1, 0),  # relabelling the legs reverses the link angles
    swapped={"s_heel": "ns_heel", "ns_heel": "s_heel", "s_toe": "ns_toe", "ns_toe": "s_toe",
             "s_knee": "ns_knee", "ns_knee": "s_knee"},
    latched=("s_knee",),  # the stance knee is locked (the paper's), the swing knee rests on its stop
)
ROWS_U = ROWS + (("ns_heel", 1),)  # and the swing heel's y: a flat swing foot
CHAIN_U = Chain(chain, _masses, lambda p: p.g, relative, ROWS_U, fixed=-HALF_PI)
TSK = Chart(("th_sf", "th_st", "th_nst", "th_nsf"), (0, 1, 1, 2, 2, 3), HEEL)  # on the heel, both knees straight
TLK = Chart(("th_st", "th_nst", "th_nsf"), (-1, 0, 0, 1, 1, 2), HEEL)  # flat, both knees straight
KLT = Chart(("th_sf", "th_st", "th_nst", "th_nsc", "th_nsf"), (0, 1, 1, 2, 3, 4), TOE)  # on the toe, swing knee free

# mode: (its active constraints, chart, rows held (ROWS_U), the paper mode whose laws it takes)
UNILATERAL = {
    "kl": (("s_heel", "s_toe", "s_knee"), KL, (0, 0, 0, 0), "kl"),
    "hl": (("s_heel", "s_toe", "s_knee", "ns_knee"), HL, (1, 0, 0, 0), "hl"),
    "hs": (("s_toe", "s_knee", "ns_knee"), HL, (0, 0, 0, 0), "hs"),
    "ts": (("s_heel", "ns_toe", "s_knee"), TS, (0, 1, 1, 0), "ts"),
    "tl": (("s_heel", "s_toe", "ns_toe", "s_knee"), KL, (0, 1, 1, 0), "tl"),
    # double support with the back knee held on its stop
    "tsk": (("s_heel", "ns_toe", "s_knee", "ns_knee"), TSK, (0, 1, 1, 0), "ts"),
    "tlk": (("s_heel", "s_toe", "ns_toe", "s_knee", "ns_knee"), TLK, (0, 1, 1, 0), "tl"),
    # single support on the stance heel (its toe lifted), the swing knee free / on its stop
    "klh": (("s_heel", "s_knee"), TS, (0, 0, 0, 0), "kl"),
    "hlh": (("s_heel", "s_knee", "ns_knee"), TSK, (0, 0, 0, 0), "hl"),
    # single support on the stance toe with the swing knee free (hs: on its stop)
    "klt": (("s_toe", "s_knee"), KLT, (0, 0, 0, 0), "kl"),
    # flat-foot double support: the front heel down and the back foot flat (back knee free / on its stop)
    "ds": (("s_heel", "ns_heel", "ns_toe", "s_knee"), TS, (0, 1, 1, 1), "ts"),
    "dsk": (("s_heel", "ns_heel", "ns_toe", "s_knee", "ns_knee"), TSK, (0, 1, 1, 1), "ts"),
}
MODES_U = tuple(UNILATERAL)


def _to(*modes, swap=False):
    """An edge's candidates: ``"mode"``, or ``"mode<impact"`` (the impact holds
    ``impact``'s contacts, and the mode lets go of the rest at once)."""
    return Edge(tuple((m.split("<")[0], swap, m.split("<")[1] if "<" in m else None) for m in modes))


SCUFF = Edge(status="scuff")  # a swing foot striking in a swing phase, where no landing is declared
# Each mode's edges: constraint -> its candidates (an edge not listed ends the step
# `undeclared`: the stance foot leaving the ground, both feet flat, a landing on the
# toe ...; the stance knee is locked and has none). A heel strike relabels the legs.
EDGES = {
    "kl": {"ns_knee": _to("hl", "hlh<hl", "hs<hl", "hlh", "hs"), "s_heel": _to("klt"), "s_toe": _to("klh"),
           "ns_heel": SCUFF, "ns_toe": SCUFF},
    "hl": {"s_heel": _to("hs"), "s_toe": _to("hlh"), "ns_knee": _to("kl"),
           "ns_heel": _to("dsk", "ds", "tsk", "ts", swap=True), "ns_toe": SCUFF},
    "hs": {"s_heel": _to("hl", "hlh<hl", "hs<hl"), "ns_heel": _to("ts", "tsk", "klh", "hlh", swap=True),
           "ns_toe": SCUFF, "ns_knee": _to("klt")},
    "ts": {"s_toe": _to("tl", "kl", "ts<tl"), "ns_toe": _to("klh"), "ns_heel": _to("ds", "ts<ds"),
           "ns_knee": _to("tsk", "ts<tsk")},
    "tsk": {"ns_knee": _to("ts"), "s_toe": _to("tlk", "hl", "tsk<tlk"), "ns_toe": _to("hlh"),
            "ns_heel": _to("dsk", "tsk<dsk")},
    "tl": {"ns_toe": _to("kl"), "s_toe": _to("ts"), "ns_knee": _to("tlk", "tl<tlk")},
    "tlk": {"ns_toe": _to("hl"), "ns_knee": _to("tl"), "s_toe": _to("tsk")},
    "klh": {"s_toe": _to("kl", "klh<kl"), "ns_knee": _to("hlh", "klh<hlh"), "ns_heel": SCUFF, "ns_toe": SCUFF},
    "hlh": {"s_toe": _to("hl", "hlh<hl"), "ns_knee": _to("klh")},
    "klt": {"s_heel": _to("kl", "klt<kl"), "ns_knee": _to("hs", "klt<hs"), "ns_heel": SCUFF, "ns_toe": SCUFF},
    "ds": {"ns_heel": _to("ts"), "ns_knee": _to("dsk", "ds<dsk")},
    "dsk": {"ns_heel": _to("tsk"), "ns_knee": _to("ds")},
}
MAX_VISITS = 16  # a step with more visits ends as zeno
CONTACT_TOL = 1e-9  # N, N m, m/s, rad/s: a force, an impulse or a separating rate this far below 0 is not >= 0
# Controlled symmetries on the coordinates a mode actuates (not a stance foot free to
# roll, not a swing foot held), with the inputs that shape them; the lambda laws
# where their multiplier is one of the mode's rows (or hs's virtual one).
SYMMETRIES_U = {**SYMMETRIES, "tsk": ((), ()), "tlk": ((0, 1), (0, 1)), "klh": ((1, 2, 3, 4), (0, 1, 2, 3)),
                "hlh": ((1, 2, 3), (0, 1, 3)), "klt": ((1, 2, 3, 4), (0, 1, 2, 3)), "ds": ((), ()), "dsk": ((), ())}
_TOE_Y = (3, 2, (0, 1, 1, 0), False)  # the swing ankle drives the held swing toe's vertical force
LAMBDA_U = {"hl": (0, 0, (1, 0, 0, 0), False), "hs": (0, 0, (1, 0, 0, 0), True), "ts": _TOE_Y, "tl": _TOE_Y,
            "tsk": _TOE_Y, "tlk": _TOE_Y, "ds": (3, 2, (0, 1, 1, 1), False), "dsk": (3, 2, (0, 1, 1, 1), False)}
UNI = Spec(MODES_U, {m: v[1] for m, v in UNILATERAL.items()}, {m: v[2] for m, v in UNILATERAL.items()},
           {m: v[3] for m, v in UNILATERAL.items()}, SYMMETRIES_U, LAMBDA_U, CHAIN_U)
_KNEES = {"s_knee": np.asarray([0, 0, -1, -1, -1, -1.0]),  # the thigh and all above turn back: the knee opens
          "ns_knee": np.asarray([0, 0, 0, 0, 1, 1.0])}  # the swing calf and foot turn forward: the knee opens


def _stance_kind(m):
    """How mode ``m`` holds its stance foot: 0 flat by its chart, 1 on its heel
    alone, 2 on its toe alone, 3 flat with the heel as a row (hl)."""
    active, chart, held, _ = UNILATERAL[m]
    if "s_heel" in active and "s_toe" in active:
        return 3 if held[0] else 0
    return 1 if "s_heel" in active else 2


def _contacts(dyn, u, qdd, lam, p):
    """``(forces (6,), gaps (6,), stance force (2,), swing force (2,))`` of a unilateral
    mode: each constraint's force where it is active (normal forces, stop torques)
    and its gap (heights, knee angles) everywhere."""
    r, pts = dyn.row, dyn.points
    a = angles_of(r["angles"], dyn.q, CHAIN_U.fixed)
    swing = r["held"] & jnp.asarray([pt.startswith("ns_") for pt, _ in ROWS_U])
    F, Mst = reaction(CHAIN_U, dyn, qdd, lam, p, swing)
    S = jnp.stack([jnp.where(r["held"][1], lam[1], 0.0), jnp.where(r["held"][2], lam[2], 0.0)
                   + jnp.where(r["held"][3], lam[3], 0.0)])
    xh, xt = pts["s_heel"][0], pts["s_toe"][0]
    toe = (Mst - xh * F[1]) / (xt - xh)  # a rigid flat foot: its toe's share of the moment
    kind = r["stance_kind"]
    f_heel = jnp.stack([F[1] - toe, F[1], 0.0, lam[0]])[kind]
    f_toe = jnp.stack([toe, 0.0, F[1], F[1] - lam[0]])[kind]
    knees = virtual_work(CHAIN_U, dyn, qdd, lam, u, jnp.asarray(np.stack([_KNEES["s_knee"], _KNEES["ns_knee"]])), p)
    forces = jnp.concatenate([jnp.stack([f_heel, f_toe, lam[3], lam[2]]), knees])
    gaps = jnp.stack([pts["s_heel"][1], pts["s_toe"][1], pts["ns_heel"][1], pts["ns_toe"][1], a[1] - a[2],
                      a[4] - a[3]])
    return forces, gaps, F, S


def _contact_conditions(dyn, u, qdd, lam, p):
    """A unilateral mode's edges (each constraint's force where active, gap where not)
    and its failures: ``fall`` and ``slip`` (the stance foot's friction ratio, and the
    held swing foot's where it is not being let go by its lambda law: there, as its
    vertical force is driven to 0, the ratio is 0/0 by design)."""
    forces, gaps, F, S = _contacts(dyn, u, qdd, lam, p)
    r = dyn.row
    edges = jnp.where(r["edge_on"], jnp.where(r["constraint_active"], forces, gaps), 1.0)  # a lock has none
    swing_slip = jnp.where(r["swing_friction"], p.mu * S[1] - jnp.abs(S[0]), jnp.inf)
    slip = jnp.minimum(p.mu * F[1] - jnp.abs(F[0]), swing_slip)
    return edges, jnp.stack([dyn.points["hip"][1] - p.fall_height * p.l, slip])


def _contact_outputs(dyn, u, qdd, lam, p):
    """A unilateral mode's outputs: those of the paper's modes that apply, each
    constraint's ``contact_force`` (0 where inactive) and ``gap``, the knee stop
    torques."""
    forces, gaps, F, S = _contacts(dyn, u, qdd, lam, p)
    r, pts, qd = dyn.row, dyn.points, dyn.qd
    J, _, m = dyn.extras
    masses, rates, v = m[::2], dyn.B.T @ qd, (J @ qd).reshape(-1, 2)
    Mst = reaction(CHAIN_U, dyn, qdd, lam, p, r["held"] & jnp.asarray([pt.startswith("ns_") for pt, _ in ROWS_U]))[1]
    return {
        "u": u, "lambda": lam, "power": u @ rates, "joint_power": u * rates,
        "energy": 0.5 * jnp.sum(masses * jnp.sum(v**2, axis=-1)) + p.g * jnp.sum(masses * pts["masses"][:, 1]),
        "stance_normal": F[1], "stance_friction": jnp.abs(F[0]) / F[1], "stance_cop": Mst / F[1] - pts["s_heel"][0],
        "foot_flat": r["foot_flat"], "sole_length": p.r_h + p.r_t, "friction_limit": p.mu,
        "hip_height": pts["hip"][1], "swing_toe_height": pts["ns_toe"][1], "swing_heel_height": pts["ns_heel"][1],
        "swing_normal": S[1], "swing_friction": jnp.abs(S[0]) / S[1],
        "contact_force": jnp.where(r["constraint_active"], forces, 0.0), "gap": gaps,
        "knee_torque": forces[4:],
    }


def _contact_own_outputs(d: int, out):
    name = MODES_U[d]
    active, chart, held, _ = UNILATERAL[name]
    inputs = np.asarray([i for i, j in enumerate(INPUTS) if j != "knee" or "ns_knee" not in active])
    mine = {k: v for k, v in out.items() if k not in ("swing_normal", "swing_friction")
            or "ns_toe" in active or "ns_heel" in active}
    return {**mine, "u": out["u"][..., inputs], "joint_power": out["joint_power"][..., inputs],
            "lambda": out["lambda"][..., np.flatnonzero(held)]}


def graph(laws: dict | None = None):
    """The unilateral modes as one graph table (:func:`jaxwalk.hybrid.chain.compile`,
    :mod:`jaxwalk.hybrid.contacts`); ``laws``: each mode's law names."""
    laws = {**default_laws(UNI), **(laws or {})}
    modes = []
    for name in MODES_U:
        law, corrections = _laws(UNI, name, laws)
        active = UNILATERAL[name][0]
        columns = dict(stance_kind=_stance_kind(name), foot_flat=float("s_heel" in active and "s_toe" in active),
                       swing_friction=("ns_toe" in active or "ns_heel" in active) and UNI.like[name] != "tl")
        modes.append(Mode(name, UNI.charts[name], tuple(bool(h) for h in UNI.held[name]), law, corrections,
                          ("fall", "slip"), columns))
    extra = contacts.columns(CONTACTS, MODES_U, {m: v[0] for m, v in UNILATERAL.items()}, EDGES, UNI.charts, _N, 5)
    return compile(CHAIN_U, tuple(modes), edges=CONTACTS.names, failures=("fall", "slip"),
                   section=(MODES_U.index("kl"), CONTACTS.names.index("ns_knee")), conditions=_contact_conditions,
                   outputs=_contact_outputs, own_outputs=_contact_own_outputs,
                   transition=functools.partial(contacts.transition, CONTACTS, CONTACT_TOL), cycle=False,
                   max_visits=MAX_VISITS, columns=extra)


# ---------------------------------------------------------------- section, plots


def _embed(z, p):
    return jnp.stack([z[0], z[1], z[1], z[2], z[3], z[4], z[5], z[6]])


def _project(x, p):
    return x[jnp.array([0, 1, 3, 4, 5, 6, 7])]


def frame(name: str, q, p) -> dict:
    """:func:`chain` for mode ``name``'s coordinates ``q`` (a paper or a unilateral mode)."""
    chart = CHARTS.get(name) or UNI.charts[name]
    return chain(angles_of(jnp.asarray(chart.angles), q, CHAIN.fixed), chart.root, p)


_KEYS = ("s_toe", "s_heel", "s_ankle", "s_toe", "s_ankle", "s_knee", "hip",
         "ns_knee", "ns_ankle", "ns_heel", "ns_toe", "ns_ankle")


def _skeleton(names):
    def skeleton(i, x, p):
        """Stick figure of mode ``i`` at ``x``: a (12, 2) polyline (stance foot
        triangle, stance leg, swing leg, swing foot triangle); the stance root at 0."""
        pts = frame(names[i], x[: x.shape[0] // 2], p)
        return jnp.stack([pts[k] for k in _KEYS])

    return skeleton


skeleton = _skeleton(ORDER)


def advance(info, p):
    """New stance heel - old stance heel over one step, ``(2,)``, from its log: the
    swing heel at heel-strike (hs exit, rooted at the stance toe) plus the stance
    foot length (the stance foot was flat, heel at 0, until hl). Zero if the step
    did not run through hs (an ``approach`` started after it)."""
    j = ORDER.index("hs") - info.first
    if j < 0:
        return jnp.zeros(2)
    x = info.x_exit[j]
    heel = frame("hs", x[: x.shape[0] // 2], p)["ns_heel"]
    return heel + jnp.stack([p.r_h + p.r_t, jnp.zeros(())])


_ROOT_U = np.asarray([0 if UNI.charts[m].root else 1 for m in MODES_U])  # the root: s_heel (0) or s_toe (1)
_SWAPS = np.asarray([[bool(EDGES[m].get(c, Edge()).candidates) and EDGES[m][c].candidates[0][1]
                      for c in CONTACTS.names] for m in MODES_U])  # the edges that relabel the legs
_POINTS = ("s_heel", "s_toe", "ns_heel", "ns_toe")


def advance_unilateral(info, p):
    """New stance root - old one over a step of the graph, ``(2,)``: at each visit's
    entry, the previous visit's root (the section's, kl's heel, for the first) in the
    new mode's frame, summed with its sign turned (positions are continuous through
    a transition; a heel strike relabels the legs, so the old root is a swing point
    there)."""
    angles = jnp.asarray([UNI.charts[m].angles for m in MODES_U])
    roots = jnp.asarray([UNI.charts[m].root for m in MODES_U])
    total = jnp.zeros(2)
    prev = jnp.asarray(0)  # kl's root, the stance heel
    for j in range(info.modes.shape[0]):
        m = jnp.maximum(info.modes[j], 0)
        x = info.x_entry[j]
        pts = chain(angles_of(angles[m], x[: x.shape[0] // 2], CHAIN.fixed), roots[m], p)
        swapped = (j > 0) & jnp.asarray(_SWAPS)[jnp.maximum(info.modes[j - 1], 0), jnp.maximum(info.edges[j - 1], 0)] \
            if j > 0 else jnp.asarray(False)
        name = jnp.where(swapped, prev + 2, prev)  # s_heel -> ns_heel, s_toe -> ns_toe
        old = jnp.stack([pts[k] for k in _POINTS])[name]
        total = total + jnp.where(info.modes[j] >= 0, -old, 0.0)
        prev = jnp.where(info.modes[j] >= 0, jnp.asarray(_ROOT_U)[m], prev)
    return total


# ---------------------------------------------------------------- gait measures

HUMAN = {"stance": 60.0, "double support (each)": 11.0, "heel-off": 40.0, "toe-off": 60.0}


def timing(durations: dict) -> dict:
    """The gait cycle of one leg (two steps) in % from its heel-strike (the start
    of ts): stance = its ts, tl, kl, hl, hs and the other leg's ts, tl. Works on
    floats and on traced scalars."""
    T = sum(durations.values())
    ds = durations["ts"] + durations["tl"]
    return {
        "stance": 100 * (T + ds) / (2 * T),
        "double support (each)": 100 * ds / (2 * T),
        "heel-off": 100 * (ds + durations["kl"] + durations["hl"]) / (2 * T),
        "toe-off": 100 * (T + ds) / (2 * T),
        "kl share of the step": 100 * durations["kl"] / T,
    }


_MEASURES = {
    "timing_error": "rms difference to the human gait timing of the paper's Fig. 4 [% of the cycle]",
    "min_normal": "least normal force at a held contact over the step (stance foot; swing toe in ts) [N]",
    "max_friction": "largest friction ratio |f_x|/f_y at a held contact over the step (as min_normal)",
    "cop_margin": "least distance of the centre of pressure inside a flat stance foot (kl, hl, tl) [m]",
    "friction_margin": "mu less the largest friction ratio (as max_friction): > 0 inside the friction cone",
    "pinned_margin": "least normal force at a pinned stance point: the toe in hl (its share of the foot's) "
                     "and hs, the heel in ts [N]",
}
# The gait is physically possible on its feet iff each of these is >= 0; with the
# softmin temperature of each (its units; the smooth minimum lies within tau log n
# below the exact one, n the samples: 5 x 41 -> 5.3 tau at most).
FEASIBILITY = {"min_normal": 0.01, "friction_margin": 1e-3, "cop_margin": 1e-3, "pinned_margin": 0.01,
               "margin_scuff": 1e-4, "margin_hyperextension": 1e-4}
_MEASURES.update({f"smooth_{k}": f"smooth minimum (softmin, temperature {tau:g}) of {k}'s samples: "
                                 f"differentiable, at most {k} and within {tau:g} log n of it"
                  for k, tau in FEASIBILITY.items()})


def _measures(S, info, p):
    t = timing(dict(zip(ORDER, info.durations)))
    keys = ("stance", "double support (each)", "heel-off")  # toe-off = stance
    err = jnp.sqrt(sum((t[k] - HUMAN[k]) ** 2 for k in keys) / len(keys))
    # the stance foot everywhere, and the held swing toe in ts; not in tl, where
    # lambda-zeroing takes the toe's force to 0 at the toe-lift guard by design (its
    # friction ratio there is 0/0: 6.7e12 was measured)
    normal = [o["stance_normal"] for _, o in S.values()] + [S["ts"][1]["swing_toe_normal"]]
    friction = [o["stance_friction"] for _, o in S.values()] + [S["ts"][1]["swing_toe_friction"]]
    foot = p.r_h + p.r_t
    cops = jnp.concatenate([S[d][1]["stance_cop"] for d in FLAT_FOOT])
    # the feasibility margins' samples; the failure margins' without each mode's
    # entry sample, as margin_<failure> (a failure armed at entry may start at 0)
    margins = {
        "min_normal": jnp.concatenate(normal),
        "friction_margin": p.mu - jnp.concatenate(friction),
        "cop_margin": jnp.minimum(cops, foot - cops),
        "pinned_margin": jnp.concatenate([S[d][1]["point_normal"] for d in ("hl", "hs", "ts")]),
        **{k: jnp.concatenate([o[k][1:] for _, o in S.values() if k in o])
           for k in ("margin_scuff", "margin_hyperextension")},
    }
    out = {"timing_error": err, "max_friction": jnp.max(jnp.concatenate(friction))}
    out.update({k: jnp.min(v) for k, v in margins.items() if not k.startswith("margin_")})
    out.update({f"smooth_{k}": softmin(v, FEASIBILITY[k]) for k, v in margins.items()})
    return out


# ---------------------------------------------------------------- unilateral gait measures

_MEASURES_U = {
    "timing_error": _MEASURES["timing_error"] + " (each mode's time counted as its paper mode's)",
    "min_normal": "least normal force of an active contact point over the step, each visit's last sample (a "
                  "release, at 0 by definition) left out [N]",
    "max_friction": "largest friction ratio |f_x|/f_y over the step: the stance foot, and a held swing foot "
                    "but where its lambda law lets it go (tl, tlk)",
    "friction_margin": "mu less max_friction: > 0 inside the friction cone (the slip failure is its crossing)",
}
FEASIBILITY_U = {"friction_margin": 1e-3}  # every active force is >= 0 by construction
_MEASURES_U.update({f"smooth_{k}": _MEASURES[f"smooth_{k}"] for k in FEASIBILITY_U})


def _measures_unilateral(S, info, p):
    visits = list(S.values())
    valid = jnp.stack([o["valid"][0] for _, o in visits])
    mode = jnp.stack([o["mode"][0] for _, o in visits])
    dur = jnp.zeros(len(MODES_U)).at[mode].add(jnp.where(valid, info.durations, 0.0))
    roles = {k: sum(dur[i] for i, m in enumerate(MODES_U) if UNI.like[m] == k) for k in ORDER}
    t = timing(roles)
    keys = ("stance", "double support (each)", "heel-off")
    err = jnp.sqrt(sum((t[k] - HUMAN[k]) ** 2 for k in keys) / len(keys))
    swing = jnp.asarray([UNI.like[m] != "tl" for m in MODES_U])
    ratio = jnp.concatenate([jnp.where(o["valid"], jnp.maximum(
        o["stance_friction"], jnp.where(swing[o["mode"]] & (o["swing_normal"] != 0.0), o["swing_friction"], 0.0)),
        -jnp.inf) for _, o in visits])
    points = jnp.concatenate([jnp.where(o["valid"][:-1, None] & (o["contact_force"][:-1, :4] != 0.0),
                                        o["contact_force"][:-1, :4], jnp.inf).ravel() for _, o in visits])
    margins = {"friction_margin": p.mu - ratio}
    out = {"timing_error": err, "max_friction": jnp.max(ratio), "min_normal": jnp.min(points)}
    out.update({k: jnp.min(v) for k, v in margins.items()})
    out.update({f"smooth_{k}": softmin(jnp.where(jnp.isfinite(v), v, jnp.max(jnp.where(jnp.isfinite(v), v, 0.0))),
                                       FEASIBILITY_U[k]) for k, v in margins.items()})
    return out


# ---------------------------------------------------------------- the walker

OPTIONS = {"ground_checks": (False, True), "contacts": ("paper", "unilateral")}


def law_choices() -> dict:
    """Per ``contacts`` option: each mode's laws by name, ``{"default", "allowed"}`` (what
    a config's ``[laws]`` table may list)."""
    out = {}
    for contacts, spec in (("paper", PAPER), ("unilateral", UNI)):
        default, chart = default_laws(spec), spec.charts
        out[contacts] = {}
        for m in spec.modes:
            flat = chart[m].angles[0] == -1 or spec.held[m][0]  # a flat stance foot (the chart's or hl's row)
            free = not any(spec.held[m][1:]) and spec.like[m] in ("kl", "hl", "hs")
            ok = {"spring_damper": True, "symmetries": bool(spec.symmetries[m][0]), "scuffing": free,
                  "lambda_zeroing": m in spec.lambdas, "saturated_ankle": bool(flat)}
            out[contacts][m] = {"default": list(default[m]), "allowed": [k for k in LAWS if ok[k]]}
    return out


def build(ground_checks: bool = False, contacts: str = "paper", laws: tuple = ()) -> HybridModel:
    """The walker. ``contacts``: ``"paper"``, the paper's fixed cycle of five modes
    (its failures ``fall``, ``scuff``, ``contact_pull``, ``hyperextension``), or
    ``"unilateral"``, contacts and knee stops as unilateral constraints, the graph of
    modes above (its failures ``fall`` and ``slip``, and the transitions' statuses).
    ``ground_checks=True`` adds, on the paper's cycle, ``slip`` (friction ratio above
    ``p.mu`` at the stance foot or the held toe) and ``tip`` (centre of pressure off a
    flat stance foot: kl, hl, tl), off by default because the paper does not enforce
    them (and they cost compile time); under unilateral contacts both are part of the
    physics already (``slip`` is on, a centre of pressure off the sole is a release).
    ``laws``: ``((mode, (law names, ...)), ...)`` for the modes whose laws differ from
    the rule (:func:`law_choices`)."""
    laws = dict(laws)
    if contacts not in OPTIONS["contacts"]:
        raise ValueError(f"contacts must be one of {', '.join(OPTIONS['contacts'])}, got {contacts!r}")
    if contacts == "unilateral":
        return HybridModel(
            name="knees_feet_unilateral",
            domains=(),
            section=Section(SECTION, _embed, _project),
            skeleton=_skeleton(MODES_U),
            advance=advance_unilateral,
            weight=lambda p: jnp.sum(_masses(p)) * p.g,
            measures=Measures(_MEASURES_U, _measures_unilateral, tuple(FEASIBILITY_U)),
            modes=graph(laws),
        )
    return HybridModel(
        name="knees_feet" if not ground_checks else "knees_feet_ground",
        domains=(),
        section=Section(SECTION, _embed, _project),
        skeleton=skeleton,
        advance=advance,
        weight=lambda p: jnp.sum(_masses(p)) * p.g,
        measures=Measures(_MEASURES, _measures, tuple(FEASIBILITY)),
        modes=cycle(ground_checks, laws),
    )


MODEL = build()


def paper_initial_state():
    """The paper's initial condition in kl, ``(8,)``."""
    return jnp.asarray(PAPER_Q0 + PAPER_QD0, float)
