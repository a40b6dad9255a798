"""A domain of a hybrid system (paper Definition 1): its vector field, its guard,
the reset along its outgoing edge and the failures that end it early.

Every function takes ``(t, x, entry, p)``: time, state ``x = (q, qd)`` of shape
``(2n,)``, the domain's :class:`Entry` (entry time ``t0``, entry state ``x0`` and
whatever the domain remembers from its entry, e.g. ``lambda_0``), and the
parameter pytree ``p``. Guards and failures are real-valued (so event times are
differentiable): positive inside the domain, crossing zero downwards on exit.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import numpy as np
import jax.numpy as jnp
from jaxtyping import Array, PyTree

from ..status import OK
from .constraints import Mechanics
from .modes import Modes


class Entry(eqx.Module):
    t0: Array
    x0: Array
    memory: PyTree = None


def _no_memory(t0, x0, p):
    return None


def _no_outputs(t, x, entry, p):
    return {}


class Domain(eqx.Module):
    """A domain given by its functions (final). :func:`mechanical` builds the
    Lagrangian ones."""

    name: str
    coordinates: tuple[str, ...]
    vector_field: Callable  # (t, x, entry, p) -> (2n,)
    guard: Callable  # (t, x, entry, p) -> scalar
    reset: Callable  # (x, p) -> state of the next domain
    failures: tuple[tuple[str, Callable], ...] = ()  # (status name, fn > 0 while fine)
    enter: Callable = _no_memory  # (t0, x0, p) -> memory
    outputs: Callable = _no_outputs  # (t, x, entry, p) -> dict of diagnostics
    max_duration: float = 10.0
    reset_status: Callable | None = None  # (x, p) -> status code of the reset (OK, or why it cannot be)

    def entry(self, t0: Array, x0: Array, p) -> Entry:
        return Entry(t0, x0, self.enter(t0, x0, p))


def split(x: Array) -> tuple[Array, Array]:
    n = x.shape[0] // 2
    return x[:n], x[n:]


_SOLVES: dict = {}  # (id(mechanics), id(control)) -> (mechanics, control, solve)


def closed_loop(mechanics: Mechanics, control=None) -> Callable:
    """``(t, x, entry, p) -> (dyn, u, qdd, lambda)``: a Lagrangian domain's
    equations of motion under its control (``None``: passive). The one place the
    closed loop is solved; guards that are multipliers call it too.

    One jitted function per ``(mechanics, control)`` pair, whoever asks: the vector
    field, the guard, the failures and the outputs of a domain call the same one,
    so each transformation of a step traces it once, not at every call site (an
    RK stage, an event condition, its root find ...). XLA inlines it (the zoo's
    steps and Jacobians, and the biped's unrolled step, came out bitwise the same).
    An eager call with ``p`` or ``entry`` holding Python floats compiles once per
    value (they are static to ``eqx.filter_jit``); jaxwalk's are arrays."""
    key = (id(mechanics), id(control))
    if key not in _SOLVES:  # the pair is kept with it, so that its ids stay its own

        @eqx.filter_jit
        def jitted(t, x, entry, p):
            q, qd = split(x)
            dyn = mechanics.at(q, qd, p)
            u = jnp.zeros(dyn.B.shape[1]) if control is None else control(t, dyn, entry, p)
            qdd, lam = dyn.accelerations(u)
            return dyn, u, qdd, lam

        # t as an array: a Python float would be static, one compile per time
        _SOLVES[key] = (mechanics, control, lambda t, x, entry, p: jitted(jnp.asarray(t, float), x, entry, p))
    return _SOLVES[key][2]


def mechanical(
    name: str,
    coordinates: tuple[str, ...],
    mechanics: Mechanics,
    guard: Callable,
    reset: Callable,
    control=None,
    failures: tuple = (),
    max_duration: float = 10.0,
    diagnostics: Callable | None = None,
    enter: Callable | None = None,
) -> Domain:
    """A domain whose flow is a Lagrangian system under a control law.

    ``guard`` and failures take ``(t, x, entry, p)``; ``control`` is ``None``
    (passive) or a :class:`jaxwalk.control.Control` (its laws' sum).
    ``diagnostics``, if given, is ``(t, x, entry, p, dyn, u, qdd, lam) -> dict``;
    its entries are added to the domain's outputs (e.g. ground reactions).
    ``enter``, if given, is ``(t0, x0, p) -> memory``, what the domain remembers from
    its entry (``entry.memory``: e.g. a law's ``lambda_0``).
    """

    solve = closed_loop(mechanics, control)

    def vector_field(t, x, entry, p):
        qdd = solve(t, x, entry, p)[2]
        return jnp.concatenate([x[x.shape[0] // 2 :], qdd])

    def outputs(t, x, entry, p):
        dyn, u, qdd, lam = solve(t, x, entry, p)
        q, qd = split(x)
        out = {
            "u": u,
            "lambda": lam,
            "energy": mechanics.lagrangian.energy(q, qd, p),
            "power": u @ (dyn.B.T @ qd),
            "joint_power": u * (dyn.B.T @ qd),  # per input: torque x joint rate
        }
        if diagnostics is not None:
            out.update(diagnostics(t, x, entry, p, dyn, u, qdd, lam))
        return out

    return Domain(name, coordinates, vector_field, guard, reset, tuple(failures), enter or _no_memory, outputs,
                  max_duration)


def _branches(fs, d, *args):
    """``fs[d](*args)``: the one function itself where there is one, else
    ``lax.switch`` (under ``vmap`` with a batched ``d``: every branch, selected)."""
    if len(fs) == 1:
        return fs[0](*args)
    return jax.lax.switch(d, fs, *args)


class DomainModes(Modes):
    """A cycle of :class:`Domain` s as a mode table (final): what a model given by its
    domains (the zoo's, a model file's) runs on. Mode ``d`` is domain ``d``; its one
    edge is the domain's guard, its transition the domain's reset into the next
    domain (the section is the last domain's guard). The entry memory is ``(t0, x0
    padded, the domain's own memory flattened and padded)``. Outputs are padded to
    the largest shape of each entry over the domains (zeros where a domain has
    none)."""

    domains: tuple[Domain, ...] = eqx.field(static=True)

    names = property(lambda self: tuple(d.name for d in self.domains))
    coordinates = property(lambda self: tuple(d.coordinates for d in self.domains))
    dims = property(lambda self: tuple(len(d.coordinates) for d in self.domains))
    edges = ("guard",)
    failures = property(lambda self: tuple(dict.fromkeys(n for d in self.domains for n, _ in d.failures)))
    max_duration = property(lambda self: tuple(d.max_duration for d in self.domains))
    section = property(lambda self: (len(self.domains) - 1, 0))
    cycle = True
    max_visits = property(lambda self: len(self.domains))

    def mode_failures(self, d: int) -> tuple[str, ...]:
        return tuple(n for n, _ in self.domains[d].failures)

    def _memories(self, p):
        """Each domain's own entry memory's structure (traced abstractly), and the
        length of the longest flattened."""
        t, x = jnp.zeros(()), jnp.zeros(2 * self.size)
        shapes = [jax.eval_shape(lambda i=i: self.domains[i].enter(t, self.unpad(x, i), p))
                  for i in range(len(self.domains))]
        return shapes, max([0] + [sum(int(np.prod(l.shape)) for l in jax.tree_util.tree_leaves(s)) for s in shapes])

    def _entry(self, i, memory, p):
        t0, x0, flat = memory
        shape = self._memories(p)[0][i]
        leaves, treedef = jax.tree_util.tree_flatten(shape)
        out, at = [], 0
        for leaf in leaves:
            k = int(np.prod(leaf.shape))
            out.append(flat[at:at + k].reshape(leaf.shape))
            at += k
        return Entry(t0, self.unpad(x0, i), jax.tree_util.tree_unflatten(treedef, out))

    def _conditions(self, i, t, x, memory, p):
        dom, entry, xi = self.domains[i], self._entry(i, memory, p), self.unpad(x, i)
        own = dict(dom.failures)
        fails = [own[n](t, xi, entry, p) if n in own else jnp.ones(()) for n in self.failures]
        return jnp.stack([dom.guard(t, xi, entry, p)]), jnp.stack(fails) if fails else jnp.zeros(0)

    def enter(self, d, t0, x0, p):
        t0 = jnp.asarray(t0, float)
        size = self._memories(p)[1]

        def branch(i):
            def f(t0, x0, p):
                own = jax.tree_util.tree_leaves(self.domains[i].enter(t0, self.unpad(x0, i), p))
                flat = jnp.concatenate([jnp.ravel(jnp.asarray(v, float)) for v in own] + [jnp.zeros(size)])[:size]
                memory = (t0, x0, flat)
                return memory, self._conditions(i, t0, x0, memory, p)
            return f

        return _branches([branch(i) for i in range(len(self.domains))], d, t0, x0, p)

    def vector_field(self, d, t, x, memory, p):
        def branch(i):
            return lambda t, x, memory, p: self.pad(
                self.domains[i].vector_field(t, self.unpad(x, i), self._entry(i, memory, p), p), i)

        return _branches([branch(i) for i in range(len(self.domains))], d, t, x, memory, p)

    def conditions(self, d, t, x, memory, p):
        fs = [lambda t, x, m, p, i=i: self._conditions(i, t, x, m, p) for i in range(len(self.domains))]
        return _branches(fs, d, t, x, memory, p)

    def transition(self, d, e, t, x, p):
        k = len(self.domains)

        def branch(i):
            def f(x, p):
                dom, xi = self.domains[i], self.unpad(x, i)
                code = jnp.asarray(OK) if dom.reset_status is None else jnp.asarray(dom.reset_status(xi, p))
                return self.pad(dom.reset(xi, p), (i + 1) % k), code
            return f

        x1, code = _branches([branch(i) for i in range(k)], d, x, p)
        return (jnp.asarray(d) + 1) % k, x1, code

    def _own(self, i, t, x, memory, p):
        return self.domains[i].outputs(t, self.unpad(x, i), self._entry(i, memory, p), p)

    def _shapes(self, i, p) -> dict:
        """Domain ``i``'s outputs' shapes (traced abstractly)."""
        def own():
            t, x = jnp.zeros(()), jnp.zeros(2 * self.size)
            return self._own(i, t, x, (t, x, jnp.zeros(self._memories(p)[1])), p)

        return {k: v.shape for k, v in jax.eval_shape(own).items()}

    def outputs(self, d, t, x, memory, p):
        union = {}
        for i in range(len(self.domains)):
            for k, shape in self._shapes(i, p).items():
                union[k] = max(union.get(k, shape), shape)

        def branch(i):
            def f(t, x, memory, p):
                out = self._own(i, t, x, memory, p)
                return {k: _padded(out.get(k), shape) for k, shape in union.items()}
            return f

        return _branches([branch(i) for i in range(len(self.domains))], d, t, x, memory, p)

    def own_outputs(self, d: int, out: dict, p) -> dict:
        shapes = self._shapes(d, p)
        return {k: v[..., : shapes[k][0]] if shapes[k] else v for k, v in out.items() if k in shapes}


def _padded(v, shape):
    """``v`` zero-padded to ``shape`` (``()`` or ``(m,)``); zeros where ``v`` is None."""
    if v is None:
        return jnp.zeros(shape)
    v = jnp.asarray(v, float)
    return v if v.shape == shape else jnp.concatenate([v, jnp.zeros((shape[0] - v.shape[0],))])
