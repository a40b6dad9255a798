"""Integrating the hybrid system: a step from the Poincare section to its next
crossing, as a loop of visits (one mode's flow each, ended by one of its edges and
followed by that edge's transition), and many steps.

Every model runs on a mode table (:class:`jaxwalk.hybrid.Modes`: the biped's own,
or :class:`~jaxwalk.hybrid.DomainModes` for a model given by its domains): the step
is one ``lax.scan`` over visits around a single ``diffeqsolve`` (:func:`flow`), so
the dynamics are traced once per use site whatever the number of modes, and the
mode is data (batched lanes may visit different sequences). A step ends when the
section's edge fires, at the first failure, or, on a graph table, after
``max_visits`` visits (``zeno``).
"""

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array

from .executables import program
from .hybrid.graph import HybridModel
from . import checks
from .multistep import BDF, Adams
from .status import CODE, OK

METHODS = {
    "tsit5": dfx.Tsit5,
    "dopri5": dfx.Dopri5,
    "dopri8": dfx.Dopri8,
    "kvaerno5": dfx.Kvaerno5,
    "adams": Adams,  # jaxwalk.multistep: two evaluations per step
    "bdf": BDF,  # jaxwalk.multistep: implicit, orders 1-5, a kept Jacobian
}
ADJOINTS = {
    "forward": dfx.ForwardMode,  # jvp / jacfwd
    "reverse": dfx.RecursiveCheckpointAdjoint,  # grad
    "direct": dfx.DirectAdjoint,  # both, slower
}


class Solver(eqx.Module):
    """Integration settings (all static: changing one recompiles, by design)."""

    method: str = eqx.field(static=True, default="tsit5")
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-12)
    event_tol: float = eqx.field(static=True, default=1e-13)
    max_steps: int = eqx.field(static=True, default=20_000)
    adjoint: str = eqx.field(static=True, default="forward")
    arm_time: float = eqx.field(static=True, default=1e-6)
    failure_tol: float = eqx.field(static=True, default=1e-9)

    def replace(self, **kw) -> "Solver":
        return Solver(**{**{f: getattr(self, f) for f in self.__dataclass_fields__}, **kw})


# Step control per method: diffrax's integral controller (``icoeff = 1``), but for
# adams at half that gain. A multistep method's steps are limited by stability
# as much as by accuracy on the biped (hl, hs, kl), where the full gain overshoots
# into rejected steps (364 of adams's 1,617 on basin_paper.toml's gait at rtol
# 1e-8); at half the gain, 1,533 steps for an error of P(z) 6.9e-9 against 1,632
# for 2.9e-8 (with its own first step too, :func:`first_step`: 1,446 and 1.4e-8);
# tsit5 takes more steps with it (1,829 against 1,621); the compass is unchanged
# at equal error (docs/performance.md, "Adams's step control").
STEP_CONTROL = {"adams": {"icoeff": 0.5}}
# The error order of a method's first step, where it differs from the method's:
# adams starts every visit at order 2 (Euler predicting, the trapezoidal rule
# correcting), whose error is O(h^2); bdf at order 1 (backward Euler), the same.
FIRST_ERROR_ORDER = {"adams": 2, "bdf": 2}
# The methods differentiated in forward mode only (jaxwalk/multistep.py's): reverse
# mode through their history is wrong where a solve's start time is itself
# differentiated, as every visit's but the first is (tests/test_multistep.py).
FORWARD_ONLY = ("adams", "bdf")


def controller(solver: "Solver", norm=None) -> dfx.PIDController:
    """The step-size controller of ``solver``'s flows: its tolerances and its
    method's :data:`STEP_CONTROL` (``norm``: the error norm, default diffrax's RMS)."""
    return dfx.PIDController(rtol=solver.rtol, atol=solver.atol, **STEP_CONTROL.get(solver.method, {}),
                             **({} if norm is None else {"norm": norm}))


