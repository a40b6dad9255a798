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
import jax.numpy as jnp

from ..control import Control, ControlledSymmetries
from ..hybrid import HybridModel, Mechanics, Section, impact_reset, mechanical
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

SINGLE_SUPPORT = mechanical(
    "ss",
    ("th_st", "th_sw"),
    Mechanics(LAGRANGIAN, joints=lambda q, p: jnp.stack([q[0], q[1] - q[0]])),
    guard=_heel_strike_guard,
    reset=heel_strike,
    control=Control((ControlledSymmetries(LAGRANGIAN),)),
    failures=(("fall", _fall),),
    max_duration=5.0,
)


def _embed(z, p):
    return jnp.stack([z[0], 2 * p.slope - z[0], z[1], z[2]])


MODEL = HybridModel(
    name="compass",
    ground_slope=lambda p: p.slope,
    domains=(SINGLE_SUPPORT,),
    section=Section(("th_st", "thd_st", "thd_sw"), _embed, lambda x, p: x[jnp.array([0, 2, 3])]),
    skeleton=lambda i, x, p: jnp.stack([jnp.zeros(2), _points(x[:2], p)[0], swing_foot(x[:2], p)]),
    advance=lambda info, p: swing_foot(info.x_exit[-1][:2], p),
    weight=lambda p: jnp.sum(_masses(p)) * p.g,
)
