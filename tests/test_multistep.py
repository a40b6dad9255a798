"""The Adams PECE solver (jaxwalk.multistep), tested as diffrax tests its solvers:
convergence order, exactness on polynomials, vmap, forward-mode derivatives,
events, its cost in evaluations, and one step map of the compass; the behaviour
both multistep solvers share (vmap, jacfwd, the compass, jaxwalk's adjoint check)
for Adams and BDF (whose own tests are tests/test_bdf.py)."""

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import jaxwalk as jw
from jaxwalk import models, simulate
from jaxwalk.multistep import BDF, Adams, integration_weights

A = jnp.array([[-0.1, 1.0], [-1.0, -0.1]])  # a damped rotation: y(t) = expm(A t) y0
Y0 = jnp.array([1.0, 0.5])
LINEAR = dfx.ODETerm(lambda t, y, args: A @ y)


def exact(t):
    return jax.scipy.linalg.expm(A * t) @ Y0


def seeded(solver, f, y, t0, dts):
    """A full history for ``solver``: the exact ``f(t, y(t))`` at ``t0`` and the past
    times ``t0 - cumsum(dts)`` (as if it had run with those steps)."""
    ts = t0 - jnp.concatenate([jnp.zeros(1), jnp.cumsum(jnp.asarray(dts, float))])[: solver.history]
    fs = jnp.stack([f(t, y(t)) for t in ts])
    full = jnp.asarray(solver.history, jnp.int32)
    return ts, fs, full, full  # every value valid, the order the highest


@pytest.mark.parametrize("order", [3, 5])
def test_constant_steps_converge_at_the_methods_order(order):
    """With a full (exact) history, halving a constant step divides the global
    error by 2^order (the order held: variable_order off)."""
    solver = Adams(order, variable_order=False)

    @jax.jit
    def error(dt):
        state = seeded(solver, lambda t, y: A @ y, exact, 0.0, [dt] * solver.history)
        sol = dfx.diffeqsolve(LINEAR, solver, 0.0, 4.0, dt, Y0, solver_state=state,
                              stepsize_controller=dfx.ConstantStepSize(), max_steps=1000)
        return jnp.max(jnp.abs(sol.ys[-1] - exact(4.0)))

    errors = [float(error(4.0 / n)) for n in (20, 40, 80)]
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(rates - order) < 0.35), (errors, rates)


def test_error_is_proportional_to_the_tolerance_with_a_pid_controller():
    """From a cold start (the order ramping up from 2): the error at t = 10 follows
    rtol over six decades, and the steps grow as rtol^(-1/order)."""
    out = {}
    for rtol in (1e-6, 1e-8, 1e-10, 1e-12):
        sol = dfx.diffeqsolve(LINEAR, Adams(), 0.0, 10.0, None, Y0, max_steps=100_000,
                              stepsize_controller=dfx.PIDController(rtol=rtol, atol=rtol / 100))
        out[rtol] = (float(jnp.max(jnp.abs(sol.ys[-1] - exact(10.0)))), int(sol.stats["num_accepted_steps"]))
    errs = np.array([e for e, _ in out.values()])
    ratio = errs / np.array(list(out))
    assert np.all(ratio < 10) and ratio.max() / ratio.min() < 10, out
    steps = np.array([s for _, s in out.values()])
    growth = steps[1:] / steps[:-1]  # per factor 100 of rtol: 100^(1/5) = 2.5
    assert np.all((growth > 1.8) & (growth < 3.5)), out