def first_step(ctrl: dfx.PIDController, term, method, t0, t1, y0, args, error_order):
    """diffrax's own choice of a first step (Hairer, Norsett and Wanner's, in
    ``PIDController.init``) for a first step of error order ``error_order``, without
    derivative (as diffrax's). Inside ``diffeqsolve`` that choice is never made
    (diffrax 0.7.2): the term reaches it wrapped (``WrapTerm``), which its
    ``isinstance(terms, ODETerm)`` check refuses, and every solve starts with a
    step of 0.01 s, rejected down from there (tests/test_multistep.py pins it)."""
    tnext, _ = ctrl.init(term, t0, t1, y0, None, args, method.func, error_order)
    return jax.lax.stop_gradient(tnext - t0)


def _solve(term, t0, t1, x0, args, solver: "Solver", saveat, event=None, norm=None, method=None):
    """The one ``diffeqsolve`` call of every flow: the solver's method, tolerances,
    step control (:func:`controller`; adams's and bdf's first step: :func:`first_step`), step
    limit and adjoint (``method``: a solver object in place of the named one); never
    throws (the result code becomes a status); a method of :data:`FORWARD_ONLY`
    with another adjoint is refused."""
    if solver.method in FORWARD_ONLY and solver.adjoint != "forward":
        raise ValueError(f"Solver(method={solver.method!r}) takes adjoint='forward' only, got {solver.adjoint!r}: "
                         "its reverse-mode derivative is not reliable yet (use tsit5 for grad)")
    method = METHODS[solver.method]() if method is None else method
    ctrl = controller(solver, norm)
    order = FIRST_ERROR_ORDER.get(solver.method)
    dt0 = None if order is None else first_step(ctrl, term, method, t0, t1, x0, args, order)
    return dfx.diffeqsolve(term, method, t0, t1, dt0, x0, args, saveat=saveat,
                           stepsize_controller=ctrl, event=event, max_steps=solver.max_steps,
                           adjoint=ADJOINTS[solver.adjoint](), throw=False)


class _Bracketed(optx.AbstractRootFinder):
    """Bisection on diffrax's event root find, whose function returns one value per
    event condition, each held at zero but the one that fired (a boolean one reads
    the distance to the step's end): the root of their sum is the fired one's.
    Bisection traces the condition once (Newton: its linearisation, the dynamics'
    tangent included); the crossing time's derivative is the implicit function
    theorem's either way (optimistix's ``ImplicitAdjoint``, on the conditions as
    diffrax gives them). ``scale`` multiplies the sum: Bisection has one ``atol``,
    for its bracket and for the value, and here they differ."""

    solver: optx.Bisection
    scale: float = eqx.field(static=True)

    rtol = property(lambda self: self.solver.rtol)
    atol = property(lambda self: self.solver.atol)
    norm = property(lambda self: self.solver.norm)

    def _sum(self, fn):
        def summed(y, args):
            out, aux = fn(y, args)
            return self.scale * sum(jax.tree_util.tree_leaves(out)), aux

        return summed

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        f_struct = jax.ShapeDtypeStruct((), jax.tree_util.tree_leaves(f_struct)[0].dtype)
        return self.solver.init(self._sum(fn), y, args, options, f_struct, aux_struct, tags)

    def step(self, fn, y, args, options, state, tags):
        return self.solver.step(self._sum(fn), y, args, options, state, tags)

    def terminate(self, fn, y, args, options, state, tags):
        return self.solver.terminate(self._sum(fn), y, args, options, state, tags)

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return self.solver.postprocess(self._sum(fn), y, aux, args, options, state, tags, result)


_BRACKET = 1e-20  # s: below any float spacing of t that a step reaches


def _root_finder(solver: "Solver") -> _Bracketed:
    """The guard's crossing: bisected from the solver step that brackets it (the
    condition falls through it: ``flip``) until the bracket is at most a few floats
    of t wide (``2 eps |t|``) and the condition's value below ``event_tol``. A
    coarser bracket would move the root by up to its width with the rounding of the
    condition (a batched or a differently fused program: not the same bits)."""
    bisect = optx.Bisection(rtol=2 * float(jnp.finfo(float).eps), atol=_BRACKET, flip=True)
    return _Bracketed(bisect, _BRACKET / solver.event_tol)


class Flow(eqx.Module):
    """The end of one visit: time, state, status code, its entry memory, the solver
    steps it took and the edge that ended it (meaningful where ``status`` is OK)."""

    t: Array
    x: Array
    status: Array
    memory: Array
    num_steps: Array
    edge: Array


