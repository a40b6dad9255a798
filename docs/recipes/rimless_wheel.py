"""A rimless wheel (McGeer 1990), the recipe "add a model": one file, nothing else.

A point mass at the hub of ``2 pi / (2 alpha)`` massless spokes of length ``l``
rolls down a slope ``slope``. ``theta`` is the stance spoke's angle from the
vertical, positive towards the walking direction (+x, downhill). A step runs from
``theta = slope - alpha`` (just after the previous impact) to the guard
``theta = slope + alpha``, where the next spoke strikes the slope: a plastic
impact about the new contact keeps the hub's angular momentum there,
``thetad+ = cos(2 alpha) thetad-``, and the new stance spoke is at
``theta - 2 alpha``. The section is the guard: ``z = (thetad,)``.

Its gait is known in closed form (energy over a step, then the impact): the
pre-impact rate ``w`` of the fixed point and the step map's one eigenvalue are

    w^2 = 4 (g / l) sin(slope) sin(alpha) / (1 - cos(2 alpha)^2),    dP/dz = cos(2 alpha)^2.

Use it from a config: ``model = "rimless_wheel.py"`` (a path relative to the config).
"""

import equinox as eqx
import jax.numpy as jnp

from jaxwalk.hybrid import Domain, HybridModel, Section
from jaxwalk.params import gravity, length, param, small_angle


class Params(eqx.Module):
    alpha: float = param(0.3, "half the angle between spokes [rad]", lo=0.0, hi=1.5)
    slope: float = small_angle(0.1, "ground slope, descending towards +x [rad]")
    l: float = length(1.0, "spoke length [m]")
    g: float = gravity()


GUESS = {"thetad": 1.5}


def _spoke(theta):
    return jnp.stack([jnp.sin(theta), jnp.cos(theta)])  # contact -> hub, unit length


ROLL = Domain(
    name="roll",
    coordinates=("theta",),
    vector_field=lambda t, x, entry, p: jnp.stack([x[1], p.g / p.l * jnp.sin(x[0])]),
    guard=lambda t, x, entry, p: p.slope + p.alpha - x[0],  # > 0 until the next spoke strikes
    reset=lambda x, p: jnp.stack([x[0] - 2 * p.alpha, jnp.cos(2 * p.alpha) * x[1]]),
    failures=(("fall", lambda t, x, entry, p: x[1]),),  # rolled back: the rate changed sign
)

MODEL = HybridModel(
    name="rimless_wheel",
    ground_slope=lambda p: p.slope,
    domains=(ROLL,),
    section=Section(("thetad",), lambda z, p: jnp.stack([p.slope + p.alpha, z[0]]), lambda x, p: x[1:]),
    skeleton=lambda i, x, p: jnp.stack([jnp.zeros(2), p.l * _spoke(x[0]),
                                        p.l * (_spoke(x[0]) - _spoke(x[0] - 2 * p.alpha))]),
    advance=lambda info, p: p.l * (_spoke(info.x_exit[-1][0]) - _spoke(info.x_exit[-1][0] - 2 * p.alpha)),
)
