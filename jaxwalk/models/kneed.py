"""Kneed walker with point feet (Chen 2007; Ames, Sinnott, Wendel 2009 — the
paper's refs [3], [4]).

Domains: ``unlocked`` (swing knee free; ``(th_st, th_th, th_sh)``: stance leg,
swing thigh, swing shank) ends at knee-lock ``th_sh - th_th = 0`` with a plastic
knee impact (stance foot pinned, ``E = dh/dq``), then the shank angle is dropped;
``locked`` (``(th_st, th_sw)``) ends at heel-strike with a plastic impact of the
swing foot in the free-base model with both knees locked, the leg swap, and the
trailing knee unlocking (its thigh and shank take the old stance leg's angle and
rate) — Chen's convention. Angles are absolute from the upward vertical, positive
towards +x, links pointing foot -> knee -> hip. Ground: a slope descending to +x.

Section: the heel-strike guard ``2 slope - th_st - th_sw = 0`` of ``locked``;
``z = (th_st, thd_st, thd_sw)``.
"""

import equinox as eqx
import jax.numpy as jnp

from ..control import Control, ControlledSymmetries
from ..hybrid import HybridModel, Mechanics, Section, impact_reset, mechanical
from ..mechanics import PointMasses, unit
from ..params import fall_height, gravity, length, mass, param, small_angle


class Params(eqx.Module):
    hip_mass: float = mass(0.5, "hip mass [kg]")
    thigh_mass: float = mass(0.5, "thigh mass [kg]")
    shank_mass: float = mass(0.05, "shank mass [kg]")
    a1: float = length(0.375, "shank mass distance above the foot [m]")
    b1: float = length(0.125, "shank mass distance below the knee [m]")
    a2: float = length(0.175, "thigh mass distance above the knee [m]")
    b2: float = length(0.325, "thigh mass distance below the hip [m]")
    slope: float = small_angle(0.05, "ground slope, descending towards +x [rad]")
    gamma: float = param(0.0, "controlled-symmetries shift gamma [rad] (0: passive)", lo=-0.5, hi=0.5, open_lo=False)
    g: float = gravity()
    fall_height: float = fall_height()


GUESS = {"th_st": 0.29, "thd_st": 1.5, "thd_sw": 2.0}


def _lengths(p):
    return p.a1 + p.b1, p.a2 + p.b2  # shank, thigh


def _points(q, p):
    """Hip, stance shank, stance thigh, swing thigh, swing shank masses and the swing
    foot, for unlocked coordinates ``(th_st, th_th, th_sh)``; stance foot at 0. (6, 2)"""
    ls, lt = _lengths(p)
    hip = (ls + lt) * unit(q[0])
    knee = hip - lt * unit(q[1])
    foot = knee - ls * unit(q[2])
    return jnp.stack(
        [hip, p.a1 * unit(q[0]), (ls + p.a2) * unit(q[0]), hip - p.b2 * unit(q[1]),
         knee - p.b1 * unit(q[2]), foot]
    )


_masses = lambda p: jnp.stack([p.hip_mass, p.shank_mass, p.thigh_mass, p.thigh_mass, p.shank_mass, 0.0])
_gravity = lambda p: p.g
_lock = lambda q: jnp.stack([q[0], q[1], q[1]])  # locked -> unlocked coordinates
UNLOCKED = PointMasses(_points, _masses, _gravity)
LOCKED = PointMasses(lambda q, p: _points(_lock(q), p), _masses, _gravity)
FLOATING = PointMasses(lambda q, p: _points(_lock(q[2:]), p) + q[:2], _masses, _gravity)


def _height(point, p):
    return unit(p.slope) @ point  # above the slope, along its normal


def _fall(t, x, entry, p):
    ls, lt = _lengths(p)
    n = x.shape[0] // 2
    return _height(_points(_lock(x[:2]) if n == 2 else x[:3], p)[0], p) - p.fall_height * (ls + lt)


def _knee_angle(t, x, entry, p):
    return x[2] - x[1]


def _scuff(t, x, entry, p):
    return _height(_points(x[:3], p)[5], p)


knee_lock = impact_reset(UNLOCKED, kappa=lambda q, p: q[2:3] - q[1:2], project=lambda q, p: q[:2])

_heel_strike_impact = impact_reset(
    FLOATING,
    kappa=lambda q, p: q[:2] + _points(_lock(q[2:]), p)[5],
    embed=lambda q, p: jnp.concatenate([jnp.zeros(2), q]),
    project=lambda q, p: jnp.stack([q[3], q[2], q[2]]),  # swap, trailing knee unlocks
)

UNLOCKED_DOMAIN = mechanical(
    "unlocked",
    ("th_st", "th_th", "th_sh"),
    Mechanics(UNLOCKED, joints=lambda q, p: jnp.stack([q[0], q[1] - q[0], q[2] - q[1]])),
    guard=_knee_angle,
    reset=knee_lock,
    control=Control((ControlledSymmetries(UNLOCKED),)),
    # The knee must flex after it unlocks: a knee angle that goes negative without
    # first coming back down through zero (knee-lock) is hyperextension.
    failures=(("fall", _fall), ("scuff", _scuff), ("hyperextension", _knee_angle)),
    max_duration=5.0,
)

LOCKED_DOMAIN = mechanical(
    "locked",
    ("th_st", "th_sw"),
    Mechanics(LOCKED, joints=lambda q, p: jnp.stack([q[0], q[1] - q[0]])),
    guard=lambda t, x, entry, p: 2 * p.slope - x[0] - x[1],
    reset=_heel_strike_impact,
    control=Control((ControlledSymmetries(LOCKED),)),
    failures=(("fall", _fall),),
    max_duration=5.0,
)


def _foot(x, p):
    n = x.shape[0] // 2
    return _points(_lock(x[:2]) if n == 2 else x[:3], p)[5]


def _skeleton(i, x, p):
    q = _lock(x[:2]) if i == 1 else x[:3]
    ls, lt = _lengths(p)
    pts = _points(q, p)
    knee = pts[0] - lt * unit(q[1])
    return jnp.stack([jnp.zeros(2), pts[0], knee, pts[5]])


MODEL = HybridModel(
    name="kneed",
    ground_slope=lambda p: p.slope,
    domains=(UNLOCKED_DOMAIN, LOCKED_DOMAIN),
    section=Section(
        ("th_st", "thd_st", "thd_sw"),
        lambda z, p: jnp.stack([z[0], 2 * p.slope - z[0], z[1], z[2]]),
        lambda x, p: x[jnp.array([0, 2, 3])],
    ),
    skeleton=_skeleton,
    advance=lambda info, p: _foot(info.x_exit[-1][jnp.array([0, 1, 3, 4])], p),  # the locked domain's state, unpadded
    weight=lambda p: jnp.sum(_masses(p)) * p.g,
)