def _first(names, values, tol) -> Array:
    """Code of the first failure in ``names`` with its value below ``-tol``, else OK."""
    status = jnp.asarray(OK)
    for i in reversed(range(len(names))):
        status = jnp.where(values[i] < -tol, CODE[names[i]], status)
    return status


class _ActiveRMS(eqx.Module):
    """The RMS norm over a mode's own ``n`` state components of a padded state
    (its padding is zero): what ``optimistix.rms_norm`` gives on the unpadded one;
    of a carried state ``(x, c)`` (:class:`jaxwalk.checks.CarriedChecks`), of ``x``."""

    n: Array
    carried: bool = eqx.field(static=True, default=False)

    def __call__(self, x):
        return optx.two_norm(x[0] if self.carried else x) / jnp.sqrt(self.n)


def _term(t, x, args):
    modes, d, memory, p = args[:4]
    return modes.vector_field(d, t, x, memory, p)


def _norm(modes, d, carried: bool = False) -> _ActiveRMS:
    return _ActiveRMS(2.0 * jnp.asarray(modes.dims, float)[d], carried)


def flow(modes, d, t0, x0: Array, p, solver: Solver, prior=OK) -> Flow:
    """Integrate mode ``d`` of the table ``modes`` from ``(t0, x0)`` until one of its
    edges crosses zero, a failure, or its time limit.

    Guards and failures are terminating events. The guard is the least armed edge
    (:func:`jaxwalk.checks.arm`), crossing downwards and root-found to its exact time (a
    transition follows, and the step map's derivative needs that time): bisected
    inside the solver step that brackets it, so only the condition's value is traced
    there, and differentiated by the implicit function theorem. The failures are one
    *boolean* event, their least armed value at or below zero: it ends the visit at
    the end of the solver step in which it fires, so its time is known to within that
    step and no root find (nor its derivative) of a failure is traced: nothing needs
    a failed lane's exact time. At the end the conditions are evaluated once more:
    the least failure names the failure, the least edge the edge. Entry states are
    checked explicitly too.

    **Arguments:** ``modes``; ``d`` the mode (an integer, traced or not); entry time
    ``t0`` and padded state ``x0`` ``(2n,)``; parameters ``p``; ``solver``;
    ``prior``: the status so far (if not ``OK``, nothing is integrated (``t1 = t0``,
    at no cost) and it is passed on).

    **Returns:** a :class:`Flow` (``status`` a code of :data:`jaxwalk.status.STEP`)."""
    t0 = jnp.asarray(t0, float)
    tol, names = solver.failure_tol, modes.failures
    memory, (g0, f0) = modes.enter(d, t0, x0, p)
    status = _first(names, f0, tol)  # entry checks: the first failure violated, then the guard
    status = jnp.where((status == OK) & (jnp.min(g0) < -tol), CODE["guard_order"], status)
    status = jnp.where(prior != OK, prior, status)
    active = status == OK
    t1 = jnp.where(active, t0 + modes.limit(d), t0)
    # scaled by max(1, |value at entry|) (see checks.arm)
    scales = jax.lax.stop_gradient(jnp.maximum(1.0, jnp.abs(jnp.concatenate([g0, f0]))))
    scales = jnp.where(jnp.isfinite(scales), scales, 1.0)
    args = (modes, d, memory, p, scales, t0, solver.arm_time)
    carried = checks.carries(solver)
    if carried:
        conds, term, y0 = (checks.guard_carried, checks.failed_carried), checks.term_and_checks, (x0, checks.checks_of(g0, f0, t0, args))
    else:
        conds, term, y0 = (checks.guard, checks.failed), _term, x0
    event = dfx.Event((checks.root_derivative_only(conds[0]), conds[1]), root_finder=_root_finder(solver),
                      direction=(False, False))
    sol = _solve(dfx.ODETerm(term), t0, t1, y0, args, solver, dfx.SaveAt(t1=True), event,
                 _norm(modes, d, carried), method=checks.CarriedChecks(METHODS[solver.method]()) if carried else None)
    t, x = sol.ts[-1], (sol.ys[0] if carried else sol.ys)[-1]
    g, f = checks.read(modes, d, t, x, memory, p, derivative=False)  # for statuses
    armed_g, armed_f = checks.arm(g, f, t, args)
    which = jnp.argmin(armed_f) if names else 0  # the failure that crossed
    named = jnp.asarray(CODE["solver_failed"])
    for i in reversed(range(len(names))):
        named = jnp.where(which == i, CODE[names[i]], named)
    fired = sol.result == dfx.RESULTS.event_occurred
    guard, failed = sol.event_mask
    # a failure that fired is named; a guard whose root find did not converge is
    # solver_failed (it needs its exact time: its transition follows)
    out = jnp.where(sol.result == dfx.RESULTS.successful, CODE["time_limit"], CODE["solver_failed"])
    out = jnp.where(failed, named, out)
    out = jnp.where(fired & guard, OK, out)
    late = _first(names, f, tol)  # a failure still standing at the guard or the time limit
    out = jnp.where((out == OK) | ((out == CODE["time_limit"]) & (late != OK)), late, out)
    out = jnp.where(jnp.all(jnp.isfinite(x)) & jnp.isfinite(t), out, CODE["nonfinite"])
    status = jnp.where(active, out, status)
    return Flow(t, x, status, memory, sol.stats["num_steps"], jnp.argmin(armed_g))


