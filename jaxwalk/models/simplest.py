"""The simplest walking model (Garcia, Chatterjee, Ruina, Coleman 1998), scaled form.

A point-mass hip on massless legs with infinitesimal point-mass feet, in the limit
foot mass / hip mass -> 0, time scaled by sqrt(l/g). It is given by its own vector
field, not a Lagrangian (the limit has none):

    theta'' = sin(theta - gamma)
    phi''   = sin(phi) (theta'^2 - cos(theta - gamma)) + sin(theta - gamma)

``theta``: stance leg from the slope normal; ``phi``: angle between the legs
(Garcia's conventions). Heel-strike at ``phi - 2 theta = 0`` (the mid-stance
crossing is scuffing, ignored as in the paper), then

    theta+ = -theta-,  phi+ = -2 theta-,  theta'+ = cos(2 theta-) theta'-,
    phi'+ = cos(2 theta-) (1 - cos(2 theta-)) theta'-.

Section: the heel-strike guard; ``z = (theta, thetad, phid)``, ``phi = 2 theta``.
"""

import equinox as eqx
import jax.numpy as jnp

from ..hybrid import Domain, HybridModel, Section
from ..params import fall_height, small_angle


class Params(eqx.Module):
    slope: float = small_angle(0.009, "slope gamma [rad]")
    fall_height: float = fall_height()


GUESS = {"theta": -0.2, "thetad": -0.22, "phid": 0.0}


def _vector_field(t, x, entry, p):
    th, ph, thd, phd = x
    s = jnp.sin(th - p.slope)
    return jnp.stack([thd, phd, s, jnp.sin(ph) * (thd**2 - jnp.cos(th - p.slope)) + s])


def _reset(x, p):
    th, ph, thd, phd = x
    c = jnp.cos(2 * th)
    return jnp.stack([-th, -2 * th, c * thd, c * (1 - c) * thd])


def _guard(t, x, entry, p):
    return 2 * x[0] - x[1]


def _fall(t, x, entry, p):
    return jnp.cos(x[0]) - p.fall_height


STANCE = Domain(
    name="stance",
    coordinates=("theta", "phi"),
    vector_field=_vector_field,
    guard=_guard,
    reset=_reset,
    failures=(("fall", _fall),),
    outputs=lambda t, x, entry, p: {"stance_energy": 0.5 * x[2] ** 2 + jnp.cos(x[0] - p.slope)},
    max_duration=20.0,
)


def _feet(x):
    hip = jnp.stack([-jnp.sin(x[0]), jnp.cos(x[0])])
    th_sw = x[0] - x[1]
    return hip, hip - jnp.stack([-jnp.sin(th_sw), jnp.cos(th_sw)])


MODEL = HybridModel(
    name="simplest",
    ground_slope=lambda p: p.slope,
    domains=(STANCE,),
    section=Section(
        ("theta", "thetad", "phid"),
        lambda z, p: jnp.stack([z[0], 2 * z[0], z[1], z[2]]),
        lambda x, p: x[jnp.array([0, 2, 3])],
    ),
    skeleton=lambda i, x, p: jnp.stack([jnp.zeros(2), *_feet(x)]),
    advance=lambda info, p: _feet(info.x_exit[-1])[1],
)
