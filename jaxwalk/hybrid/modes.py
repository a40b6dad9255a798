"""A walker's modes as data: one vector field, one set of conditions and one
transition, each indexed by the mode (a row of the model's mode table).

A :class:`Modes` is what :func:`jaxwalk.simulate.step` integrates: the step is one
loop over *visits* around a single ``diffeqsolve``, each visit a flow in one mode
that ends where one of the mode's *edges* crosses zero; the edge's transition
names the next mode and the state it starts from. So the dynamics are traced into
the program once per use site, whatever the number of modes, and batched lanes may
take different sequences (the mode is data).

Two kinds of table:

- a *cycle* (``cycle = True``): modes ``0 -> 1 -> ... -> k-1``, one edge each, the
  section on the last mode's edge (the paper's five domains, the zoo's);
- a *graph*: every mode has the same ``edges`` (e.g. one per unilateral contact,
  read as a force where it is active and as a gap where it is not); which mode
  follows is the transition's answer, and a step is at most ``max_visits`` visits.

Every state is *padded* to the largest mode: ``x = (q, qd)``, ``(2n,)`` with
``n = max(dims)``; mode ``d`` uses the first ``dims[d]`` coordinates and its
padding stays exactly zero (nothing forces it).

Arguments common to every method: ``d`` the mode's index (a traced integer), ``t``
the time, ``x`` the padded state, ``memory`` what the mode remembers from its
entry (an array), ``p`` the parameter pytree.
"""

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array


class Modes(eqx.Module):
    """The mode table of a walker (abstract).

    ``names``, ``coordinates`` and ``dims``: each mode's name, coordinate names and
    their number; ``edges``: the names of the edge conditions (one per mode in a
    cycle); ``failures``: the union of the failure names of every mode, in the order
    in which they are checked (the first one violated names the failure);
    ``max_duration``: time limit of a visit; ``section``: ``(mode, edge)`` whose
    crossing is the Poincare section (a step ends there, before its transition);
    ``max_visits``: the visits a step may make (a cycle: ``len(names)``)."""

    names: eqx.AbstractVar[tuple[str, ...]]
    coordinates: eqx.AbstractVar[tuple[tuple[str, ...], ...]]
    dims: eqx.AbstractVar[tuple[int, ...]]
    edges: eqx.AbstractVar[tuple[str, ...]]
    failures: eqx.AbstractVar[tuple[str, ...]]
    max_duration: eqx.AbstractVar[float]
    section: eqx.AbstractVar[tuple[int, int]]
    cycle: eqx.AbstractVar[bool]
    max_visits: eqx.AbstractVar[int]

    @abc.abstractmethod
    def enter(self, d, t0, x0: Array, p) -> tuple[Array, tuple[Array, Array]]:
        """``(memory, conditions)`` at the entry ``(t0, x0)`` of mode ``d``: what it
        remembers (e.g. lambda-zeroing's ``t0`` and ``lambda_0``), and
        :meth:`conditions` there (one evaluation of the dynamics serves both)."""

    @abc.abstractmethod
    def vector_field(self, d, t, x: Array, memory: Array, p) -> Array:
        """``dx/dt``, ``(2n,)``: the closed-loop flow of mode ``d``."""

    @abc.abstractmethod
    def conditions(self, d, t, x: Array, memory: Array, p) -> tuple[Array, Array]:
        """``(edges (E,), failures (F,))`` of mode ``d``, real-valued, positive inside
        the mode; an edge or a failure that does not belong to ``d`` reads 1."""

    def field_and_conditions(self, d, t, x: Array, memory: Array, p) -> tuple[Array, tuple[Array, Array]]:
        """:meth:`vector_field` and :meth:`conditions` at one state (a table whose two
        read one closed loop evaluates it once for both)."""
        return self.vector_field(d, t, x, memory, p), self.conditions(d, t, x, memory, p)

    @abc.abstractmethod
    def transition(self, d, e, t, x: Array, p) -> tuple[Array, Array, Array]:
        """``(d', x', status)``: where edge ``e`` of mode ``d``, crossed at ``(t,
        x)``, leads: the next mode, its padded entry state (after any impact) and
        a status code (``OK``, or the failure that ends the step there)."""

    def start(self, x: Array, p) -> tuple[Array, Array, Array]:
        """``(d, x', status)``: where a step starts from the section state ``x`` (the
        section mode's padded state on the section's edge): that edge's transition."""
        d, e = self.section
        return self.transition(d, e, jnp.zeros(()), x, p)

    @abc.abstractmethod
    def outputs(self, d, t, x: Array, memory: Array, p) -> dict:
        """Mode ``d``'s outputs, every mode's entries in every mode, with the same
        shapes in each (so that they ``vmap`` over the modes)."""

    @abc.abstractmethod
    def own_outputs(self, d: int, out: dict, p) -> dict:
        """Mode ``d``'s own outputs (``d`` static), from :meth:`outputs` ``out`` (at the
        parameters ``p``)."""

    @abc.abstractmethod
    def mode_failures(self, d: int) -> tuple[str, ...]:
        """The failures mode ``d`` checks (``d`` static), a subset of ``failures``."""

    def limit(self, d):
        """Mode ``d``'s time limit (``max_duration``: one for all, or one per mode)."""
        m = self.max_duration
        return jnp.asarray(m)[d] if isinstance(m, tuple) else m

    @property
    def size(self) -> int:
        return max(self.dims)

    def pad(self, x: Array, d: int) -> Array:
        """Mode ``d``'s state ``(2 dims[d],)`` -> padded ``(2n,)`` (``d`` static)."""
        k, z = self.dims[d], jnp.zeros(self.size - self.dims[d], x.dtype)
        return jnp.concatenate([x[:k], z, x[k:], z])

    def unpad(self, x: Array, d: int) -> Array:
        """Padded ``(2n,)`` -> mode ``d``'s state ``(2 dims[d],)`` (``d`` static)."""
        k, n = self.dims[d], self.size
        return jnp.concatenate([x[:k], x[n : n + k]])