class StepInfo(eqx.Module):
    """What happened in one step, as a log of its *visits* (a flow in one mode, each
    ended by an edge): arrays of ``(T,)`` (or ``(T, 2n)``, padded states) over the
    visits, ``T`` the table's ``max_visits`` (a cycle: its modes from ``first``).
    A visit that did not happen has ``mode = -1`` and ``duration = 0``."""

    status: Array  # int code, first failure of the step
    failed_domain: Array  # the mode in which it failed, -1 if none
    modes: Array  # (T,) each visit's mode, -1 where none
    edges: Array  # (T,) the edge that ended each visit, -1 where none (or a failure)
    t_entry: Array  # (T,) entry time of each visit (the step starts at 0)
    durations: Array  # (T,)
    x_entry: Array  # (T, 2n) padded entry state of each visit
    x_exit: Array  # (T, 2n) padded exit state of each visit (before its transition)
    num_steps: Array  # (T,) solver steps
    first: int = eqx.field(static=True, default=0)  # a cycle: the mode of the first visit

    @property
    def visits(self) -> Array:
        """The number of visits made."""
        return jnp.sum(self.modes >= 0)


def _visits(modes, d, x: Array, p, solver: Solver, status, first: int = 0):
    """The event loop of a cycle: visits from mode ``d`` in padded state ``x`` until
    the section edge fires or a failure (a graph's: :func:`_graph_visits`). One
    ``lax.scan`` around one ``diffeqsolve``; a lane that is done (or has failed) runs
    its remaining visits with ``t1 = t0``, i.e. at no cost.

    **Returns:** ``(x_end, StepInfo)``: ``x_end`` the padded state on the section."""
    T = modes.max_visits - first
    sec_mode, sec_edge = modes.section
    idle = jnp.asarray(CODE["nonfinite"])

    def body(carry, j):
        d, t, x, status, done, failed = carry
        # a cycle's mode is the visit's index, the same for every lane of a batch (a
        # batched index would turn the table's shared rows into one per lane, and
        # their products into batched ones, which XLA rounds otherwise)
        d = j if modes.cycle else d
        f = flow(modes, d, t, x, p, solver, jnp.where(done, idle, status))
        live = ~done & (status == OK)
        ok = live & (f.status == OK)
        section = ok & (d == sec_mode) & (f.edge == sec_edge)
        d1, x1, code = modes.transition(d, f.edge, f.t, f.x, p)
        go = ok & ~section
        failed = jnp.where(live & (f.status != OK), d, jnp.where(go & (code != OK), d, failed))
        status = jnp.where(live, f.status, status)
        status = jnp.where(go, code, status)
        log = (jnp.where(live, d, -1), jnp.where(ok, f.edge, -1), t, jnp.where(live, f.t - t, 0.0),
               x, f.x, f.num_steps)
        return (jnp.where(go, d1, d), f.t, jnp.where(go, x1, f.x), status, done | section, failed), log

    init = (jnp.asarray(d), jnp.asarray(0.0), x, status, jnp.asarray(False), jnp.where(status == OK, -1, d))
    (_, _, x_end, status, done, failed), log = jax.lax.scan(body, init, jnp.arange(T) + first)
    status = jnp.where((status == OK) & ~done, CODE["zeno"], status)
    info = StepInfo(status, failed, *log, first)
    return x_end, info


