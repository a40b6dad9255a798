"""A gait as a differentiable function of its parameters.

``fixed_point`` is ``z*(p)`` with ``P(z*, p) = z*``, found by Newton and
differentiated by the implicit function theorem (``optimistix.ImplicitAdjoint``:
``dz*/dp = (I - dP/dz)^{-1} dP/dp``, one linear solve, Newton is not unrolled).
``quantities`` evaluates gait quantities at a section state; composed with
``fixed_point`` they are functions of ``p`` that ``jax.jacfwd`` differentiates
(forward mode throughout: the event solves use ``diffrax.ForwardMode``).

Quantities (all scalars; see :func:`known_quantities`): ``spectral_radius`` (of
``dP/dz``, by ``jacfwd``; its derivative comes from JAX's eigenvalue JVP),
``period``, ``step_length``, ``speed``, ``duration_<d>`` and ``share_<d>`` for
each domain ``d``, ``margin_<failure>`` (the least value of each failure function
over the step: how far the gait is from falling, scuffing ...), ``cost_of_transport`` (``int sum_j |u_j w_j| dt / (m g L)``
over the step, trapezoidal on ``samples`` points per domain; ``w = B^T qd`` the
joint rates) and whatever the model's ``measures`` adds (the biped: human timing
error and ground-reaction margins). ``basin_radius`` (:mod:`jaxwalk.analysis.lyapunov`)
from ``dP/dz``, the failure margins and their derivatives in the state.
"""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.custom_derivatives import SymbolicZero
from jaxtyping import Array

from ..hybrid.graph import HybridModel
from ..quantity_names import GENERIC, SECOND_ORDER, failures, known_quantities  # noqa: F401  (re-exported)
from .fixedpoint import linearise
from .lyapunov import invariant_radius
from ..simulate import Solver, sample_mode, step
from ..status import OK


def _sampled(S: dict, k: str):
    """Every sample of ``k`` over the step but each domain's entry one (a failure
    may start at 0 by design there, armed by a ramp); the exit counts (a knee that
    comes back to straight just before a guard is the margin that matters)."""
    return jnp.concatenate([o[k][1:] for _, o in S.values() if k in o])


def _least(S: dict, k: str):
    """The least sampled ``k`` over the step (:func:`_sampled`)."""
    return jnp.min(_sampled(S, k))


def _visit_samples(model: HybridModel, info, p, solver: Solver, n: int):
    """:func:`samples` of a graph table: ``{"v<j>": (ts (n,), outputs)}`` for each of
    its ``T`` visits, every output and every failure margin of the table's modes
    (each mode checks them all), and ``mode`` and ``valid`` ``(n,)``; a visit that was
    not made has ``ts`` all at its start (it adds nothing to an integral) and its
    margins at ``inf`` (nothing to a least value)."""
    modes = model.table
    valid = info.modes >= 0
    ds = jnp.maximum(info.modes, 0)
    ts = info.t_entry[:, None] + info.durations[:, None] * jnp.linspace(0.0, 1.0, n)[None, :]
    xs = jax.vmap(lambda d, t0, x, t: sample_mode(modes, d, t0, x, t, p, solver))(ds, info.t_entry, info.x_entry, ts)

    def at(d, t0, x_in, t, x):
        memory = modes.enter(d, t0, x_in, p)[0]
        return modes.conditions(d, t, x, memory, p)[1], modes.outputs(d, t, x, memory, p)

    fs, outs = jax.vmap(jax.vmap(at, (None, None, None, 0, 0)))(ds, info.t_entry, info.x_entry, ts, xs)
    out = {}
    for j in range(info.modes.shape[0]):
        o = {k: v[j] for k, v in outs.items()}
        o.update({f"margin_{f}": jnp.where(valid[j], fs[j, :, i], jnp.inf) for i, f in enumerate(modes.failures)})
        o.update(mode=jnp.full(n, ds[j]), valid=jnp.full(n, valid[j]))
        out[f"v{j}"] = (ts[j], o)
    return out


def basin_ingredients(model: HybridModel, z: Array, p, solver: Solver, n: int = 41):
    """``(dP/dz (s, s), m (K,), dm/dz (K, s), owner (K,))`` at ``z``: ``m`` every
    sample of every failure function along the step from ``z`` (:func:`_sampled`),
    ``owner`` the index of its failure in :func:`failures` (a numpy array): one
    forward-mode program. Each sample is its own margin, not only the least one: a
    sample that is not the least at ``z`` but falls fast with the state (a second
    dip of the knee angle) is what fails first under a perturbation."""
    return _ingredients(model, z, p, solver, n)[:4]


def _ingredients(model, z, p, solver, n):
    """:func:`basin_ingredients`, then the step's ``(z1, info)`` and its samples
    (:func:`samples`)."""
    solver = solver.replace(adjoint="forward")
    names = failures(model)

    def f(z_):
        z1, info = step(model, z_, p, solver)
        S = samples(model, info, p, solver, n)
        ms = [_sampled(S, f"margin_{k}") for k in names]
        return (z1, ms), (ms, (z1, info), S)

    (J, Gs), (ms, out, S) = jax.jacfwd(f, has_aux=True)(z)
    owner = np.repeat(np.arange(len(names)), [x.shape[0] for x in ms])
    return J, jnp.concatenate(ms), jnp.concatenate(Gs), owner, out, S


