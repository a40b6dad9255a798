"""Biped with locking knees and feet (the paper: "2D Bipedal Walking with Knees and
Feet: A Hybrid Control Approach"). What the paper leaves open is fixed here.

Frame: x forward, y up, ground y = 0. Angles are absolute from the upward
vertical, positive clockwise; leg links point ankle -> knee -> hip on both legs;
a foot at angle ``thf`` has forward axis ``d = -e(thf)`` (heel -> toe) and up axis
``n = e(thf + pi/2)``; flat is ``thf = -pi/2``.

One kinematic chain serves every domain: six link angles
``a = (sf, sc, sth, nst, nsc, nsf)`` (stance foot, stance calf, stance thigh,
swing thigh, swing calf, swing foot) and a *root*, the stance-foot point placed at
the origin (``"heel"`` or ``"toe"``). Each domain is a map from its coordinates to
``a`` (a locked knee copies one angle to thigh and calf; a flat stance foot is
``sf = -pi/2``) plus its root:

======  ===============================  ======  ==========================
domain  coordinates                      root    enforced constraint
======  ===============================  ======  ==========================
kl      (th_st, th_nst, th_nsc, th_nsf)  heel    none (stance foot flat)
hl      (th_sf, th_st, th_nst, th_nsf)   toe     stance heel height
hs      (th_sf, th_st, th_nst, th_nsf)   toe     none
ts      (th_sf, th_st, th_nst, th_nsc,   heel    swing toe (x, y)
         th_nsf)
tl      (th_st, th_nst, th_nsc, th_nsf)  heel    swing toe (x, y)
======  ===============================  ======  ==========================

Guards: kl knee-lock ``th_nsc - th_nst``; hl ``lambda_heel``; hs swing heel
height; ts stance toe height; tl ``lambda_toe_y``. Resets: kl plastic knee
impact (``E = dh/dq``) then drop ``th_nsc``, add ``th_sf = -pi/2, thd_sf = 0``;
hl identity; hs embed ``iota_hs`` (the back knee unlocks), impact of the swing
heel in the 5-coordinate model rooted at the back toe, leg swap ``J = antidiag``;
ts impact ``E = d(stance toe y, swing toe x, swing toe y)/dq`` then drop
``th_sf``; tl identity.

Inputs (torques at relative joints, in this order where they exist): stance
ankle ``calf - foot``, hip ``swing thigh - stance thigh``, swing knee
``calf - thigh``, swing ankle ``calf - foot``. Control per domain (paper section
V) from :mod:`jaxwalk.control`: kl spring-damper + controlled symmetries +
scuffing prevention; hl spring-damper + controlled symmetries on
``(th_st, th_nst, th_nsf)`` + lambda-zeroing (stance ankle, ``lambda_heel``);
hs spring-damper + lambda-zeroing (stance ankle, virtual ``lambda_heel``,
``lambda_0 = 0``); ts spring-damper + lambda-zeroing (swing ankle,
``lambda_toe_y``); tl spring-damper + partial controlled symmetries (first 3
coordinates) + lambda-zeroing (swing ankle, ``lambda_toe_y``).

The lambda law in domain X drives its multiplier along ``lambda_0 - a_X (t - t0) -
b_X (s - s0)``, ``s`` the hip's forward position over the domain's stance root and
``s0`` its value at entry. ``b_X = 0`` (the default) is the paper's ramp in time;
``a_X = 0`` with ``b_X != 0`` is the time-independent law (no clock: the
multiplier guards of hl and tl fire when the hip has moved ``lambda_0 / b_X``).
A config chooses per domain by the two rates.

The spring-dampers act at both ankles with one rest angle ``theta0`` (the paper's);
``dtheta0_stance`` (default 0) shifts the stance ankle's alone, a design variable
for the stance-ankle torque that the foot must hold.

Ground reactions (diagnostic outputs, and failures): the total ground force on
the robot is ``sum m_i (a_i + g y)`` and its moment about the origin
``sum r_i x m_i (a_i + g y)`` (point masses, no link inertia); subtracting the
enforced constraint forces (swing toe in ts, tl) leaves the stance foot's
reaction, whose centre of pressure on ``y = 0`` is ``moment / normal``.

Failures (every domain): ``fall`` (hip below ``fall_height * l``), ``scuff`` (a
free toe or heel below the ground), ``contact_pull`` (the stance foot's total
normal force, and in ts the held toe's, below zero); ``hyperextension`` (ts, tl:
swing knee past straight; it unlocks straight at heel strike, so its margin, the
least sample after entry, reads the knee's bending rate at unlock times ts's
duration / (n - 1)). ``build(ground_checks=True)`` adds ``slip`` and
``tip`` (centre of pressure off a flat stance foot in kl, hl, tl; in hl this is
the pinned toe having to pull).

``MODEL.domains = (hl, hs, ts, tl, kl)``: the Poincare section is kl's knee-lock
guard, ``z = (th_st, th_nst, th_nsf, thd_st, thd_nst, thd_nsc, thd_nsf)``
(``th_nsc = th_nst`` there). :func:`advance` (new stance heel - old one) reads
the heel-strike state from the step's ``StepInfo``.

``MODEL.modes`` (:class:`Cycle`) is the same robot once more, as one mode table
over the six link angles (:mod:`jaxwalk.hybrid.modes`): what the step map runs.
The per-domain definitions above are its readable specification, and
``tests/test_modes.py`` holds the two equal.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import linalg
from ..control import (
    Control,
    ControlledSymmetries,
    LambdaZeroing,
    PartialControlledSymmetries,
    ScuffingPrevention,
    SpringDamper,
)
from ..hybrid import (HybridModel, Measures, Mechanics, Modes, Section, coordinate_map, impact_reset,
                      mechanical, plastic_impact, softmin)
from ..hybrid.domain import closed_loop, split
from ..mechanics import PointMasses, point_mass_terms, point_velocity_derivative, unit
from ..params import fall_height, gravity, mass, param, small_angle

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
    mu: float = param(0.8, "friction coefficient (the 'slip' failure of build(ground_checks=True))", lo=0.0, hi=10.0)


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


def chain(a, root: str, p) -> dict:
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


FLAT_FOOT = ("kl", "hl", "tl")  # the domains whose stance sole lies on the ground (hl: held by the heel row)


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
    )


DOMAINS = {name: _domain(name) for name in ("kl", "hl", "hs", "ts", "tl")}
ORDER = ("hl", "hs", "ts", "tl", "kl")

# ---------------------------------------------------------------- section, plots


def _embed(z, p):
    return jnp.stack([z[0], z[1], z[1], z[2], z[3], z[4], z[5], z[6]])


def _project(x, p):
    return x[jnp.array([0, 1, 3, 4, 5, 6, 7])]


def skeleton(i, x, p):
    """Stick figure of domain ``ORDER[i]`` at ``x``: a (12, 2) polyline (stance foot
    triangle, stance leg, swing leg, swing foot triangle); the stance root at 0."""
    name = ORDER[i]
    pts = frame(name, split(x)[0], p)
    keys = ("s_toe", "s_heel", "s_ankle", "s_toe", "s_ankle", "s_knee", "hip",
            "ns_knee", "ns_ankle", "ns_heel", "ns_toe", "ns_ankle")
    return jnp.stack([pts[k] for k in keys])


def advance(info, p):
    """New stance heel - old stance heel over one step, ``(2,)``, from its
    ``StepInfo``: the swing heel at heel-strike (hs exit, rooted at the stance toe)
    plus the stance foot length (the stance foot was flat, heel at 0, until hl).
    Zero if the step did not run through hs (an ``approach`` started after it)."""
    j = ORDER.index("hs") - info.first
    if j < 0:
        return jnp.zeros(2)
    heel = frame("hs", split(info.x_exit[j])[0], p)["ns_heel"]
    return heel + jnp.stack([p.r_h + p.r_t, jnp.zeros(())])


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
    # the feasibility margins' samples; the failure margins' without each domain's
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


# ---------------------------------------------------------------- the cycle as data
#
# The same robot as the domains above, as one table over the six link angles: a
# row per domain (in ORDER) says which coordinate each link angle copies (-1: the
# flat foot, -pi/2), the stance root, which contact rows are held, which control
# laws act and on what, the guard, the failures and the reset. One closed loop
# serves every domain, so a step is one small program (jaxwalk.hybrid.modes).

_N = 5  # coordinates of the largest domain (ts)
_KL_ANGLES, _HL_ANGLES = (-1, 0, 0, 1, 2, 3), (0, 1, 1, 2, 2, 3)
_TS_ANGLES, _HSI_ANGLES = (0, 1, 1, 2, 3, 4), (0, 1, 2, 3, 3, 4)  # hsi: the heel-strike impact model
# contact rows: stance heel height (hl), swing toe x, y (ts, tl)
# control: controlled symmetries on coordinates CS_C with inputs CS_I (its first
#   CS_K entries); inputs (stance ankle, hip, knee, swing ankle) in every domain
# guards: 0 knee-lock, 1 lambda_heel, 2 swing heel height, 3 stance toe height, 4 lambda_toe_y
# scuff points: swing toe, swing heel, stance heel
# impact rows kappa: knee, swing heel x, y, stance toe y, swing toe x, y
_ROWS = {
    #      angles     heel  dim held       cs_c          cs_i          cs_k scuff lz_on lz_rows  lz_c lz_j rate  zero  guard points  cp_toe tip
    "hl": (_HL_ANGLES, False, 4, (1, 0, 0), (1, 2, 3, 0), (0, 1, 3, 2), 3, False, True, (1, 0, 0), 0, 0, "a_hl", False, 1, (1, 1, 0), False, True),
    "hs": (_HL_ANGLES, False, 4, (0, 0, 0), (0, 1, 2, 3), (0, 1, 2, 3), 0, False, True, (1, 0, 0), 0, 0, "a_hs", True, 2, (1, 0, 1), False, False),
    "ts": (_TS_ANGLES, True, 5, (0, 1, 1), (0, 1, 2, 3), (0, 1, 2, 3), 0, False, True, (0, 1, 1), 2, 3, "a_ts", False, 3, (0, 1, 0), True, False),
    "tl": (_KL_ANGLES, True, 4, (0, 1, 1), (0, 1, 2, 3), (0, 1, 2, 3), 3, False, True, (0, 1, 1), 2, 3, "a_tl", False, 4, (0, 1, 0), False, True),
    "kl": (_KL_ANGLES, True, 4, (0, 0, 0), (0, 1, 2, 3), (0, 1, 2, 3), 4, True, False, (0, 0, 0), 0, 0, None, False, 0, (1, 1, 0), False, True),
}
# resets out of each domain: embed (coordinate each impact-model coordinate copies),
# the impact model's angles and root, kappa rows, project (-1: flat foot, -2: none)
_RESETS = {
    "hl": ((0, 1, 2, 3, 4), _HL_ANGLES, False, (0,) * 6, (0, 1, 2, 3, -2)),
    "hs": ((0, 1, 1, 2, 3), _HSI_ANGLES, False, (0, 1, 1, 0, 0, 0), (4, 3, 2, 1, 0)),
    "ts": ((0, 1, 2, 3, 4), _TS_ANGLES, True, (0, 0, 0, 1, 1, 1), (1, 2, 3, 4, -2)),
    "tl": ((0, 1, 2, 3, 4), _KL_ANGLES, True, (0,) * 6, (0, 1, 2, 3, -2)),
    "kl": ((0, 1, 2, 3, 4), _KL_ANGLES, True, (1, 0, 0, 0, 0, 0), (-1, 0, 1, 3, -2)),
}
_FAILURES = ("fall", "scuff", "contact_pull", "hyperextension", "slip", "tip")


def _take(v, idx, fill):
    """``v[idx]`` where ``idx >= 0``; ``fill(idx)`` elsewhere (exact copies)."""
    return jnp.where(idx >= 0, v[jnp.maximum(idx, 0)], fill(idx))


def _angles_of(idx, q):
    """The link angles of coordinates ``q`` ``(n,)``: ``a_i = q[idx_i]``, or the flat
    foot ``-pi/2`` where ``idx_i = -1`` (a one-hot product: exact, and cheaper
    than a gather with a traced ``idx``)."""
    S = idx[:, None] == jnp.arange(q.shape[0])[None, :]
    return jnp.sum(jnp.where(S, q[None, :], 0.0), axis=1) + jnp.where(idx == -1, -HALF_PI, 0.0)


def _table(ground_checks: bool) -> dict:
    """The rows of ``_ROWS`` and ``_RESETS`` in ``ORDER``, as arrays (one per column)."""
    (ang, heel, dim, held, cs_c, cs_i, cs_k, scuff, lz_on, lz_rows, lz_c, lz_j, _, zero, guard,
     points, cp_toe, tip) = zip(*(_ROWS[n] for n in ORDER))
    embed, r_ang, r_heel, kappa, project = zip(*(_RESETS[n] for n in ORDER))
    r_dim = [max(a) + 1 for a in r_ang]
    failing = [(True, True, True, n in ("ts", "tl"), ground_checks, ground_checks and t)
               for n, t in zip(ORDER, tip)]
    a = lambda v, dtype=None: np.asarray(v, dtype).tolist()  # hashable once made tuples (cycle)
    first = lambda ks, n: [[i < k for i in range(n)] for k in ks]
    B = [np.asarray(jax.jacfwd(lambda q: _rel(_angles_of(jnp.asarray(g), q)))(jnp.zeros(_N))).T for g in ang]
    # eq. 12 as one constant matrix per domain: u[cs_i] = B[cs_c, cs_i]^-1 dN[cs_c]
    cs_gain, cs_shift = np.zeros((len(ORDER), 4, _N)), np.zeros((len(ORDER), _N))
    for n, (b, c, i, k) in enumerate(zip(B, cs_c, cs_i, cs_k)):
        cs_gain[n][np.ix_(i[:k], c[:k])] = np.linalg.inv(b[np.ix_(c[:k], i[:k])])
        cs_shift[n][list(c[:k])] = 1.0
    onehot = lambda idx, n: np.eye(n)[list(idx)]
    return dict(B=a(np.stack(B)), cs_gain=a(cs_gain), cs_shift=a(cs_shift), lz_e=a(onehot(lz_j, 4)),
                lz_sel=a(onehot(lz_c, 3)), guard_sel=a(onehot(guard, 5)), rate_sel=a(np.eye(len(ORDER))),
        angles=a(ang), heel=a(heel), active=a(first(dim, _N)), held=a(held, bool), scuff=a(scuff),
        lz_on=a(lz_on), lz_rows=a(lz_rows, bool), lz_zero=a(zero), guard=a(guard), points=a(points, bool),
        cp_toe=a(cp_toe), failing=a(failing), embed=a(embed), r_angles=a(r_ang), r_heel=a(r_heel),
        r_active=a(first(r_dim, _N)), kappa=a(kappa, bool), project=a(project),
    )


def _rel(a):
    """(stance ankle, hip, knee, swing ankle) relative angles of the link angles."""
    return jnp.stack([a[1] - a[0], a[3] - a[2], a[4] - a[3], a[4] - a[5]])


def _lagrangian(angles, heel):
    return PointMasses(lambda q, p: chain(_angles_of(angles, q), heel, p)["masses"], _masses, lambda p: p.g)


def _flat_or_zero(i):
    return jnp.where(i == -1, -HALF_PI, 0.0)


_SWING_TOE = ("swing_toe_normal", "swing_toe_friction")
_OWN = ("heel_normal", "virtual_heel") + _SWING_TOE  # outputs of some domains only


def _traced(d, t):
    """The domain index and the time as arrays: through ``eqx.filter_jit`` a Python
    int or float would be static, and every new one would compile the table again."""
    return jnp.asarray(d), jnp.asarray(t, float)


class Cycle(Modes):
    """The biped's five domains (``ORDER``) as one mode table: the equations of
    ``DOMAINS`` and ``RESETS`` (a test holds them equal), written once over the
    padded coordinates. ``memory`` is ``(t0, lambda_0, s0)`` of the domain's entry
    (``s0``: the lambda law's phase, the hip's forward position, at entry).

    The closed loop and the methods built on it are each one ``eqx.filter_jit``
    function: inside a step they are traced once per transformation (primal,
    jvp, vmap) and lowered as one function called from every site, not re-traced
    at each of them (the step's trace 6.2 -> 2.4 s, its ``jacfwd`` 25 -> 4.5 s; the
    answers are bitwise the same; XLA inlines them again, so compile time is not
    changed). The public methods take the domain index and the time as arrays
    (a Python ``int`` or ``float`` is turned into one first), so calling them for
    another domain or time does not compile them again."""

    table: tuple = eqx.field(static=True)  # ((column, nested tuple with a row per domain), ...)
    rates: tuple = eqx.field(static=True)
    phase_rates: tuple = eqx.field(static=True)
    dims: tuple[int, ...] = eqx.field(static=True)
    failures: tuple[str, ...] = eqx.field(static=True)
    max_duration: float = eqx.field(static=True, default=2.0)

    def row(self, d) -> dict:
        """Domain ``d``'s row: ``{column: array}``."""
        return {k: jnp.asarray(v)[d] for k, v in self.table}

    @eqx.filter_jit
    def _terms(self, d, x, p) -> dict:
        """Domain ``d``'s mechanics and its base laws' input at ``x``. One Jacobian
        of every mass and contact point gives ``M, C qd, N`` (as :class:`PointMasses`)
        and the contact rows ``A, Adot qd``; ``M^-1 A^T`` serves every multiplier."""
        r = self.row(d)
        q, qd = split(x)

        def points(q_, p_=p):  # (14 + 3,): the masses, then stance heel y, swing toe x, y
            f = chain(_angles_of(r["angles"], q_), r["heel"], p_)
            return jnp.concatenate([f["masses"].reshape(-1), f["s_heel"][1:2], f["ns_toe"]])

        J = jax.jacfwd(points)(q)
        Jdqd = point_velocity_derivative(points, q, qd, p)
        M, Cqd, N, extras = point_mass_terms(J[:14], Jdqd[:14], _masses(p), p.g)
        M = M + jnp.diag(jnp.where(r["active"], 0.0, 1.0))
        h = Cqd + N
        A, a, B = J[14:], Jdqd[14:], r["B"]
        Minv = linalg.spd_solve(M, jnp.concatenate([A.T, h[:, None], B], axis=1))  # one solve
        # the base laws, summed in the order of CONTROLS: spring-damper at both
        # ankles, (partial) controlled symmetries (B's block is constant: its
        # inverse is in the table), scuffing prevention
        rest = p.theta0 + jnp.stack([p.dtheta0_stance, 0.0, 0.0, 0.0])
        sd = -p.k * (_rel(_angles_of(r["angles"], q)) - rest) - p.c * (B.T @ qd)
        u = jnp.stack([sd[0], jnp.zeros(()), jnp.zeros(()), sd[3]])
        Js = jax.jacfwd(points)(q + p.gamma * r["cs_shift"])[:14]
        N_shifted = point_mass_terms(Js, jnp.zeros(14), _masses(p), p.g)[2]
        u = u + r["cs_gain"] @ (N - N_shifted)
        pts = chain(_angles_of(r["angles"], q), r["heel"], p)
        h_toe = jnp.where(r["scuff"], pts["ns_toe"][1], 0.0)
        scuff = jnp.where(r["scuff"], SCUFF_SIGN * p.alpha * jnp.exp(-p.rho * h_toe), 0.0)
        u = u + jnp.stack([jnp.zeros(())] * 3 + [scuff])
        return dict(r=r, q=q, qd=qd, pts=pts, A=A, a=a, B=B, u=u, extras=extras,
                    MinvAT=Minv[:, :3], Minvh=Minv[:, 3], MinvB=Minv[:, 4:])

    @staticmethod
    def _multipliers(T, fs, rows):
        """Multipliers of the contact rows ``rows`` alone (the others read 0) for the
        generalised forces ``M fs``, ``fs = M^-1 f`` of shape ``(n, k)``, with the
        ``Adot qd`` term in column ``j`` times ``use_a[j]``: :func:`~jaxwalk.hybrid.multiplier`."""
        f, use_a = fs
        w = jnp.where(rows, 1.0, 0.0)
        G = w[:, None] * (T["A"] @ T["MinvAT"]) * w[None, :] + jnp.diag(1.0 - w)
        rhs = w[:, None] * (T["A"] @ f - T["a"][:, None] * use_a[None, :])
        return linalg.spd_solve(G, rhs)

    @eqx.filter_jit
    def _closed_loop(self, d, t, x, memory, p):
        return self._loop(self._terms(d, x, p), t, memory, p)

    def _loop(self, T, t, memory, p):
        """The closed loop on the mechanics ``T`` of :meth:`_terms`: ``(T, u, qdd, lambda)``."""
        r, u = T["r"], T["u"]
        # lambda-zeroing (eq. 14): one more input at lz_j, so that the multiplier
        # follows lambda_0 - a (t - t0) - b (x_hip - x_hip0); its gain s = d lambda / d u_j
        e = r["lz_e"]
        f_u = T["Minvh"] - T["MinvB"] @ u  # M^-1 (h - B u)
        lz = self._multipliers(T, (jnp.stack([f_u, -T["MinvB"] @ e], 1), jnp.array([1.0, 0.0])), r["lz_rows"])
        lam_u, s = r["lz_sel"] @ lz
        rate, b = (jnp.stack([jnp.zeros(()) if n is None else getattr(p, n) for n in names]) @ r["rate_sel"]
                   for names in (self.rates, self.phase_rates))
        ref = memory[1] - rate * (t - memory[0]) - b * (T["pts"]["hip"][0] - memory[2])
        v = (ref - lam_u) / jnp.where(r["lz_on"], s, 1.0)
        v = jnp.where(r["lz_on"], p.lambda_zeroing * v, 0.0)
        u = u + v * e
        f = f_u - v * (T["MinvB"] @ e)
        lam = self._multipliers(T, (f[:, None], jnp.ones(1)), r["held"])[:, 0]
        qdd = -f + T["MinvAT"] @ lam  # M^-1 (B u - h + A^T lambda), A's free rows are 0 in lam
        return T, u, qdd, lam

    def _lz0(self, T):
        r = T["r"]
        f_u = T["Minvh"] - T["MinvB"] @ T["u"]
        return r["lz_sel"] @ self._multipliers(T, (f_u[:, None], jnp.ones(1)), r["lz_rows"])[:, 0]

    def enter(self, d, t0, x0, p):
        return self._enter(*_traced(d, t0), x0, p)

    @eqx.filter_jit
    def _enter(self, d, t0, x0, p):
        # one evaluation of the mechanics for the memory and the entry conditions
        T = self._terms(d, x0, p)
        lam0 = jnp.where(T["r"]["lz_on"] & ~T["r"]["lz_zero"], self._lz0(T), 0.0)
        memory = jnp.stack([jnp.asarray(t0, float), lam0, T["pts"]["hip"][0]])
        return memory, self._conditions(*self._loop(T, t0, memory, p), p)

    def vector_field(self, d, t, x, memory, p):
        return jnp.concatenate([split(x)[1], self._closed_loop(*_traced(d, t), x, memory, p)[2]])

    def conditions(self, d, t, x, memory, p):
        return self._conditions_at(*_traced(d, t), x, memory, p)

    @eqx.filter_jit
    def _conditions_at(self, d, t, x, memory, p):
        return self._conditions(*self._closed_loop(d, t, x, memory, p), p)

    @staticmethod
    def _stance_reaction(T, qdd, lam, p):
        """``(force (2,), moment about the origin, toe force (2,))``: the ground's on
        the stance foot (as :func:`reactions`: all ground force less the held swing
        toe's, 0 where it is free), from the point masses' momentum balance."""
        J, Jdqd, m = T["extras"]
        f = m.reshape(-1, 2) * ((J @ qdd + Jdqd).reshape(-1, 2) + jnp.stack([0.0, p.g]))
        toe = lam[1:]
        return f.sum(0) - toe, _cross(T["pts"]["masses"], f).sum() - _cross(T["pts"]["ns_toe"], toe), toe

    def _conditions(self, T, u, qdd, lam, p):
        r, pts = T["r"], T["pts"]
        a = _angles_of(r["angles"], T["q"])
        knee = a[4] - a[3]
        guard = jnp.stack([knee, lam[0], pts["ns_heel"][1], pts["s_toe"][1], lam[2]]) @ r["guard_sel"]
        F, Mst, toe = self._stance_reaction(T, qdd, lam, p)
        heights = jnp.stack([pts["ns_toe"][1], pts["ns_heel"][1], pts["s_heel"][1]])
        held_toe = r["held"][2]
        values = jnp.stack([
            pts["hip"][1] - p.fall_height * p.l,
            jnp.min(jnp.where(r["points"], heights, jnp.inf)),
            jnp.where(r["cp_toe"], jnp.minimum(F[1], toe[1]), F[1]),
            knee,
            jnp.where(held_toe, jnp.minimum(p.mu * F[1] - jnp.abs(F[0]), p.mu * toe[1] - jnp.abs(toe[0])),
                      p.mu * F[1] - jnp.abs(F[0])),
            jnp.minimum(Mst - pts["s_heel"][0] * F[1], pts["s_toe"][0] * F[1] - Mst) / p.l,
        ])[: len(self.failures)]
        return guard, jnp.where(r["failing"][: len(self.failures)], values, 1.0)

    def reset(self, d, x, p):
        return self._reset(jnp.asarray(d), x, p)

    def outputs(self, d, t, x, memory, p):
        return self._outputs(*_traced(d, t), x, memory, p)

    @eqx.filter_jit
    def _outputs(self, d, t, x, memory, p):
        # the domains' outputs (jaxwalk.hybrid.domain, _diagnostics), written once
        T, u, qdd, lam = self._closed_loop(d, t, x, memory, p)
        r, pts, qd = T["r"], T["pts"], T["qd"]
        J, _, m = T["extras"]
        masses = m[::2]
        F, moment, toe = self._stance_reaction(T, qdd, lam, p)
        heel = lam[0]  # 0 where free
        rates = T["B"].T @ qd
        v = (J @ qd).reshape(-1, 2)
        f_final = T["Minvh"] - T["MinvB"] @ u  # the lambda law's multiplier at the input applied
        virtual = r["lz_sel"] @ self._multipliers(T, (f_final[:, None], jnp.ones(1)), r["lz_rows"])[:, 0]
        return {
            "u": u, "lambda": lam, "power": u @ rates, "joint_power": u * rates,
            "energy": 0.5 * jnp.sum(masses * jnp.sum(v**2, axis=-1)) + p.g * jnp.sum(masses * pts["masses"][:, 1]),
            "stance_normal": F[1], "stance_friction": jnp.abs(F[0]) / F[1],
            "stance_cop": moment / F[1] - pts["s_heel"][0],
            "foot_flat": jnp.asarray([float(n in FLAT_FOOT) for n in ORDER])[d],
            "sole_length": p.r_h + p.r_t, "friction_limit": p.mu, "point_normal": F[1] - heel,
            "hip_height": pts["hip"][1], "swing_toe_height": pts["ns_toe"][1],
            "swing_heel_height": pts["ns_heel"][1], "heel_normal": heel, "virtual_heel": virtual,
            "swing_toe_normal": toe[1], "swing_toe_friction": jnp.abs(toe[0]) / toe[1],
        }

    def own_outputs(self, d: int, out):
        name = ORDER[d]
        inputs = np.asarray([_JOINT_NAMES["kl"].index(j) for j in _JOINT_NAMES[name]])  # kl: every input
        held = np.flatnonzero(_ROWS[name][3])  # the contact rows the domain holds: its multipliers
        own = {"hl": ("heel_normal",), "hs": ("virtual_heel",), "ts": _SWING_TOE, "tl": _SWING_TOE}.get(name, ())
        mine = {k: v for k, v in out.items() if k not in _OWN or k in own}
        return {**mine, "u": out["u"][..., inputs], "joint_power": out["joint_power"][..., inputs],
                "lambda": out["lambda"][..., held]}

    @eqx.filter_jit
    def _reset(self, d, x, p):
        r = self.row(d)
        q, qd = split(x)
        zero = lambda i: jnp.zeros(i.shape)
        qe, qde = _take(q, r["embed"], zero), _take(qd, r["embed"], zero)

        def kappa(q_):
            f, a = chain(_angles_of(r["r_angles"], q_), r["r_heel"], p), _angles_of(r["r_angles"], q_)
            return jnp.concatenate([(a[4] - a[3])[None], f["ns_heel"], f["s_toe"][1:2], f["ns_toe"]])

        M = _lagrangian(r["r_angles"], r["r_heel"]).mass_matrix(qe, p)
        M = M + jnp.diag(jnp.where(r["r_active"], 0.0, 1.0))
        qde = plastic_impact(M, jax.jacfwd(kappa)(qe), qde, r["kappa"])
        return jnp.concatenate([_take(qe, r["project"], _flat_or_zero), _take(qde, r["project"], zero)])


