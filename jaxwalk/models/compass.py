"""Compass gait (Goswami, Thuilot, Espiau 1996; Spong & Bullo 2005).

Two straight legs with a point mass each (``a`` above the foot, ``b`` below the
hip) and a hip mass, point feet; one domain (single support) ending in
heel-strike, a plastic impact of the swing foot with the free-base model
(the old stance foot leaves the ground without an impulse), then the leg swap.

Coordinates: absolute angles from the upward vertical, positive towards +x,
legs pointing foot -> hip: ``(th_st, th_sw)``. The ground is a slope of angle
``slope`` descending towards +x. Inputs (used by controlled symmetries on flat
ground): stance "ankle" (leg against the world) and hip.

Heel-strike guard: ``2 slope - th_st - th_sw`` falls to 0 (legs symmetric about
the slope normal, swing leg in front; the mid-stance crossing goes upwards and is
ignored, as in the literature). Section: that guard; ``z = (th_st, thd_st, thd_sw)``.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from ..control import Control, ControlledSymmetries
from ..hybrid import HybridModel, Mechanics, Section, closed_loop, impact_reset, mechanical
from ..status import CODE, OK
from ..mechanics import PointMasses, unit
from ..params import fall_height, gravity, length, mass, param, small_angle


class Params(eqx.Module):
    hip_mass: float = mass(10.0, "hip mass mH [kg]")
    leg_mass: float = mass(5.0, "mass m of each leg [kg]")
    a: float = length(0.5, "leg mass distance above the foot [m]")
    b: float = length(0.5, "leg mass distance below the hip [m]")
    slope: float = small_angle(0.0523598775598, "ground slope, descending towards +x [rad]")
    gamma: float = param(0.0, "controlled-symmetries shift gamma [rad] (0: passive)", lo=-0.5, hi=0.5, open_lo=False)
    g: float = gravity()
    fall_height: float = fall_height()
    mu: float = param(0.8, "friction coefficient (contacts = unilateral: the slip failure)", lo=0.0, hi=10.0)


GUESS = {"th_st": 0.32, "thd_st": 1.5, "thd_sw": 1.8}


def _points(q, p):
    """Hip, stance-leg mass, swing-leg mass; stance foot at the origin. (3, 2)"""
    l = p.a + p.b
    hip = l * unit(q[0])
    return jnp.stack([hip, p.a * unit(q[0]), hip - p.b * unit(q[1])])


def swing_foot(q, p):
    return (p.a + p.b) * (unit(q[0]) - unit(q[1]))


def _normal(p):
    return unit(p.slope)  # slope normal


_masses = lambda p: jnp.stack([p.hip_mass, p.leg_mass, p.leg_mass])
_gravity = lambda p: p.g
LAGRANGIAN = PointMasses(_points, _masses, _gravity)


def _floating(q, p):  # (x, y) of the stance foot, then the angles
    return _points(q[2:], p) + q[:2]


FLOATING = PointMasses(_floating, _masses, _gravity)


def _heel_strike_guard(t, x, entry, p):
    return 2 * p.slope - x[0] - x[1]


def _fall(t, x, entry, p):
    l = p.a + p.b
    return _normal(p) @ _points(x[:2], p)[0] - p.fall_height * l


heel_strike = impact_reset(
    FLOATING,
    kappa=lambda q, p: q[:2] + swing_foot(q[2:], p),
    embed=lambda q, p: jnp.concatenate([jnp.zeros(2), q]),
    project=lambda q, p: q[jnp.array([3, 2])],
)

SINGLE_SUPPORT_MECHANICS = Mechanics(LAGRANGIAN, joints=lambda q, p: jnp.stack([q[0], q[1] - q[0]]))
SINGLE_SUPPORT_CONTROL = Control((ControlledSymmetries(LAGRANGIAN),))
SINGLE_SUPPORT = mechanical(
    "ss",
    ("th_st", "th_sw"),
    SINGLE_SUPPORT_MECHANICS,
    guard=_heel_strike_guard,
    reset=heel_strike,
    control=SINGLE_SUPPORT_CONTROL,
    failures=(("fall", _fall),),
    max_duration=5.0,
)


def _embed(z, p):
    return jnp.stack([z[0], 2 * p.slope - z[0], z[1], z[2]])


# ---------------------------------------------------------------- unilateral contacts
#
# contacts = "unilateral": the point feet are unilateral contacts. The model declares
# one mode (single support), so the stance foot's normal force falling to 0 is a set
# it does not declare, and a friction ratio above mu is slip; at heel strike the new
# foot's impulse must push (within the friction cone) and the old foot must leave the
# ground. Where none of that happens the walk is the paper's, step for step.

_solve = closed_loop(SINGLE_SUPPORT_MECHANICS, SINGLE_SUPPORT_CONTROL)


def _ground(t, x, entry, p):
    """The ground's force on the stance foot, ``(normal, tangential)`` to the slope."""
    dyn, _, qdd, _ = _solve(t, x, entry, p)
    J, Jdqd, m = dyn.extras
    F = (m.reshape(-1, 2) * ((J @ qdd + Jdqd).reshape(-1, 2) + jnp.stack([0.0, p.g]))).sum(0)
    return F @ _normal(p), F @ jnp.stack([_normal(p)[1], -_normal(p)[0]])


