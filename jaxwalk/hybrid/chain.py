"""A planar chain of point masses with a contact root, compiled into a mode table.

A model declares its kinematics once, as a :class:`Chain`: ``points(angles, root,
p)`` gives every named point of the robot and its point masses for the link angles
``angles (A,)``, with the stance ``root`` at the origin; ``inputs(angles)`` the
actuated relative joint angles (linear in the link angles); ``rows`` the contact
coordinates a mode may hold with a multiplier (a point and an axis). Each
:class:`Mode` then declares its :class:`Chart` (which coordinate each link angle
copies, or the chain's fixed angle; which root), the rows it holds, its laws and
corrections (:mod:`jaxwalk.control`), the failures it checks, its own table columns
(what the model's conditions and outputs read) and, in a cycle, the
:class:`Impact` into the next mode.

:class:`ChainModes` compiles the modes into one table (final): one closed loop
serves every mode, whose row (its chart, its laws' array fields, its columns) is
data, so a step is one small program. The closed loop (eqs. 5-8, 11-15): one
Jacobian of every mass and row point gives ``M, C qd, N`` and the rows' ``A, Adot
qd``; one Cholesky solve gives ``M^-1 (A^T, h, B)``; the laws are summed, then the
corrections applied, then the held rows' multipliers and ``qdd`` follow.

A cycle's transitions are its declared impacts; a graph's (unilateral contacts) are
:mod:`jaxwalk.hybrid.contacts`'. The model supplies what is its own as functions
of the closed loop: ``conditions(dyn, u, qdd, lam, p) -> (edges (E,), failures
(F,))``, ``outputs(dyn, u, qdd, lam, p) -> dict`` and ``own_outputs(d, out)``.
"""

import dataclasses
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .. import linalg
from ..control import AbstractCorrection, AbstractLaw, multipliers
from ..mechanics import PointMasses, point_mass_terms, point_velocity_derivative
from ..status import OK
from .impact import plastic_impact
from .modes import Modes


class Chain(eqx.Module):
    """A robot's kinematics over link angles (see the module docstring)."""

    points: Callable  # (angles (A,), root, p) -> {name: (2,), "masses": (k, 2)}
    masses: Callable  # p -> (k,)
    gravity: Callable  # p -> g
    inputs: Callable  # angles (A,) -> (m,)
    rows: tuple[tuple[str, int], ...]  # (point, axis) of each row a mode may hold
    fixed: float = 0.0  # the angle of a link a chart fixes (the biped: a flat foot, -pi/2)


class Chart(eqx.Module):
    """A mode's coordinates: ``angles[i]`` is the coordinate link ``i`` copies (``-1``:
    the chain's fixed angle), ``root`` the chain's root (what ``points`` takes)."""

    coordinates: tuple[str, ...]
    angles: tuple[int, ...]
    root: bool


class Impact(eqx.Module):
    """A cycle's reset out of a mode (eqs. 9-10): ``embed`` (the source coordinate each
    impact-model coordinate copies), the impact model's ``chart``, ``rows`` (which of
    the model's impact conditions ``kappa`` take an impulse), ``project`` (the impact
    coordinate each next-mode coordinate copies; ``-1``: the fixed angle, ``-2``:
    none)."""

    embed: tuple[int, ...]
    chart: Chart
    rows: tuple[bool, ...]
    project: tuple[int, ...]


class Mode(eqx.Module):
    """A mode's declaration (see the module docstring). ``laws`` and ``corrections``:
    one instance per class the table uses (in the table's order), configured for
    this mode; ``columns``: the model's own per-mode values."""

    name: str
    chart: Chart
    held: tuple[bool, ...]
    laws: tuple[AbstractLaw, ...]
    corrections: tuple[AbstractCorrection, ...]
    failures: tuple[str, ...]
    columns: dict
    impact: Impact | None = None
    pushes: tuple = ()  # jaxwalk.control.Push, one per class and mass the table uses