def _graph_visits(modes, d, e, x: Array, p, solver: Solver, status, pending):
    """:func:`_visits` of a graph table, each visit begun by the transition its
    predecessor's edge asks for (``pending``; the first: the section's edge ``e`` of
    mode ``d`` in state ``x`` where a step starts, none for an approach), so that a
    step's program holds the transition once."""
    sec_mode, sec_edge = modes.section
    idle = jnp.asarray(CODE["nonfinite"])

    def body(carry, _):
        d, e, t, x, status, done, failed, pending = carry
        live = ~done & (status == OK)
        d1, x1, code = modes.transition(d, e, t, x, p)
        take = live & pending
        failed = jnp.where(take & (code != OK), d, failed)
        status = jnp.where(take, code, status)
        moved = take & (code == OK)
        d, x = jnp.where(moved, d1, d), jnp.where(moved, x1, x)
        live = live & (status == OK)
        f = flow(modes, d, t, x, p, solver, jnp.where(live, status, idle))
        ok = live & (f.status == OK)
        section = ok & (d == sec_mode) & (f.edge == sec_edge)
        failed = jnp.where(live & (f.status != OK), d, failed)
        status = jnp.where(live, f.status, status)
        log = (jnp.where(live, d, -1), jnp.where(ok, f.edge, -1), t, jnp.where(live, f.t - t, 0.0),
               x, f.x, f.num_steps)
        return (d, f.edge, f.t, f.x, status, done | section, failed, ok & ~section), log

    init = (jnp.asarray(d), jnp.asarray(e), jnp.asarray(0.0), x, status, jnp.asarray(False),
            jnp.where(status == OK, -1, d), jnp.asarray(pending))
    (_, _, _, x_end, status, done, failed, _), log = jax.lax.scan(body, init, None, length=modes.max_visits)
    status = jnp.where((status == OK) & ~done, CODE["zeno"], status)
    return x_end, StepInfo(status, failed, *log, 0)


def step(model: HybridModel, z: Array, p, solver: Solver, prior=None) -> tuple[Array, StepInfo]:
    """The step map ``P: z -> z'`` on the Poincare section.

    **Arguments:** ``model``; section state ``z`` ``(s,)``; parameters ``p``; ``solver``;
    ``prior``: a batched lane's status so far (``()``; not ``OK``: nothing is
    integrated and ``z`` is kept), ``None`` for a plain step.

    **Returns:** ``(z', info)``: ``z'`` ``(s,)`` (on failure ``z`` itself) and the
    step's :class:`StepInfo` (``status`` names a failure, ``durations`` per visit).
    """
    status = jnp.where(jnp.all(jnp.isfinite(z)), OK, CODE["nonfinite"])
    if prior is not None:
        status = jnp.where(prior != OK, prior, status)
    modes = model.table
    x = modes.pad(model.section.embed(z, p), modes.section[0])
    if modes.cycle:
        d, x, code = modes.start(x, p)
        status = jnp.where(status == OK, code, status)
        x_end, info = _visits(modes, d, x, p, solver, status)
    else:  # the section's transition is the first visit's
        x_end, info = _graph_visits(modes, *modes.section, x, p, solver, status, True)
    z1 = model.section.project(modes.unpad(x_end, modes.section[0]), p)
    return jnp.where(info.status == OK, z1, z), info


@eqx.filter_jit
def approach(model: HybridModel, first: int, x: Array, p, solver: Solver):
    """From a state inside a mode (not on the section) to the first return.

    **Arguments:** ``model``; ``first``: the index of the mode ``x`` is in; ``x``
    ``(2n,)`` that mode's state; ``p``; ``solver``.

    **Returns:** ``(z (s,), StepInfo)``; on failure ``z`` is zeros (NaN-free)."""
    status = jnp.where(jnp.all(jnp.isfinite(x)), OK, CODE["nonfinite"])
    modes = model.table
    if modes.cycle:
        x_end, info = _visits(modes, first, modes.pad(x, first), p, solver, status, first)
    else:
        x_end, info = _graph_visits(modes, first, 0, modes.pad(x, first), p, solver, status, False)
    z = model.section.project(modes.unpad(x_end, modes.section[0]), p)
    return jnp.where(info.status == OK, z, jnp.zeros_like(z)), info