def _released(t, x, entry, p):
    return _ground(t, x, entry, p)[0]


def _slip(t, x, entry, p):
    n, f = _ground(t, x, entry, p)
    return p.mu * n - jnp.abs(f)


def _heel_strike_status(x, p):
    """The heel strike's consistency: the new foot's impulse pushes within the friction
    cone, and the old foot leaves the ground (its velocity along the slope normal)."""
    q, qd_before, qd_after = heel_strike.impact(x, p)
    E = jax.jacfwd(lambda q_: q_[:2] + swing_foot(q_[2:], p))(q)
    impulse = jnp.linalg.solve(E @ E.T, E @ (FLOATING.mass_matrix(q, p) @ (qd_after - qd_before)))
    n = _normal(p)
    normal, tangential = impulse @ n, impulse @ jnp.stack([n[1], -n[0]])
    tol = 1e-9
    code = jnp.where(qd_after[:2] @ n < -tol, CODE["inconsistent"], OK)
    code = jnp.where(normal < -tol, CODE["inconsistent"], code)
    return jnp.where((code == OK) & (jnp.abs(tangential) > p.mu * normal + tol), CODE["slip"], code)


def build(contacts: str = "paper") -> HybridModel:
    """The compass; ``contacts = "unilateral"``: its feet as unilateral contacts (above)."""
    if contacts == "paper":
        return MODEL
    domain = eqx.tree_at(lambda d: (d.failures, d.reset_status), SINGLE_SUPPORT,
                         (SINGLE_SUPPORT.failures + (("undeclared", _released), ("slip", _slip)),
                          _heel_strike_status), is_leaf=lambda v: v is None)
    return eqx.tree_at(lambda m: (m.name, m.domains), MODEL, ("compass_unilateral", (domain,)))


OPTIONS = {"contacts": ("paper", "unilateral")}

MODEL = HybridModel(
    name="compass",
    ground_slope=lambda p: p.slope,
    domains=(SINGLE_SUPPORT,),
    section=Section(("th_st", "thd_st", "thd_sw"), _embed, lambda x, p: x[jnp.array([0, 2, 3])]),
    skeleton=lambda i, x, p: jnp.stack([jnp.zeros(2), _points(x[:2], p)[0], swing_foot(x[:2], p)]),
    advance=lambda info, p: swing_foot(info.x_exit[-1][:2], p),
    weight=lambda p: jnp.sum(_masses(p)) * p.g,
)