class ChainState(eqx.Module):
    """A mode's equations of motion at one state, what its laws and the model's
    conditions read: ``M`` (padded, ``(n, n)``), ``h = C qd + N``, ``N``, ``B``
    ``(n, m)``, the rows' ``A`` ``(R, n)`` and ``a = Adot qd``, ``extras = (J, Jdot
    qd, m)`` of the point masses, ``points`` (every named point at ``q``),
    ``joints`` (the inputs' relative angles), ``M^-1 A^T``, ``M^-1 h``, ``M^-1 B``,
    ``gravity(q')`` (``N`` at another configuration) and the mode's table ``row``."""

    q: Array
    qd: Array
    M: Array
    h: Array
    N: Array
    B: Array
    A: Array
    a: Array
    extras: tuple
    points: dict
    joints: Array
    MinvAT: Array
    Minvh: Array
    MinvB: Array
    gravity: Callable
    row: dict
    applied: tuple = ()  # ((mass index, force (2,)), ...): the pushes on it


def angles_of(idx, q, fixed: float):
    """The link angles of coordinates ``q`` ``(n,)``: ``a_i = q[idx_i]``, or ``fixed``
    where ``idx_i = -1`` (a one-hot product: exact, and cheaper than a gather with a
    traced ``idx``)."""
    S = idx[:, None] == jnp.arange(q.shape[0])[None, :]
    return jnp.sum(jnp.where(S, q[None, :], 0.0), axis=1) + jnp.where(idx == -1, fixed, 0.0)


def _take(v, idx, fill):
    """``v[idx]`` where ``idx >= 0``; ``fill(idx)`` elsewhere (exact copies)."""
    return jnp.where(idx >= 0, v[jnp.maximum(idx, 0)], fill(idx))