@pytest.mark.parametrize("order", [2, 4, 6])
def test_exact_for_polynomials_up_to_the_order_with_uneven_steps(order):
    """y' = p(t) of degree order - 1 (y of degree order) is integrated exactly, over
    uneven steps from an uneven history, and so is the dense output between them
    (the order held: variable_order off)."""
    rng = np.random.default_rng(order)
    coeffs = jnp.asarray(rng.normal(size=order))  # p, highest degree first
    p = lambda t: jnp.polyval(coeffs, t)
    y = lambda t: jnp.atleast_1d(jnp.polyval(jnp.polyint(coeffs), t))
    term = dfx.ODETerm(lambda t, y_, args: jnp.atleast_1d(p(t)))
    solver = Adams(order, variable_order=False)
    ts = jnp.asarray(np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.3, 12))]))
    state = seeded(solver, lambda t, y_: jnp.atleast_1d(p(t)), y, 0.0, rng.uniform(0.05, 0.3, 6))
    mid = 0.5 * (ts[1:] + ts[:-1])
    sol = dfx.diffeqsolve(term, solver, ts[0], ts[-1], None, y(0.0), solver_state=state,
                          stepsize_controller=dfx.StepTo(ts), saveat=dfx.SaveAt(ts=jnp.sort(jnp.concatenate([ts, mid]))))
    want = jnp.stack([y(t) for t in sol.ts])
    np.testing.assert_allclose(sol.ys, want, rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(want))))


def test_integration_weights_ignore_the_nodes_past_the_count():
    nodes = jnp.array([1.0, 0.0, -0.7, -1.9, 123.0, np.nan])
    w = integration_weights(nodes, 4, 1.0)
    assert bool(jnp.all(w[4:] == 0))
    for degree in range(4):  # exact for cubics on the four valid nodes
        np.testing.assert_allclose(w @ jnp.nan_to_num(nodes) ** degree, 1 / (degree + 1), atol=1e-14)


def test_two_evaluations_per_step():
    """The vector field, counted: 1 at init, then 2 per step, accepted or rejected
    (diffrax's first step size is 0.01 here: it evaluates the field only for an
    unwrapped ODETerm)."""
    calls = []

    def f(t, y, args):
        jax.debug.callback(lambda: calls.append(1))
        return A @ y

    sol = dfx.diffeqsolve(dfx.ODETerm(f), Adams(), 0.0, 10.0, None, Y0,
                          stepsize_controller=dfx.PIDController(rtol=1e-8, atol=1e-10))
    jax.effects_barrier()
    assert len(calls) == 1 + 2 * int(sol.stats["num_steps"]), (len(calls), sol.stats)


def test_last_evaluation_is_the_field_at_the_steps_end_point():
    """``Adams.last_evaluation`` of a step's new state is the vector field at
    ``(t1, y1)``, the corrected value (what the next step starts from)."""
    solver = Adams()
    state = solver.init(LINEAR, 0.0, 0.1, Y0, None)
    for t0 in (0.0, 0.1, 0.2):  # the order ramping up
        y1, _, _, state, _ = solver.step(LINEAR, t0, t0 + 0.1, Y0 if t0 == 0.0 else y1, None, state, False)
        np.testing.assert_array_equal(solver.last_evaluation(state), A @ y1)


def test_a_jump_restarts_the_history():
    """``made_jump`` at t0 discards the history passed in: the solve is a cold start's.
    (An array: diffrax 0.7.2 holds a Python ``True`` static, and then, under a
    controller that accepts every step statically, passes it to every step.)"""
    solver = Adams()
    kw = dict(stepsize_controller=dfx.ConstantStepSize())
    cold = dfx.diffeqsolve(LINEAR, solver, 0.0, 3.0, 0.1, Y0, **kw)
    junk = (jnp.linspace(0.0, -1.0, solver.history), jnp.full((solver.history, 2), 7.0),
            jnp.asarray(solver.history, jnp.int32), jnp.asarray(solver.history, jnp.int32))
    jumped = dfx.diffeqsolve(LINEAR, solver, 0.0, 3.0, 0.1, Y0, solver_state=junk, made_jump=jnp.asarray(True), **kw)
    wrong = dfx.diffeqsolve(LINEAR, solver, 0.0, 3.0, 0.1, Y0, solver_state=junk, made_jump=False, **kw)
    np.testing.assert_allclose(jumped.ys, cold.ys, rtol=0, atol=1e-15)
    assert float(jnp.max(jnp.abs(wrong.ys - cold.ys))) > 1e-3


