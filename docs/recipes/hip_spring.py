"""The recipe "add a control law": one class, used by a model file, nothing else.

``HipSpring`` is a torsion spring at the compass gait's hip, ``u_hip = -k (phi -
phi0)`` with ``phi = th_sw - th_st`` the angle between the legs: the law is a
callable ``law(t, dyn, entry, p) -> u`` of the domain's inputs (here the
compass's two joints: stance ankle, hip), reading its gains from the parameter
pytree by name, so that ``k`` is data (changing it never recompiles) and can be
differentiated. The model below is the compass of :mod:`jaxwalk.models.compass`
with the spring added to its domain's laws; with ``hip_k = 0`` it is that compass.

Use it from a config: ``model = "hip_spring.py"`` (a path relative to the config).
"""

import equinox as eqx
import jax.numpy as jnp

from jaxwalk.control import AbstractLaw, Control, ControlledSymmetries
from jaxwalk.hybrid import HybridModel, Mechanics, mechanical
from jaxwalk.models import compass
from jaxwalk.params import param


class HipSpring(AbstractLaw):
    """``u = (0, -k (phi - phi0))``: a spring between the legs (``k``, ``phi0``: the
    names of the gains in the parameter pytree)."""

    k: str = eqx.field(static=True, default="hip_k")
    phi0: str = eqx.field(static=True, default="hip_rest")

    def __call__(self, t, dyn, entry, p):
        phi = dyn.q[1] - dyn.q[0]
        return jnp.stack([0.0, -getattr(p, self.k) * (phi - getattr(p, self.phi0))])


class Params(compass.Params):
    hip_k: float = param(0.0, "hip spring stiffness [N m/rad]", lo=0.0, hi=1e3, open_lo=False)
    hip_rest: float = param(0.0, "hip spring rest angle, swing - stance leg [rad]", lo=-1.0, hi=1.0)


GUESS = compass.GUESS
_stance = compass.MODEL.domains[0]

SINGLE_SUPPORT = mechanical(
    "ss",
    _stance.coordinates,
    Mechanics(compass.LAGRANGIAN, joints=lambda q, p: jnp.stack([q[0], q[1] - q[0]])),
    guard=_stance.guard,
    reset=_stance.reset,
    control=Control((ControlledSymmetries(compass.LAGRANGIAN), HipSpring())),
    failures=_stance.failures,
    max_duration=_stance.max_duration,
)

MODEL = eqx.tree_at(lambda m: (m.name, m.domains), compass.MODEL, ("compass_hip_spring", (SINGLE_SUPPORT,)))