step_jit = program(step)


def step_map(model: HybridModel, p, solver: Solver):
    """**Returns:** the function ``z (s,) -> P(z) (s,)`` alone (for ``jacfwd``,
    Newton, ``vmap``)."""
    return lambda z: step(model, z, p, solver)[0]


def walk(model: HybridModel, z0: Array, p, solver: Solver, n_steps: int):
    """Up to ``n_steps`` steps from ``z0`` ``(s,)``; stops at the first failure.

    **Returns:** ``(zs, infos)``: the section states ``[z0, z1, ...]`` (each ``(s,)``;
    one fewer than ``infos`` if a step failed) and each step's :class:`StepInfo`."""
    zs, infos = [jnp.asarray(z0)], []
    for _ in range(n_steps):
        z, info = step_jit(model, zs[-1], p, solver)
        infos.append(info)
        if int(info.status) != OK:
            break
        zs.append(z)
    return zs, infos


def ran(info: StepInfo) -> list[tuple[int, int]]:
    """``[(visit, mode), ...]`` of the visits a step made (host-side ints), up to and
    including the one that failed."""
    return [(j, int(m)) for j, m in enumerate(np.asarray(info.modes)) if m >= 0]


SAMPLES = 128  # the sampling programs' width: n <= 128 samples are the first n of 128


def trajectory(model: HybridModel, info: StepInfo, p, solver: Solver, n: int = 60):
    """Dense samples of one step, re-integrated visit by visit to the recorded exit
    times.

    **Arguments:** ``model``; ``info``: the step's :class:`StepInfo`; ``p``;
    ``solver``; ``n``: samples per visit.

    **Returns:** a list, one per visit, of ``(i, ts (n,), xs (n, 2m), outputs)``: the
    visit's mode, times, its own (unpadded) states and its own outputs (a dict of
    ``(n, ...)`` arrays). Up to :data:`SAMPLES` samples, one program serves every
    ``n`` (the times end in copies of the last; the solver's steps do not depend on
    where it saves), and every mode."""
    out, width, modes = [], max(n, SAMPLES), model.table
    for j, i in ran(info):
        t0, dur = info.t_entry[j], info.durations[j]
        ts = t0 + dur * jnp.linspace(0.0, 1.0, n)
        wide = jnp.concatenate([ts, jnp.full(width - n, ts[-1])])
        xs, outs = sample_mode_outputs(modes, jnp.asarray(i), t0, info.x_entry[j], wide, p, solver)
        xs, outs = jax.vmap(lambda x: modes.unpad(x, i))(xs), modes.own_outputs(i, outs, p)
        out.append((i, ts, xs[:n], {k: v[:n] for k, v in outs.items()}))
    return out


@eqx.filter_jit
def sample_mode_outputs(modes, d, t0, x0, ts, p, solver: Solver):
    """:func:`sample_mode` and the table's outputs (:meth:`jaxwalk.hybrid.Modes.outputs`,
    every mode's entries) at its samples: ``(xs (len(ts), 2n), outputs)``, one
    program for every mode ``d`` (traced)."""
    xs = sample_mode(modes, d, t0, x0, ts, p, solver)
    memory = modes.enter(d, t0, x0, p)[0]
    return xs, jax.vmap(lambda t, x: modes.outputs(d, t, x, memory, p))(ts, xs)


@eqx.filter_jit
def sample_mode(modes, d, t0, x0, ts, p, solver: Solver):
    """Padded states ``(len(ts), 2n)`` of mode ``d`` (traced) at the times ``ts``,
    entered at ``t0`` in ``x0`` (the dense output of plots and sampled gait
    quantities)."""
    memory = modes.enter(d, t0, x0, p)[0]
    return _solve(dfx.ODETerm(_term), t0, ts[-1], x0, (modes, d, memory, p), solver,
                  dfx.SaveAt(ts=ts), norm=_norm(modes, d)).ys