@pytest.mark.parametrize("solver", [Adams(), BDF()], ids=["adams", "bdf"])
def test_vmap_over_lanes_of_different_step_counts_equals_each_lane_alone(solver):
    def solve(y0, t1):
        sol = dfx.diffeqsolve(LINEAR, solver, 0.0, t1, None, y0, saveat=dfx.SaveAt(t1=True),
                              stepsize_controller=dfx.PIDController(rtol=1e-9, atol=1e-11))
        return sol.ys[-1], sol.stats["num_steps"]

    y0s = jnp.array([[1.0, 0.5], [0.0, 2.0], [-3.0, 1.0]])
    t1s = jnp.array([1.0, 6.0, 13.0])
    batched, bsteps = jax.jit(jax.vmap(solve))(y0s, t1s)
    single = [jax.jit(solve)(y, t) for y, t in zip(y0s, t1s)]
    assert len(set(np.asarray(bsteps).tolist())) == 3
    for i, (y, n) in enumerate(single):
        assert int(n) == int(bsteps[i])
        np.testing.assert_allclose(batched[i], y, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("solver", [Adams(), BDF()], ids=["adams", "bdf"])
def test_jacfwd_through_diffeqsolve_matches_finite_differences(solver):
    """A pendulum; forward-mode through the adaptive solve against fourth-order
    central differences of solves at rtol 1e-12 (BDF: each step's root by the
    implicit function theorem; the solve's derivative is the ODE's to its error)."""
    term = dfx.ODETerm(lambda t, y, args: jnp.stack([y[1], -args * jnp.sin(y[0])]))

    @jax.jit
    def final(y0, g):
        sol = dfx.diffeqsolve(term, solver, 0.0, 5.0, None, y0, g, adjoint=dfx.ForwardMode(), max_steps=100_000,
                              stepsize_controller=dfx.PIDController(rtol=1e-12, atol=1e-13))
        return sol.ys[-1]

    y0, g = jnp.array([1.0, 0.2]), 2.0
    jac = jax.jacfwd(final, argnums=(0, 1))(y0, g)
    h = 1e-4

    def fd(fn):
        return (-fn(2 * h) + 8 * fn(h) - 8 * fn(-h) + fn(-2 * h)) / (12 * h)

    cols = [fd(lambda e, i=i: final(y0.at[i].add(e), g)) for i in range(2)]
    np.testing.assert_allclose(jac[0], jnp.stack(cols, axis=1), rtol=0, atol=1e-7)
    np.testing.assert_allclose(jac[1], fd(lambda e: final(y0, g + e)), rtol=0, atol=1e-7)


@pytest.mark.parametrize("solver", [Adams(), dfx.Tsit5()], ids=["adams", "tsit5"])
def test_event_time_from_the_dense_output(solver):
    """x(t) = cos t crossing -0.5 downwards, at 2 pi / 3: found by bisection on the
    dense output inside the step that brackets it, within 1e-12 of the true time at
    rtol 1e-12 (tsit5, diffrax's own interpolation, as a yardstick)."""
    term = dfx.ODETerm(lambda t, y, args: jnp.stack([y[1], -y[0]]))
    event = dfx.Event(lambda t, y, args, **kw: y[0] + 0.5,
                      root_finder=optx.Bisection(rtol=1e-15, atol=1e-15), direction=False)
    sol = dfx.diffeqsolve(term, solver, 0.0, 10.0, None, jnp.array([1.0, 0.0]), event=event,
                          stepsize_controller=dfx.PIDController(rtol=1e-12, atol=1e-14))
    assert sol.result == dfx.RESULTS.event_occurred
    err = abs(float(sol.ts[-1]) - 2 * np.pi / 3)
    assert err < 1e-12, err
    np.testing.assert_allclose(sol.ys[-1], [-0.5, -np.sqrt(3) / 2], atol=2e-12)


@pytest.mark.parametrize("method, within", [("adams", 1e-8), ("bdf", 5e-8)])
def test_compass_step_map_is_close_to_tsit5s(method, within):
    """At rtol 1e-10. BDF's error constants are larger than Adams's and it has no
    local extrapolation: its global error is 10-500 times rtol on tests/test_bdf.py's
    linear problem, whence its wider bound."""
    m = models.get("compass")
    p = m.Params()
    z = jnp.array([m.GUESS[c] for c in m.MODEL.section.coordinates])
    out = {}
    for name in ("tsit5", method):
        solver = jw.Solver(method=name, rtol=1e-10, atol=1e-12)
        z1, info = jax.jit(lambda z: jw.step(m.MODEL, z, p, solver))(z)
        assert int(info.status) == 0, name
        out[name] = (z1, int(jnp.sum(info.num_steps)))
    assert float(jnp.max(jnp.abs(out[method][0] - out["tsit5"][0]))) < within, out


def test_variable_order_takes_longer_steps_where_stability_limits_them():
    """y' = -5e4 (y - cos t): the step is held by the stability region, which is
    larger at lower orders; with variable_order the order drops and the steps grow."""
    term = dfx.ODETerm(lambda t, y, args: -5e4 * (y - jnp.cos(t)))
    steps = {}
    for variable in (False, True):
        sol = dfx.diffeqsolve(term, Adams(6, variable_order=variable), 0.0, 0.02, None, jnp.array([1.0]),
                              stepsize_controller=dfx.PIDController(rtol=1e-8, atol=1e-10), max_steps=10_000)
        steps[variable] = int(sol.stats["num_steps"])
        np.testing.assert_allclose(sol.ys[-1], jnp.cos(0.02), atol=1e-6)  # y ~ cos t + sin t / 5e4
    assert steps[True] < 0.75 * steps[False], steps


def test_jaxwalks_step_control_for_adams_rejects_fewer_steps_where_stability_limits_them():
    """y' = -1000 (y - cos t): past its transient the step sits at the stability
    limit. diffrax's integral controller at full gain overshoots it and is rejected
    back (186 of 763 steps over [0, 0.5] at rtol 1e-8); jaxwalk's for adams
    (:func:`jaxwalk.simulate.controller`, half the gain) about half as often (95 of
    693), at the same accuracy (both 8.8e-7 from the slow solution, its
    O(1e-6) term omitted)."""
    term = dfx.ODETerm(lambda t, y, args: -1000.0 * (y - jnp.cos(t)))
    solver = jw.Solver(method="adams", rtol=1e-8, atol=1e-10)
    stats = {}
    for name, ctrl in (("diffrax", dfx.PIDController(rtol=1e-8, atol=1e-10)), ("jaxwalk", simulate.controller(solver))):
        sol = dfx.diffeqsolve(term, Adams(), 0.0, 0.5, None, jnp.array([0.0]), stepsize_controller=ctrl,
                              max_steps=10_000)
        # y = (cos t + sin t / 1000) / (1 + 1e-6) once the transient has decayed
        np.testing.assert_allclose(sol.ys[-1], (jnp.cos(0.5) + jnp.sin(0.5) / 1000) / (1 + 1e-6), atol=1e-9)
        stats[name] = int(sol.stats["num_rejected_steps"]), int(sol.stats["num_steps"])
    assert stats["jaxwalk"][0] < 0.6 * stats["diffrax"][0], stats
    assert stats["jaxwalk"][1] < stats["diffrax"][1], stats


def test_first_step_is_diffraxs_initial_step_which_diffeqsolve_itself_never_takes():
    """y' = -1000 y, y(0) = 1: diffrax's heuristic (Hairer, Norsett and Wanner II.4)
    gives h0 = 0.01 |y|/|f| = 1e-5, d2 = |f(y0 + h0 f0) - f0| / h0 / scale = 1e6 /
    scale and, for error order 2, h1 = (0.01 / d2)^(1/2), below 100 h0. Inside
    diffeqsolve (diffrax 0.7.2) the term is wrapped and the heuristic falls back to
    0.01 s, so that its first steps are rejected down from there: adams's flows take
    :func:`jaxwalk.simulate.first_step` instead. (Should diffrax mend it, the
    rejections below fall and this test says so.)"""
    term = dfx.ODETerm(lambda t, y, args: -1000.0 * y)
    ctrl = dfx.PIDController(rtol=1e-8, atol=1e-10)
    y0 = jnp.array([1.0])
    dt0 = simulate.first_step(ctrl, term, Adams(), 0.0, 1.0, y0, None, 2)
    scale = 1e-10 + 1e-8 * 1.0
    assert float(dt0) == pytest.approx((0.01 * scale / 1e6) ** 0.5, rel=1e-9)
    rejected = {}
    for name, first in (("diffrax", None), ("first_step", dt0)):
        sol = dfx.diffeqsolve(term, Adams(), 0.0, 0.01, first, y0, stepsize_controller=ctrl, max_steps=10_000)
        np.testing.assert_allclose(sol.ys[-1], jnp.exp(-10.0), rtol=1e-5)
        rejected[name] = int(sol.stats["num_rejected_steps"])
    # from 0.01 s down to ~1e-8 s by at most a factor 5 (factormin) a rejection
    assert rejected["diffrax"] >= rejected["first_step"] + 6, rejected


def test_scaled_error_estimates_the_lower_order_correctors_error():
    """The predictor-corrector difference over-estimates the error of the step's
    result; scaled by the error constants' ratio (27/475 at order 6) it takes larger
    steps for the same rtol, with an error still below it."""
    out = {}
    for scaled in (False, True):
        sol = dfx.diffeqsolve(LINEAR, Adams(scaled_error=scaled), 0.0, 10.0, None, Y0,
                              stepsize_controller=dfx.PIDController(rtol=1e-9, atol=1e-11))
        out[scaled] = (int(sol.stats["num_steps"]), float(jnp.max(jnp.abs(sol.ys[-1] - exact(10.0)))))
    assert out[True][0] < 0.8 * out[False][0] and out[True][1] < 1e-8, out


def _reverse_against_forward(shift, adjoint):
    """|grad - jacfwd| of a pendulum's end state, t0 = shift * y0[0] (0: still a
    traced start time, of zero derivative)."""
    term = dfx.ODETerm(lambda t, y, args: jnp.stack([y[1], -2.0 * jnp.sin(y[0])]))

    def final(y0, adj):
        t0 = 0.0 if shift is None else shift * y0[0]
        sol = dfx.diffeqsolve(term, Adams(), t0, 5.0, None, y0, adjoint=adj, max_steps=4096,
                              stepsize_controller=dfx.PIDController(rtol=1e-10, atol=1e-12))
        return jnp.array([0.3, -1.0]) @ sol.ys[-1]

    y0 = jnp.array([1.0, 0.2])
    g = jax.jit(jax.grad(lambda y: final(y, adjoint)))(y0)
    f = jax.jit(jax.jacfwd(lambda y: final(y, dfx.ForwardMode())))(y0)
    return float(jnp.max(jnp.abs(g - f)))


def test_reverse_mode_equals_forward_mode_from_a_fixed_start_or_every_step_checkpointed():
    assert _reverse_against_forward(None, dfx.RecursiveCheckpointAdjoint()) < 1e-10
    assert _reverse_against_forward(0.0, dfx.RecursiveCheckpointAdjoint(checkpoints=4096)) < 1e-10


@pytest.mark.xfail(strict=True, reason="reverse mode from a differentiated start time, recomputed from "
                                       "checkpoints: another cotangent (not understood yet; jaxwalk refuses it)")
def test_reverse_mode_with_a_differentiated_start_time_recomputed_from_checkpoints():
    assert _reverse_against_forward(0.0, dfx.RecursiveCheckpointAdjoint()) < 1e-10


@pytest.mark.parametrize("method", ["adams", "bdf"])
def test_jaxwalk_refuses_a_reverse_adjoint_with_its_multistep_solvers(method):
    m = models.get("compass")
    z = jnp.array([m.GUESS[c] for c in m.MODEL.section.coordinates])
    with pytest.raises(ValueError, match="adjoint='forward' only"):
        jw.step(m.MODEL, z, m.Params(), jw.Solver(method=method, adjoint="reverse"))
