"""The oriented graph of domains and its Poincare section.

jaxwalk's walkers are cycles ``d_0 -> d_1 -> ... -> d_{k-1} -> d_0`` (paper
section III). The Poincare section is the guard of the last domain of the cycle,
before its reset: one step starts there, applies that reset, flows through
``d_0 ... d_{k-1}`` and ends on the same guard.

A section point is given by its free coordinates ``z`` (``(s,)``, one fewer than
the state: the guard fixes the rest): ``embed(z, p) -> x`` and
``project(x, p) -> z``.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from .domain import Domain, DomainModes
from .modes import Modes


class Section(eqx.Module):
    coordinates: tuple[str, ...]
    embed: Callable  # (z, p) -> x of the last domain, on its guard
    project: Callable  # (x, p) -> z


class Measures(eqx.Module):
    """A model's own gait quantities, from the outputs sampled along a step:
    ``fn(samples, info, p) -> {name: scalar}`` with ``samples = {domain: (ts (n,),
    outputs of (n, ...))}`` (see :mod:`jaxwalk.analysis.sensitivity`).

    ``feasibility``: the gait quantities (measures, or failure margins
    ``margin_<failure>``) that say whether the gait is physically possible, each a
    margin (>= 0: feasible), each with a smooth version ``smooth_<name>`` among the
    measures (:func:`softmin` over the same samples, for optimising)."""

    docs: tuple = eqx.field(static=True, converter=lambda d: tuple(dict(d).items()))  # ((name, description), ...): hashable
    fn: Callable
    feasibility: tuple[str, ...] = eqx.field(static=True, default=())

    def __call__(self, samples, info, p):
        return self.fn(samples, info, p)


def softmin(x, tau):
    """A smooth minimum of the samples ``x`` ``(n,)`` at temperature ``tau`` (the
    units of ``x``): ``-tau log sum exp(-x / tau)``, within ``[min - tau log n,
    min]`` (at most ``min``: a constraint on it is conservative), differentiable
    everywhere, where the exact minimum's gradient jumps between samples. Written
    from the minimum ``m`` (``m - tau log sum exp(-(x - m) / tau)``, the sum at least
    1), it is at most ``min`` in floating point too (``logsumexp`` rounded one ulp
    above it); its derivative is the same softmax weights."""
    x = jnp.ravel(x)
    m = jax.lax.stop_gradient(jnp.min(x))
    m = jnp.where(jnp.isfinite(m), m, 0.0)  # infinite samples: the sum's own limits
    return m - tau * jnp.log(jnp.sum(jnp.exp(-(x - m) / tau)))


def _level(p):
    return 0.0


class HybridModel(eqx.Module):
    """A walker: its modes (a :class:`Modes` table, or a cycle of :class:`Domain` s,
    which :attr:`table` makes one), its section, and what plots need. ``weight(p)``
    (m g, for the cost of transport) and ``measures`` are optional."""

    name: str
    domains: tuple[Domain, ...]  # () where the walker has its own mode table
    section: Section
    skeleton: Callable  # (mode index, x, p) -> (k, 2) polyline, stance contact at 0
    advance: Callable  # (StepInfo of a step, p) -> (2,) new stance contact - old one
    weight: Callable | None = None  # p -> total weight m g [N]
    measures: Measures | None = None
    modes: Modes | None = None  # the walker's own mode table (else its domains')
    ground_slope: Callable = _level  # p -> the ground's slope [rad], descending towards +x (pictures)

    @property
    def table(self) -> Modes:
        """What the step map runs: ``modes``, or the domains as a :class:`DomainModes`."""
        return self.modes if self.modes is not None else DomainModes(self.domains)

    def slope(self, p) -> float:
        """The ground's slope under parameters ``p`` [rad] (0: level)."""
        return float(self.ground_slope(p))

    @property
    def domain_names(self) -> tuple[str, ...]:
        """The names of the modes (of a cycle: its domains, in order)."""
        return self.table.names

    def step_length(self, info, p):
        """Distance from the old stance contact to the new one over a step."""
        return jnp.linalg.norm(self.advance(info, p))