def _rates(x, qdd):
    """``dx/dt`` ``(2n,)`` of the padded state ``x = (q, qd)``: ``(qd, qdd)``."""
    return jnp.concatenate([x[x.shape[0] // 2:], qdd])


def _traced(d, t):
    """The mode index and the time as arrays: through ``eqx.filter_jit`` a Python
    int or float would be static, and every new one would compile the table again.
    Neither weakly typed: an index that is a Python int at one call site and an
    array at another would be two traces of the same function (two programs)."""
    return jax.lax.convert_element_type(d, int), jax.lax.convert_element_type(t, float)


def _tuples(v):
    return tuple(_tuples(e) for e in v) if isinstance(v, list) else v


def _stacked(instances) -> tuple:
    """``(class, static fields, ((field, nested tuple with a mode axis), ...))`` of one
    law class's per-mode instances (equal static fields)."""
    cls, fields = type(instances[0]), instances[0].__dataclass_fields__
    arrays = [f for f in fields if not fields[f].metadata.get("static", False)
              and any(getattr(law, f) is not None for law in instances)]  # None everywhere: static
    static = {f: getattr(instances[0], f) for f in instances[0].__dataclass_fields__ if f not in arrays}
    for law in instances:
        if type(law) is not cls or any(getattr(law, f) != v for f, v in static.items()):
            raise ValueError(f"every mode's {cls.__name__} must share its static fields")
    cols = tuple((f, _tuples(np.stack([np.asarray(getattr(law, f)) for law in instances]).tolist()))
                 for f in arrays)
    return cls, tuple(static.items()), cols


def _rebuilt(stacked, d):
    cls, static, cols = stacked
    return cls(**{f: jnp.asarray(v)[d] for f, v in cols}, **dict(static))


class ChainModes(Modes):
    """The modes of a :class:`Chain` as one table (final; built by :func:`compile`)."""

    chain: Chain = eqx.field(static=True)
    table: tuple = eqx.field(static=True)  # ((column, nested tuple with a row per mode), ...)
    laws: tuple = eqx.field(static=True)  # _stacked of each law class, in order
    corrections: tuple = eqx.field(static=True)
    pushes: tuple = eqx.field(static=True)
    names: tuple[str, ...] = eqx.field(static=True)
    coordinates: tuple[tuple[str, ...], ...] = eqx.field(static=True)
    dims: tuple[int, ...] = eqx.field(static=True)
    edges: tuple[str, ...] = eqx.field(static=True)
    failures: tuple[str, ...] = eqx.field(static=True)
    owned: tuple[tuple[str, ...], ...] = eqx.field(static=True)
    section: tuple[int, int] = eqx.field(static=True)
    cycle: bool = eqx.field(static=True)
    max_visits: int = eqx.field(static=True)
    hooks: tuple = eqx.field(static=True)  # (conditions, outputs, own_outputs, kappa, start, transition)
    max_duration: float = eqx.field(static=True, default=2.0)

    def row(self, d) -> dict:
        """Mode ``d``'s row: ``{column: array}``."""
        return {k: jnp.asarray(v)[d] for k, v in self.table}

    def mode_failures(self, d: int) -> tuple[str, ...]:
        return self.owned[d]

    # -------------------------------------------------------------- the closed loop

    def _points_of(self, r, p):
        """``q -> (2k + R,)``: the masses' positions, then the rows' coordinates."""
        chain = self.chain

        pieces = []  # consecutive rows of one point: one slice
        for pt, ax in chain.rows:
            if pieces and pieces[-1][0] == pt and pieces[-1][2] == ax:
                pieces[-1][2] = ax + 1
            else:
                pieces.append([pt, ax, ax + 1])

        def points(q_, p_=p):
            f = chain.points(angles_of(r["angles"], q_, chain.fixed), r["root"], p_)
            return jnp.concatenate([f["masses"].reshape(-1)] +
                                   [f[pt] if (lo, hi) == (0, 2) else f[pt][lo:hi] for pt, lo, hi in pieces])

        return points

    @eqx.filter_jit
    def _terms(self, d, x, p) -> tuple[ChainState, Array]:
        """Mode ``d``'s mechanics and its laws' input at ``x``. One Jacobian of every
        mass and row point gives ``M, C qd, N`` (as :class:`PointMasses`) and the rows'
        ``A, Adot qd``; ``M^-1 A^T`` serves every multiplier."""
        r, chain = self.row(d), self.chain
        q, qd = x[: x.shape[0] // 2], x[x.shape[0] // 2:]
        points = self._points_of(r, p)
        k2 = 2 * chain.masses(p).shape[0]
        J = jax.jacfwd(points)(q)
        Jdqd = point_velocity_derivative(points, q, qd, p)
        M, Cqd, N, extras = point_mass_terms(J[:k2], Jdqd[:k2], chain.masses(p), chain.gravity(p))
        M = M + jnp.diag(jnp.where(r["active"], 0.0, 1.0))
        h = Cqd + N
        A, a, B = J[k2:], Jdqd[k2:], r["B"]
        R = A.shape[0]
        Minv = linalg.spd_solve(M, jnp.concatenate([A.T, h[:, None], B], axis=1))  # one solve
        angles = angles_of(r["angles"], q, chain.fixed)

        def gravity(q_):
            return point_mass_terms(jax.jacfwd(points)(q_)[:k2], jnp.zeros(k2), chain.masses(p), chain.gravity(p))[2]

        dyn = ChainState(q, qd, M, h, N, B, A, a, extras, chain.points(angles, r["root"], p), chain.inputs(angles),
                         Minv[:, :R], Minv[:, R], Minv[:, R + 1:], gravity, r)
        u = None
        for stacked in self.laws:  # the laws, summed in the table's order
            v = _rebuilt(stacked, d)(None, dyn, None, p)
            u = v if u is None else u + v
        return dataclasses.replace(dyn, gravity=None), (jnp.zeros(B.shape[1]) if u is None else u)

    def _loop(self, d, dyn, u, t, memory, p):
        """The closed loop on the mechanics ``dyn`` of :meth:`_terms`: ``(dyn, u, qdd,
        lambda)``."""
        f = dyn.Minvh - dyn.MinvB @ u  # M^-1 (h - B u)
        if self.pushes:  # external forces: M qdd = B u - h + A^T lambda + J_i^T F
            applied = []
            for stacked in self.pushes:
                push = _rebuilt(stacked, d)
                F = push.force(t, p)
                f = f - linalg.spd_solve(dyn.M, dyn.extras[0][2 * push.mass: 2 * push.mass + 2].T @ F)
                applied.append((push.mass, F))
            dyn = dataclasses.replace(dyn, applied=tuple(applied))
        at = 1
        for stacked in self.corrections:
            c = _rebuilt(stacked, d)
            u, f = c(t, dyn, memory, at, p, u, f)
            at += c.size
        lam = multipliers(dyn, (f[:, None], jnp.ones(1)), dyn.row["held"])[:, 0]
        qdd = -f + dyn.MinvAT @ lam  # M^-1 (B u - h + A^T lambda), A's free rows are 0 in lam
        return dyn, u, qdd, lam

    @eqx.filter_jit
    def _closed_loop(self, d, t, x, memory, p):
        dyn, u = self._terms(d, x, p)
        return self._loop(d, dyn, u, t, memory, p)

    def enter(self, d, t0, x0, p):
        return self._enter(*_traced(d, t0), x0, p)

    def _enter(self, d, t0, x0, p):
        memory, conditions, qdd = self._entry(d, t0, x0, p)
        # every output of _entry read (a select between equal values, which XLA folds
        # away), so that enter and arrive call one copy of it, not a pruned one each
        return jnp.where(jnp.isfinite(jnp.sum(qdd)), memory, memory), conditions

    @eqx.filter_jit
    def _entry(self, d, t0, x0, p):
        """``(memory, (edges, failures), qdd)`` at the entry ``(t0, x0)`` of mode
        ``d``: one evaluation of the mechanics for all three."""
        dyn, u = self._terms(d, x0, p)
        f = dyn.Minvh - dyn.MinvB @ u
        parts = [jnp.asarray(t0, float)] + [v for s in self.corrections for v in _rebuilt(s, d).enter(dyn, u, f, p)]
        memory = jnp.stack(parts)
        loop = self._loop(d, dyn, u, t0, memory, p)
        return memory, self.hooks[0](*loop, p), loop[2]

    def arrive(self, d, t0, x0, p):
        """``(edges, qdd)`` at the entry ``(t0, x0)`` of mode ``d``: its edges (as
        :meth:`enter`'s conditions) and its accelerations, from one closed loop (what a
        transition asks of a candidate; the same program as :meth:`enter`'s)."""
        memory, (g, f), qdd = self._entry(*_traced(d, t0), x0, p)
        return jnp.where(jnp.isfinite(jnp.sum(memory) + jnp.sum(f)), g, g), qdd

    def vector_field(self, d, t, x, memory, p):
        return _rates(x, self._closed_loop(*_traced(d, t), x, memory, p)[2])

    def conditions(self, d, t, x, memory, p):
        return self._conditions_at(*_traced(d, t), x, memory, p)

    @eqx.filter_jit
    def _conditions_at(self, d, t, x, memory, p):
        return self.hooks[0](*self._closed_loop(d, t, x, memory, p), p)

    def field_and_conditions(self, d, t, x, memory, p):
        return self._field_and_conditions(*_traced(d, t), x, memory, p)

    @eqx.filter_jit
    def _field_and_conditions(self, d, t, x, memory, p):
        loop = self._closed_loop(d, t, x, memory, p)
        return _rates(x, loop[2]), self.hooks[0](*loop, p)

    def outputs(self, d, t, x, memory, p):
        return self._outputs(*_traced(d, t), x, memory, p)

    @eqx.filter_jit
    def _outputs(self, d, t, x, memory, p):
        return self.hooks[1](*self._closed_loop(d, t, x, memory, p), p)

    def own_outputs(self, d: int, out, p=None):
        return self.hooks[2](d, out)

    # -------------------------------------------------------------- transitions

    def start(self, x, p):
        if self.hooks[4] is None:
            return super().start(x, p)
        return self.hooks[4](self, x, p)

    def transition(self, d, e, t, x, p):
        if self.hooks[5] is not None:  # a graph's (unilateral contacts)
            return self.hooks[5](self, d, e, t, x, p)
        return (jnp.asarray(d) + 1) % len(self.names), self._reset(jnp.asarray(d), x, p), jnp.asarray(OK)

    def lagrangian(self, angles, root) -> PointMasses:
        """The point masses of the chart ``angles`` (traced) rooted at ``root``."""
        chain = self.chain
        return PointMasses(lambda q, p: chain.points(angles_of(angles, q, chain.fixed), root, p)["masses"],
                           chain.masses, chain.gravity)

    @eqx.filter_jit
    def _reset(self, d, x, p):
        """The cycle's impact out of mode ``d`` (its :class:`Impact`)."""
        r, chain = self.row(d), self.chain
        n = x.shape[0] // 2
        q, qd = x[:n], x[n:]
        zero = lambda i: jnp.zeros(i.shape)
        qe, qde = _take(q, r["embed"], zero), _take(qd, r["embed"], zero)

        def kappa(q_):
            a = angles_of(r["r_angles"], q_, chain.fixed)
            return self.hooks[3](a, chain.points(a, r["r_root"], p), p)

        M = self.lagrangian(r["r_angles"], r["r_root"]).mass_matrix(qe, p)
        M = M + jnp.diag(jnp.where(r["r_active"], 0.0, 1.0))
        qde = plastic_impact(M, jax.jacfwd(kappa)(qe), qde, r["kappa"])
        fixed = lambda i: jnp.where(i == -1, chain.fixed, 0.0)
        return jnp.concatenate([_take(qe, r["project"], fixed), _take(qde, r["project"], zero)])


def constant_B(chain: Chain, chart: Chart, n: int):
    """``B = (d inputs / dq)^T`` ``(n, m)`` of a chart (constant: the inputs are linear
    in the link angles), a NumPy array."""
    return np.asarray(jax.jacfwd(lambda q: chain.inputs(angles_of(jnp.asarray(chart.angles), q, chain.fixed)))(
        jnp.zeros(n))).T


def compile(chain: Chain, modes: tuple[Mode, ...], *, edges: tuple[str, ...], failures: tuple[str, ...],
            section: tuple[int, int], conditions: Callable, outputs: Callable, own_outputs: Callable,
            kappa: Callable | None = None, start: Callable | None = None, transition: Callable | None = None,
            cycle: bool = True, max_visits: int | None = None, max_duration: float = 2.0,
            columns: dict | None = None) -> ChainModes:
    """The table of ``modes`` (see the module docstring); ``columns``: further
    per-mode columns (a transition's tables)."""
    n = max(len(m.chart.coordinates) for m in modes)
    a = lambda v, dtype=None: _tuples(np.asarray(v, dtype).tolist())  # hashable
    first = lambda k: [i < k for i in range(n)]
    cols = {
        "B": a(np.stack([constant_B(chain, m.chart, n) for m in modes])),
        "angles": a([m.chart.angles for m in modes]), "root": a([m.chart.root for m in modes]),
        "active": a([first(len(m.chart.coordinates)) for m in modes]),
        "held": a([m.held for m in modes], bool),
    }
    if cycle:
        imp = [m.impact for m in modes]
        cols.update(embed=a([i.embed for i in imp]), r_angles=a([i.chart.angles for i in imp]),
                    r_root=a([i.chart.root for i in imp]),
                    r_active=a([first(max(i.chart.angles) + 1) for i in imp]),
                    kappa=a([i.rows for i in imp], bool), project=a([i.project for i in imp]))
    for k in modes[0].columns:
        cols[k] = a([m.columns[k] for m in modes])
    for k, v in (columns or {}).items():
        cols[k] = a(v)
    laws = tuple(_stacked([m.laws[i] for m in modes]) for i in range(len(modes[0].laws)))
    corrections = tuple(_stacked([m.corrections[i] for m in modes]) for i in range(len(modes[0].corrections)))
    pushes = tuple(_stacked([m.pushes[i] for m in modes]) for i in range(len(modes[0].pushes)))
    return ChainModes(chain, tuple(cols.items()), laws, corrections, pushes, tuple(m.name for m in modes),
                      tuple(m.chart.coordinates for m in modes), tuple(len(m.chart.coordinates) for m in modes),
                      edges, failures, tuple(m.failures for m in modes), section, cycle,
                      max_visits or len(modes), (conditions, outputs, own_outputs, kappa, start, transition),
                      max_duration)


def reaction(chain: Chain, dyn: ChainState, qdd, lam, p, rows) -> tuple[Array, Array]:
    """``(force (2,), moment about the origin)`` of the ground on the robot at the
    accelerations ``qdd`` less the forces of the held rows ``rows`` ``(R,)`` (their
    multipliers ``lam``, each along its row's axis at its point): the point masses'
    momentum balance. With ``rows`` the rows on a swing foot it is the stance foot's."""
    J, Jdqd, m = dyn.extras
    f = m.reshape(-1, 2) * ((J @ qdd + Jdqd).reshape(-1, 2) + jnp.stack([0.0, chain.gravity(p)]))
    for i, push in dyn.applied:  # a push is not the ground's
        f = f.at[i].add(-push)
    F, M = f.sum(0), _cross(dyn.points["masses"], f).sum()
    for i, (pt, ax) in enumerate(chain.rows):
        force = jnp.where(rows[i], lam[i], 0.0) * jnp.eye(2)[ax]
        F, M = F - force, M - _cross(dyn.points[pt], force)
    return F, M


def _cross(r, f):
    return r[..., 0] * f[..., 1] - r[..., 1] * f[..., 0]  # counter-clockwise moment


def virtual_work(chain: Chain, dyn: ChainState, qdd, lam, u, v, p) -> Array:
    """The generalised force along the link-angle direction ``v`` ``(A,)`` (or each of
    ``v`` ``(k, A)``: ``(k,)``, one linearisation of the chain for all) that the
    mode's own coordinates do not span: ``sum_i f_i . dr_i - sum_r lam_r d(row_r) - u
    . d(inputs)``, ``f_i = m_i (a_i + g y)``, the displacements those of ``v`` at the
    mode's link angles, the root fixed. Where ``v`` opens one constraint the chart
    holds (a locked knee, rotating the links beyond it rigidly), it is that
    constraint's force (the stop torque)."""
    J, Jdqd, m = dyn.extras
    f = (m * (J @ qdd + Jdqd + jnp.tile(jnp.stack([0.0, chain.gravity(p)]), m.shape[0] // 2)))
    for i, push in dyn.applied:  # a push does its own work
        f = f.at[2 * i: 2 * i + 2].add(-push)
    a = angles_of(dyn.row["angles"], dyn.q, chain.fixed)

    def one(v):
        dpts = jax.jvp(lambda a_: chain.points(a_, dyn.row["root"], p), (a,), (v,))[1]
        work = f @ dpts["masses"].reshape(-1)
        for i, (pt, ax) in enumerate(chain.rows):
            work = work - jnp.where(dyn.row["held"][i], lam[i], 0.0) * dpts[pt][ax]
        return work - u @ chain.inputs(v)

    return one(v) if v.ndim == 1 else jax.vmap(one)(v)