def basin_radius(J: Array, m: Array, G: Array, owner, basin: tuple | None = None) -> Array:
    """``basin_radius`` from :func:`basin_ingredients`' output and ``basin = (scale (s,),
    use (k,) bool)`` (default ones and every failure)."""
    scale, use = (jnp.ones(J.shape[0]), jnp.ones(int(np.max(owner)) + 1, bool)) if basin is None else basin
    return invariant_radius(J, m, G, scale, jnp.asarray(use)[owner])


def fixed_point(model: HybridModel, z0: Array, p, solver: Solver, tol: float = 1e-10,
                max_iter: int = 40):
    """``(z* (s,), newton_steps)``: Newton from ``z0`` on ``F(z, p) = P(z, p) - z``;
    differentiable in ``p`` by the IFT. A failed step is NaN (no root there), so a
    guess that leaves the gait gives a non-finite or non-converged ``z*``: check it
    with :func:`jaxwalk.analysis.find_gait`; its derivative is then zero, never NaN.

    Newton (``tol / 100``, as :func:`jaxwalk.analysis.newton`) runs
    undifferentiated; a second root find that starts at its answer and evaluates
    nothing (``_Found``) carries the IFT (optimistix differentiates any root find
    implicitly). Newton has converged if its rule is met or, as the host Newton's
    floor, its last residual is within ``tol``. Where it failed, that second problem is ``z - z_newton`` (finite
    derivatives), because the IFT's linear solve refuses non-finite operators."""
    solver = solver.replace(adjoint="forward")
    residual = _newton_residual(model, solver)

    def F(z, p_):
        r = residual(z, p_)
        return r, r  # aux: the residual where Newton last evaluated it

    newton = optx.Newton(rtol=tol * 1e-2, atol=tol * 1e-2)
    sol = optx.root_find(F, newton, jax.lax.stop_gradient(z0), args=jax.lax.stop_gradient(p),
                         has_aux=True, max_steps=max_iter, throw=False)
    z = jax.lax.stop_gradient(sol.value)
    # converged by Newton's rule, or at the map's rounding floor (its last residual
    # within tol, where tol / 100 lies below the integrator's noise in P)
    floor = jnp.max(jnp.abs(sol.aux)) <= tol
    ok = ((sol.result == optx.RESULTS.successful) | floor) & jnp.all(jnp.isfinite(z))

    def G(y, args):
        p_, ok_, z_ = args
        return jnp.where(ok_, _residual(y, *step(model, y, p_, solver)), y - z_)

    implicit = optx.root_find(G, _Found(), z, args=(p, ok, z), throw=False, adjoint=optx.ImplicitAdjoint())
    return implicit.value, sol.stats["num_steps"]


def _residual(z, z1, info):
    """``P(z) - z`` from the step ``(z1, info)`` from ``z``; NaN where it failed."""
    return jnp.where(info.status == OK, z1 - z, jnp.nan)


def _newton_residual(model: HybridModel, solver: Solver):
    """Newton's ``F(z, p) = P(z, p) - z`` (NaN where the step fails), whose
    derivative in ``z`` is the Jacobian computed with it by one forward-mode solve
    (:func:`jaxwalk.analysis.linearise`). Linearising the map instead solves it
    twice per Newton step: its primal, then its tangent with the primal again. It
    has no derivative in ``p`` (``fixed_point``'s is the IFT's, on ``step``)."""
    def value_and_jac(z, p):
        J, z1, info = linearise(model, z, p, solver)
        return _residual(z, z1, info), jnp.where(info.status == OK, J - jnp.eye(z.shape[0]), jnp.nan)

    @jax.custom_jvp
    def F(z, p):
        return value_and_jac(z, p)[0]

    def jvp(primals, tangents):
        (z, p), (dz, dp) = primals, tangents
        if not all(isinstance(t, SymbolicZero) for t in jax.tree_util.tree_leaves(
                dp, is_leaf=lambda t: isinstance(t, SymbolicZero))):
            raise NotImplementedError("Newton's residual is differentiated in the state only")
        r, Jr = value_and_jac(z, p)
        return r, jnp.zeros_like(r) if isinstance(dz, SymbolicZero) else Jr @ dz

    F.defjvp(jvp, symbolic_zeros=True)
    return F


class _Found(optx.AbstractRootFinder):
    """The root finder of a root already found: it returns its start and evaluates
    nothing, so that ``optimistix.ImplicitAdjoint`` carries the implicit function
    theorem at that point without a second solver (a zero-step Newton's body, the
    map and its Jacobian, is compiled although it never runs)."""

    rtol: float = 0.0
    atol: float = 0.0
    norm = staticmethod(optx.max_norm)

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        return None

    def step(self, fn, y, args, options, state, tags):
        return y, state, None

    def terminate(self, fn, y, args, options, state, tags):
        return jnp.array(True), optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