def _tuples(v):
    return tuple(_tuples(e) for e in v) if isinstance(v, list) else v


def cycle(ground_checks: bool = False) -> Cycle:
    """The mode table of :func:`build`'s walker."""
    table = tuple((k, _tuples(v)) for k, v in _table(ground_checks).items())
    rates = tuple(_ROWS[n][12] for n in ORDER)
    return Cycle(table, rates, tuple(PHASE_RATES.get(n) for n in ORDER), tuple(_ROWS[n][2] for n in ORDER),
                 _FAILURES if ground_checks else _FAILURES[:4])


def build(ground_checks: bool = False) -> HybridModel:
    """The walker. ``ground_checks=True`` adds the failures ``slip`` (friction ratio
    above ``p.mu`` at the stance foot or the held toe) and ``tip`` (centre of
    pressure off a flat stance foot: kl, hl, tl) to every domain; they are off by
    default because the paper does not enforce them (and they cost compile time).
    ``fall``, ``scuff``, ``contact_pull`` and ``hyperextension`` are always on."""
    domains = DOMAINS if not ground_checks else {n: _domain(n, True) for n in DOMAINS}
    return HybridModel(
        name="knees_feet" if not ground_checks else "knees_feet_ground",
        domains=tuple(domains[n] for n in ORDER),
        section=Section(SECTION, _embed, _project),
        skeleton=skeleton,
        advance=advance,
        weight=lambda p: jnp.sum(_masses(p)) * p.g,
        measures=Measures(_MEASURES, _measures, tuple(FEASIBILITY)),
        modes=cycle(ground_checks),
    )


MODEL = build()


def paper_initial_state():
    """The paper's initial condition in kl, ``(8,)``."""
    return jnp.asarray(PAPER_Q0 + PAPER_QD0, float)
