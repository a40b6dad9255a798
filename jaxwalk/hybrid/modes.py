"""A cycle's domains as data: one vector field, one set of conditions and one
reset, each indexed by the domain (a row of the model's mode table).

A :class:`Modes` is what :func:`jaxwalk.simulate.step` integrates when a model
has one: the step runs as one ``lax.fori_loop`` over the cycle's domains around a
single ``diffeqsolve``, so the dynamics are traced into the program once per use
site, not once per domain and use site (and once in all, per transformation,
where a table wraps them in ``eqx.filter_jit``, as the biped's does). Every state is *padded* to the largest
domain: ``x = (q, qd)``, ``(2n,)`` with ``n = max(dims)``; domain ``d`` uses the
first ``dims[d]`` coordinates and its padding stays exactly zero (its mass matrix
is the identity there, nothing forces it).

Arguments common to every method: ``d`` the domain's index in the cycle (a traced
integer, the same for every lane of a batch), ``t`` the time, ``x`` the padded
state, ``memory`` what the domain remembers from its entry (an array), ``p`` the
parameter pytree.
"""

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array


class Modes(eqx.Module):
    """The mode table of a cycle (abstract).

    ``dims``: coordinates of each domain; ``failures``: the union of the failure
    names of every domain, in the order in which they are checked (the first one
    violated names the failure); ``max_duration``: time limit of every domain."""

    dims: eqx.AbstractVar[tuple[int, ...]]
    failures: eqx.AbstractVar[tuple[str, ...]]
    max_duration: eqx.AbstractVar[float]

    @abc.abstractmethod
    def enter(self, d, t0, x0: Array, p) -> tuple[Array, tuple[Array, Array]]:
        """``(memory, conditions)`` at the entry ``(t0, x0)`` of domain ``d``: what it
        remembers (e.g. lambda-zeroing's ``t0`` and ``lambda_0``), and
        :meth:`conditions` there (one evaluation of the dynamics serves both)."""

    @abc.abstractmethod
    def vector_field(self, d, t, x: Array, memory: Array, p) -> Array:
        """``dx/dt``, ``(2n,)``: the closed-loop flow of domain ``d``."""

    @abc.abstractmethod
    def conditions(self, d, t, x: Array, memory: Array, p) -> tuple[Array, Array]:
        """``(guard (), failures (F,))`` of domain ``d``, real-valued, positive
        inside the domain; a failure that does not belong to ``d`` reads 1."""

    @abc.abstractmethod
    def reset(self, d, x: Array, p) -> Array:
        """The reset on the edge out of domain ``d``: padded state of ``d + 1``
        (of domain 0 for the last)."""

    @abc.abstractmethod
    def outputs(self, d, t, x: Array, memory: Array, p) -> dict:
        """Domain ``d``'s outputs (those of :attr:`jaxwalk.hybrid.Domain.outputs`),
        every domain's entries in every domain, with the same shapes in each (so
        that they ``vmap`` over the domains)."""

    @abc.abstractmethod
    def own_outputs(self, d: int, out: dict) -> dict:
        """Domain ``d``'s own outputs (``d`` static): the entries and shapes of its
        :attr:`jaxwalk.hybrid.Domain.outputs`, from :meth:`outputs` ``out``."""

    @property
    def size(self) -> int:
        return max(self.dims)

    def pad(self, x: Array, d: int) -> Array:
        """Domain ``d``'s state ``(2 dims[d],)`` -> padded ``(2n,)`` (``d`` static)."""
        k, z = self.dims[d], jnp.zeros(self.size - self.dims[d], x.dtype)
        return jnp.concatenate([x[:k], z, x[k:], z])

    def unpad(self, x: Array, d: int) -> Array:
        """Padded ``(2n,)`` -> domain ``d``'s state ``(2 dims[d],)`` (``d`` static)."""
        k, n = self.dims[d], self.size
        return jnp.concatenate([x[:k], x[n : n + k]])
