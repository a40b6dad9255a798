"""Integrating the hybrid system: one domain with a diffrax ``Event``, a step
through the whole cycle (the step map on the Poincare section), many steps.

Guards and failures are terminating events. Each is *armed* over
``solver.arm_time`` after the domain's entry by a ramp of height 1 (in units of
the condition's scale, ``max(1, |value at entry|)``) that decays linearly to
zero: a guard reads ``g - ramp`` (so a guard that starts on zero after a reset,
as heel-strike does, cannot fire at entry) and a failure reads ``f + ramp`` (so
one that starts at zero and goes negative fires at once). A guard crosses
downwards and is root-found to its exact time (its reset follows, and the step
map's derivative needs that time): bisected inside the solver step that brackets
it, so only the condition's value is traced there, and differentiated by the
implicit function theorem. A failure is a *boolean* event: it ends the
domain at the end of the solver step in which it reads at or below zero, so its
time is known to within that step and no root find (nor its derivative) of a
failure is traced: nothing needs a failed lane's exact time. Entry states are
checked explicitly too. A lane that has failed runs its remaining domains with
``t1 = t0``, i.e. at no cost.

A model with a mode table (:class:`jaxwalk.hybrid.Modes`, the biped's) runs its
step as one ``lax.fori_loop`` over the domains around a single ``diffeqsolve``
(:func:`flow_mode`): the dynamics are traced once per use site, whatever the
number of domains, and its failures are one boolean condition (their least
armed value at or below zero) beside the guard. Models without one run one :func:`flow` per domain.
"""

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array

from .executables import program
from .hybrid.domain import Domain, Entry
from .hybrid.graph import HybridModel
from .status import CODE, OK