def mode_durations(model: HybridModel, info) -> Array:
    """The time in each mode over the step ``info``, ``(modes,)`` (a cycle: its
    visits' own durations)."""
    if model.table.cycle:
        return info.durations
    valid = info.modes >= 0
    k = len(model.domain_names)
    return jnp.zeros(k).at[jnp.maximum(info.modes, 0)].add(jnp.where(valid, info.durations, 0.0))


def samples(model: HybridModel, info, p, solver: Solver, n: int):
    """``{mode: (ts (n,), outputs dict of (n, ...))}`` along the step ``info`` of a
    cycle (differentiable: dense solves in forward mode); the outputs include each
    failure function of the mode as ``margin_<name>``. One dense solve, ``vmap``-ed
    over the step's visits, and the failure margins and the outputs from the
    table's conditions and outputs (each traced once, not once per mode). On a
    graph table (:func:`_visit_samples`) the keys are the visits."""
    modes, first = model.table, info.first
    if not modes.cycle:
        return _visit_samples(model, info, p, solver, n)
    idx = range(first, first + info.modes.shape[0])
    ts = info.t_entry[:, None] + info.durations[:, None] * jnp.linspace(0.0, 1.0, n)[None, :]
    x0, ds = info.x_entry, jnp.arange(first, first + len(idx))
    dense = jax.vmap(lambda d, t0, x, t: sample_mode(modes, d, t0, x, t, p, solver))
    xs = dense(ds, info.t_entry, x0, ts)  # (k, n, 2N)

    def at(d, t0, x_in, t, x):  # the failures' margins and the outputs
        memory = modes.enter(d, t0, x_in, p)[0]
        return modes.conditions(d, t, x, memory, p)[1], modes.outputs(d, t, x, memory, p)

    fs, outs = jax.vmap(jax.vmap(at, (None, None, None, 0, 0)))(ds, info.t_entry, x0, ts, xs)  # (k, n, ...)
    out = {}
    for j, i in enumerate(idx):
        o = modes.own_outputs(i, {k: v[j] for k, v in outs.items()}, p)
        o.update({f"margin_{f}": fs[j, :, modes.failures.index(f)] for f in modes.mode_failures(i)})
        out[modes.names[i]] = (ts[j], o)
    return out


def quantities(model: HybridModel, z: Array, p, solver: Solver, names: tuple[str, ...],
               n: int = 41, basin: tuple | None = None) -> tuple[dict[str, Array], dict]:
    """``({name: scalar}, extra)`` at the section state ``z`` (a fixed point, for
    gait quantities). Only what ``names`` needs is computed. ``extra`` holds the
    step's ``status``, its end state ``next`` (one step from ``z``) and, if the
    spectral radius was asked for, ``eigenvalues`` (complex, unsorted). ``basin = (scale (s,), use (k,) bool)`` (default ones and
    every failure): ``basin_radius``'s perturbation units and the margins it counts
    (:func:`failures` order)."""
    solver = solver.replace(adjoint="forward")
    known = known_quantities(model)
    for k in names:
        if k not in known:
            raise ValueError(f"unknown gait quantity {k!r} for {model.name}; known: {', '.join(known)}")
    # one step serves every quantity: its Jacobian, where one is asked for, comes
    # from the same forward-mode solve (and basin_radius's samples with it)
    if "basin_radius" in names:
        J, m, G, owner, (z1, info), S = _ingredients(model, z, p, solver, n)
    elif "spectral_radius" in names:
        (J, z1, info), S = linearise(model, z, p, solver), None
    else:
        (z1, info), S = step(model, z, p, solver), None
    period = jnp.sum(info.durations)
    length = model.step_length(info, p)
    q = {"period": period, "step_length": length, "speed": length / period}
    for d, dur in zip(model.domain_names, mode_durations(model, info)):
        q[f"duration_{d}"], q[f"share_{d}"] = dur, dur / period
    extra = {"status": info.status, "next": z1}
    if "basin_radius" in names:
        q["basin_radius"] = basin_radius(J, m, G, owner, basin)
    if "spectral_radius" in names:
        ev = jnp.linalg.eigvals(J)
        q["spectral_radius"] = jnp.max(jnp.abs(ev))
        extra["eigenvalues"] = ev
    sampled = [k for k in names if k not in q]
    if sampled:
        S = samples(model, info, p, solver, n) if S is None else S
        if "cost_of_transport" in names:
            work = sum(jnp.trapezoid(jnp.sum(jnp.abs(o["joint_power"]), axis=-1), ts)
                       for ts, o in S.values())
            q["cost_of_transport"] = work / (model.weight(p) * length)
        for k in names:
            if k.startswith("margin_"):
                q[k] = _least(S, k)
        if model.measures is not None and any(k in dict(model.measures.docs) for k in names):
            q.update(model.measures(S, info, p))
    return {k: q[k] for k in names}, extra