METHODS = {
    "tsit5": dfx.Tsit5,
    "dopri5": dfx.Dopri5,
    "dopri8": dfx.Dopri8,
    "kvaerno5": dfx.Kvaerno5,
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


def _solve(term, t0, t1, x0, args, solver: "Solver", saveat, event=None, norm=None):
    """The one ``diffeqsolve`` call of every flow: the solver's method, tolerances,
    step limit and adjoint; never throws (the result code becomes a status)."""
    controller = dfx.PIDController(rtol=solver.rtol, atol=solver.atol,
                                   **({} if norm is None else {"norm": norm}))
    return dfx.diffeqsolve(term, METHODS[solver.method](), t0, t1, None, x0, args, saveat=saveat,
                           stepsize_controller=controller, event=event, max_steps=solver.max_steps,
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
    """The end of one domain: time, state, status code, its entry."""

    t: Array
    x: Array
    status: Array
    entry: Entry
    num_steps: Array


def _armed(f, i: int, sign: float, arm_time: float):
    """Event condition ``i``: ``f`` armed by the ramp, divided by its scale, in
    seconds of ramp (times ``arm_time``; why: the comment on ``scales`` in flow)."""

    def cond(t, y, args, **kwargs):
        entry, p, scales = args
        ramp = jnp.maximum(0.0, 1.0 - (t - entry.t0) / arm_time)
        return arm_time * ((f(t, y, entry, p) / scales[i]) + sign * ramp)

    return cond


def _root_derivative_only(cond):
    """A guard's event condition ``cond(t, y, args, root)`` as diffrax calls it:
    positionally, ``(t, y, args)``, at the start and after each step, where only its
    sign is read, and by keyword in the root find, whose implicit derivative is the
    event time's. A positional call carries no derivative (``root=False``), so a
    ``jacfwd`` of the step holds no tangent of those checks; the root find's is kept
    (``root=True``). Were diffrax to call its root find positionally too, the event
    time would lose its derivative: tests/test_stepmap.py pins the convention."""

    def wrapped(*pos, **kwargs):
        if pos:
            return cond(*jax.lax.stop_gradient(pos[:3]), root=False)
        return cond(kwargs["t"], kwargs["y"], kwargs["args"], root=True)

    return wrapped


def _fired(cond):
    """A failure's boolean event: its armed condition at or below zero."""
    return lambda t, y, args, **kwargs: cond(t, y, args) <= 0.0


def _first(names, values, tol) -> Array:
    """Code of the first failure in ``names`` with its value below ``-tol``, else OK."""
    status = jnp.asarray(OK)
    for i in reversed(range(len(names))):
        status = jnp.where(values[i] < -tol, CODE[names[i]], status)
    return status


def _first_failure(domain: Domain, t, x, entry, p, tol) -> Array:
    """Code of the first failure violated (below -tol) at ``(t, x)``, else OK."""
    return _first([n for n, _ in domain.failures], [f(t, x, entry, p) for _, f in domain.failures], tol)


def flow(domain: Domain, t0, x0: Array, p, solver: Solver, prior=OK) -> Flow:
    """Integrate ``domain`` from ``(t0, x0)`` until its guard, a failure or its time
    limit.

    **Arguments:** ``domain``; entry time ``t0`` (scalar) and state ``x0`` ``(2n,)``;
    parameters ``p``; ``solver``; ``prior``: the status so far (if not ``OK``,
    nothing is integrated and it is passed on).

    **Returns:** a :class:`Flow`: exit time ``t``, exit state ``x`` ``(2n,)``, and
    ``status`` (a code of :data:`jaxwalk.status.STEP`)."""
    t0 = jnp.asarray(t0, float)
    entry = domain.entry(t0, x0, p)
    tol = solver.failure_tol
    fns = (domain.guard,) + tuple(f for _, f in domain.failures)
    at_entry = [f(t0, x0, entry, p) for f in fns]
    status = _first([n for n, _ in domain.failures], at_entry[1:], tol)  # entry checks: the
    # first failure violated, then the guard
    status = jnp.where((status == OK) & (at_entry[0] < -tol), CODE["guard_order"], status)
    status = jnp.where(prior != OK, prior, status)
    active = status == OK
    t1 = jnp.where(active, t0 + domain.max_duration, t0)

    # The guard's bisection stops when its bracket is a few floats of t wide and
    # |value| is below event_tol (_root_finder). So each condition is divided by max(1, |its value at entry|) (a
    # guard in newtons rounds at ~1e-13 N) and, in _armed, multiplied by arm_time:
    # in the arming window the ramp's slope is 1 / arm_time, and unscaled the value
    # would move by ulp(t) / arm_time (1e-10 at t = 0.5) between adjacent floats of
    # t. A positive constant changes neither the event time nor its derivative.
    scales = jax.lax.stop_gradient(jnp.maximum(1.0, jnp.abs(jnp.stack(at_entry))))
    scales = jnp.where(jnp.isfinite(scales), scales, 1.0)
    conds = (_root_derivative_only(_armed(fns[0], 0, -1.0, solver.arm_time)),) + tuple(
        _fired(_armed(f, i, +1.0, solver.arm_time)) for i, f in enumerate(fns) if i > 0
    )
    event = dfx.Event(
        conds,
        root_finder=_root_finder(solver),
        direction=tuple(False for _ in conds),
    )
    term = dfx.ODETerm(lambda t, x, args: domain.vector_field(t, x, *args[:2]))
    sol = _solve(term, t0, t1, x0, (entry, p, scales), solver, dfx.SaveAt(t1=True), event)
    t, x = sol.ts[-1], sol.ys[-1]
    fired = sol.result == dfx.RESULTS.event_occurred
    mask = sol.event_mask
    # A failure that fired ends the domain (in a step known, at a time known to
    # within that step); a guard needs its exact time (its reset follows): if its
    # root find failed to converge, solver_failed.
    out = jnp.where(sol.result == dfx.RESULTS.successful, CODE["time_limit"], CODE["solver_failed"])
    for (name, _), m in reversed(list(zip(domain.failures, mask[1:]))):
        out = jnp.where(m, CODE[name], out)
    out = jnp.where(fired & mask[0], OK, out)
    # Two events inside one step: the guard wins the tie (diffrax #639), so re-check;
    # a failure still standing at a time limit is the more specific answer.
    late = _first_failure(domain, t, x, entry, p, tol)
    out = jnp.where((out == OK) | ((out == CODE["time_limit"]) & (late != OK)), late, out)
    out = jnp.where(jnp.all(jnp.isfinite(x)) & jnp.isfinite(t), out, CODE["nonfinite"])
    status = jnp.where(active, out, status)
    return Flow(t, x, status, entry, sol.stats["num_steps"])


class StepInfo(eqx.Module):
    """What happened in one step: per-domain arrays are ``(k,)`` over the domains
    ``first, ..., last`` of the cycle that the step ran through."""

    status: Array  # int code, first failure of the step
    failed_domain: Array  # index (in the cycle) of the domain that failed, -1 if none
    t_entry: Array  # (k,) entry time of each domain (step starts at 0)
    durations: Array  # (k,)
    x_entry: tuple  # entry state of each domain
    x_exit: tuple  # exit state of each domain (before its reset)
    num_steps: Array  # (k,) solver steps
    first: int = eqx.field(static=True, default=0)  # cycle index of the first domain


class _ActiveRMS(eqx.Module):
    """The RMS norm over a domain's own ``n`` state components of a padded state
    (its padding is zero): what ``optimistix.rms_norm`` gives on the unpadded one."""

    n: Array

    def __call__(self, x):
        return optx.two_norm(x) / jnp.sqrt(self.n)


def _arm(g, f, t, args):
    """A domain's guard ``()`` and failures ``(F,)`` armed and scaled as
    :func:`_armed` (``args`` as :func:`flow_mode` passes them)."""
    scales, t0, arm_time = args[4:]
    ramp = jnp.maximum(0.0, 1.0 - (t - t0) / arm_time)
    return g / scales[0] - ramp, f / scales[1:] + ramp


def _read(modes, d, t, x, memory, p, derivative: bool):
    """Domain ``d``'s ``(guard, failures)`` at ``(t, x)``. Without ``derivative`` (the
    checks at the start and after each step, and the statuses at the end): of
    stop-gradient inputs, and each made to depend on the other by a select between
    two equal values (which XLA folds away). JAX prunes a jitted function to the
    outputs each call site uses, one copy per pattern: read together, those
    evaluations are one copy of the closed loop, not three (the biped's ``step``
    12,996 -> 11,171 lines)."""
    if derivative:
        return modes.conditions(d, t, x, memory, p)
    g, f = modes.conditions(d, *jax.lax.stop_gradient((t, x, memory, p)))
    return jnp.where(jnp.isfinite(jnp.sum(f)), g, g), jnp.where(jnp.isfinite(g), f, f)


def _mode_armed(t, y, args, derivative: bool):
    modes, d, memory, p = args[:4]
    return _arm(*_read(modes, d, t, y, memory, p, derivative), t, args)


def _mode_guard(t, y, args, root: bool = True, **kwargs):
    """The guard's event condition, in seconds of ramp (see :func:`_armed`); with a
    derivative in the root find only."""
    return args[-1] * _mode_armed(t, y, args, derivative=root)[0]


def _mode_failures(t, y, args, **kwargs):
    """Whether any of a domain's armed, scaled failures is at or below zero: one
    boolean condition for all of them (which one, the caller finds at the end).
    Apart from the guard, whose arming starts it at or below zero: inside the
    minimum that would hide a failure crossing in the first step."""
    return jnp.min(_mode_armed(t, y, args, derivative=False)[1]) <= 0.0


def _mode_term(t, x, args):
    modes, d, memory, p = args[:4]
    return modes.vector_field(d, t, x, memory, p)


def _mode_norm(modes, d) -> _ActiveRMS:
    return _ActiveRMS(2.0 * jnp.asarray(modes.dims, float)[d])


def flow_mode(modes, d, t0, x0: Array, p, solver: Solver, prior=OK) -> Flow:
    """:func:`flow` for domain ``d`` (traced) of a mode table; ``x0`` padded.

    Two event conditions: the guard, and whether the least armed value of the
    failures is at or below zero (the dynamics are traced into them whatever the
    number of failures). At the end the conditions are evaluated once more: the
    least failure names the failure."""
    t0 = jnp.asarray(t0, float)
    tol, names = solver.failure_tol, modes.failures
    memory, (g0, f0) = modes.enter(d, t0, x0, p)
    status = _first(names, f0, tol)  # entry checks: the first failure violated, then the guard
    status = jnp.where((status == OK) & (g0 < -tol), CODE["guard_order"], status)
    status = jnp.where(prior != OK, prior, status)
    active = status == OK
    t1 = jnp.where(active, t0 + modes.max_duration, t0)
    # scaled by max(1, |value at entry|) (see flow)
    scales = jax.lax.stop_gradient(jnp.maximum(1.0, jnp.abs(jnp.concatenate([g0[None], f0]))))
    scales = jnp.where(jnp.isfinite(scales), scales, 1.0)
    event = dfx.Event((_root_derivative_only(_mode_guard), _mode_failures),
                      root_finder=_root_finder(solver),
                      direction=(False, False))
    args = (modes, d, memory, p, scales, t0, solver.arm_time)
    sol = _solve(dfx.ODETerm(_mode_term), t0, t1, x0, args, solver, dfx.SaveAt(t1=True), event,
                 _mode_norm(modes, d))
    t, x = sol.ts[-1], sol.ys[-1]
    g, f = _read(modes, d, t, x, memory, p, derivative=False)  # for statuses
    which = jnp.argmin(_arm(g, f, t, args)[1])  # the failure that crossed
    named = jnp.asarray(CODE["solver_failed"])
    for i in reversed(range(len(names))):
        named = jnp.where(which == i, CODE[names[i]], named)
    fired = sol.result == dfx.RESULTS.event_occurred
    guard, failed = sol.event_mask
    # a failure that fired is named; a guard whose root find did not converge is
    # solver_failed (it needs its exact time: its reset follows)
    out = jnp.where(sol.result == dfx.RESULTS.successful, CODE["time_limit"], CODE["solver_failed"])
    out = jnp.where(failed, named, out)
    out = jnp.where(fired & guard, OK, out)
    late = _first(names, f, tol)  # a failure still standing at the guard or the time limit
    out = jnp.where((out == OK) | ((out == CODE["time_limit"]) & (late != OK)), late, out)
    out = jnp.where(jnp.all(jnp.isfinite(x)) & jnp.isfinite(t), out, CODE["nonfinite"])
    status = jnp.where(active, out, status)
    return Flow(t, x, status, Entry(t0, x0, memory), sol.stats["num_steps"])


def _through_modes(model: HybridModel, x: Array, p, solver: Solver, first: int, status):
    """:func:`through` on the model's mode table: one ``fori_loop`` over the
    domains ``first ... k-1`` around one ``diffeqsolve``."""
    modes, k = model.modes, len(model.domains)
    xp = modes.pad(x, first)
    zeros = jnp.zeros(k - first)
    states = jnp.zeros((k - first, xp.shape[0]))

    def body(i, carry):
        t, x, status, failed, t_entry, durations, x_entry, x_exit, nsteps = carry
        f = flow_mode(modes, i, t, x, p, solver, status)
        j = i - first
        failed = jnp.where((status == OK) & (f.status != OK), i, failed)
        carry = (f.t, modes.reset(i, f.x, p), f.status, failed, t_entry.at[j].set(t),
                 durations.at[j].set(f.t - t), x_entry.at[j].set(x), x_exit.at[j].set(f.x),
                 nsteps.at[j].set(f.num_steps))
        return carry

    init = (jnp.asarray(0.0), xp, status, jnp.where(status == OK, -1, first), zeros, zeros,
            states, states, jnp.zeros(k - first, int))
    _, _, status, failed, t_entry, durations, x_entry, x_exit, nsteps = jax.lax.fori_loop(
        first, k, body, init)
    unpad = lambda xs: tuple(modes.unpad(xs[j], first + j) for j in range(k - first))
    info = StepInfo(status, failed, t_entry, durations, unpad(x_entry), unpad(x_exit), nsteps, first)
    return info.x_exit[-1], info


def through(model: HybridModel, x: Array, p, solver: Solver, first: int, status):
    """Flow from domain ``first`` (entry state ``x``) to the end of the cycle."""
    if model.modes is not None:
        return _through_modes(model, x, p, solver, first, status)
    t = jnp.asarray(0.0)
    failed = jnp.where(status == OK, -1, first)
    t_entry, durations, x_entry, x_exit, nsteps = [], [], [], [], []
    for i in range(first, len(model.domains)):
        domain = model.domains[i]
        f = flow(domain, t, x, p, solver, status)
        failed = jnp.where((status == OK) & (f.status != OK), i, failed)
        status = f.status
        t_entry.append(t)
        durations.append(f.t - t)
        x_entry.append(x)
        x_exit.append(f.x)
        nsteps.append(f.num_steps)
        t = f.t
        if i < len(model.domains) - 1:
            x = domain.reset(f.x, p)
    info = StepInfo(
        status, failed, jnp.stack(t_entry), jnp.stack(durations), tuple(x_entry),
        tuple(x_exit), jnp.stack(nsteps), first,
    )
    return f.x, info


def step(model: HybridModel, z: Array, p, solver: Solver, prior=None) -> tuple[Array, StepInfo]:
    """The step map ``P: z -> z'`` on the Poincare section.

    **Arguments:** ``model``; section state ``z`` ``(s,)``; parameters ``p``; ``solver``;
    ``prior``: a batched lane's status so far (``()``; not ``OK``: nothing is
    integrated and ``z`` is kept), ``None`` for a plain step.

    **Returns:** ``(z', info)``: ``z'`` ``(s,)`` (on failure ``z`` itself) and the
    step's :class:`StepInfo` (``status`` names a failure, ``durations`` per domain).
    """
    status = jnp.where(jnp.all(jnp.isfinite(z)), OK, CODE["nonfinite"])
    if prior is not None:
        status = jnp.where(prior != OK, prior, status)
    x = model.domains[-1].reset(model.section.embed(z, p), p)
    x_end, info = through(model, x, p, solver, 0, status)
    return jnp.where(info.status == OK, model.section.project(x_end, p), z), info


@eqx.filter_jit
def approach(model: HybridModel, first: int, x: Array, p, solver: Solver):
    """From a state inside a domain (not on the section) to the first return.

    **Arguments:** ``model``; ``first``: the cycle index of the domain ``x`` is in;
    ``x`` ``(2n,)`` that domain's state; ``p``; ``solver``.

    **Returns:** ``(z (s,), StepInfo)``; on failure ``z`` is zeros (NaN-free)."""
    status = jnp.where(jnp.all(jnp.isfinite(x)), OK, CODE["nonfinite"])
    x_end, info = through(model, x, p, solver, first, status)
    z = model.section.project(x_end, p)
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


SAMPLES = 128  # the sampling programs' width: n <= 128 samples are the first n of 128


def trajectory(model: HybridModel, info: StepInfo, p, solver: Solver, n: int = 60):
    """Dense samples of one step, re-integrated domain by domain to the recorded
    exit times.

    **Arguments:** ``model``; ``info``: the step's :class:`StepInfo`; ``p``;
    ``solver``; ``n``: samples per domain.

    **Returns:** a list, one per domain that ran, of ``(i, ts (n,), xs (n, 2m),
    outputs)``: the domain's cycle index, times, states and its outputs (a dict of
    ``(n, ...)`` arrays). Up to :data:`SAMPLES` samples, one program serves every
    ``n`` (the times end in copies of the last; the solver's steps do not depend on
    where it saves), and on a mode table one program every domain."""
    out, width = [], max(n, SAMPLES)
    for j, t0 in enumerate(info.t_entry):
        i = info.first + j
        domain, dur = model.domains[i], info.durations[j]
        if i > int(info.failed_domain) >= 0:
            break
        ts = t0 + dur * jnp.linspace(0.0, 1.0, n)
        wide = jnp.concatenate([ts, jnp.full(width - n, ts[-1])])
        if model.modes is None:
            xs = sample_domain(domain, t0, info.x_entry[j], wide, p, solver)
            outs = sample_outputs(domain, t0, info.x_entry[j], wide, xs, p)
        else:  # one program for every domain
            modes = model.modes
            xs, outs = sample_mode_outputs(modes, jnp.asarray(i), t0, modes.pad(info.x_entry[j], i), wide, p, solver)
            xs, outs = jax.vmap(lambda x: modes.unpad(x, i))(xs), modes.own_outputs(i, outs)
        out.append((i, ts, xs[:n], {k: v[:n] for k, v in outs.items()}))
    return out


@eqx.filter_jit
def sample_outputs(domain: Domain, t0, x0, ts, xs, p) -> dict:
    """``domain``'s outputs (a dict of ``(len(ts), ...)`` arrays) at the states ``xs``
    ``(len(ts), 2n)`` at the times ``ts``, entered at ``t0`` in ``x0``: one compiled
    program per domain (eagerly, each of its operations would compile on its own)."""
    entry = domain.entry(t0, x0, p)
    return jax.vmap(lambda t, x: domain.outputs(t, x, entry, p))(ts, xs)


@eqx.filter_jit
def sample_mode_outputs(modes, d, t0, x0, ts, p, solver: Solver):
    """:func:`sample_mode` and the table's outputs (:meth:`jaxwalk.hybrid.Modes.outputs`,
    every domain's entries) at its samples: ``(xs (len(ts), 2n), outputs)``, one
    program for every domain ``d`` (traced)."""
    xs = sample_mode(modes, d, t0, x0, ts, p, solver)
    memory = modes.enter(d, t0, x0, p)[0]
    return xs, jax.vmap(lambda t, x: modes.outputs(d, t, x, memory, p))(ts, xs)


@eqx.filter_jit
def sample_domain(domain: Domain, t0, x0, ts, p, solver: Solver):
    """States ``(len(ts), 2n)`` of ``domain`` at the times ``ts``, entered at ``t0`` in
    ``x0`` (the dense output of plots and sampled gait quantities)."""
    entry = domain.entry(t0, x0, p)
    term = dfx.ODETerm(lambda t, x, args: domain.vector_field(t, x, *args))
    return _solve(term, t0, ts[-1], x0, (entry, p), solver, dfx.SaveAt(ts=ts)).ys


@eqx.filter_jit
def sample_mode(modes, d, t0, x0, ts, p, solver: Solver):
    """:func:`sample_domain` for domain ``d`` (traced) of a mode table; padded states."""
    memory = modes.enter(d, t0, x0, p)[0]
    return _solve(dfx.ODETerm(_mode_term), t0, ts[-1], x0, (modes, d, memory, p), solver,
                  dfx.SaveAt(ts=ts), norm=_mode_norm(modes, d)).ys
