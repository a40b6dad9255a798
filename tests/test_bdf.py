"""The BDF solver (jaxwalk.multistep.BDF), tested as diffrax tests its solvers:
convergence order, exactness on polynomials, its error estimate, held coordinates,
a stiff problem, the kept Jacobian, a jump, and events (vmap, forward mode and the
compass: tests/test_multistep.py, with Adams)."""

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

from jaxwalk.multistep import BDF, Adams, lagrange_weights

A = jnp.array([[-0.1, 1.0], [-1.0, -0.1]])  # a damped rotation: y(t) = expm(A t) y0
Y0 = jnp.array([1.0, 0.5])
LINEAR = dfx.ODETerm(lambda t, y, args: A @ y)
CHORD = dfx.VeryChord(rtol=1e-13, atol=1e-15)


def exact(t):
    return jax.scipy.linalg.expm(A * t) @ Y0


def seeded(solver, f, y, t0, dts, jac):
    """A full history for ``solver``: the exact ``y`` at ``t0`` and the past times
    ``t0 - cumsum(dts)`` (as if it had run with those steps), ``f`` at ``t0``, and
    the Jacobian ``jac``."""
    ts = t0 - jnp.concatenate([jnp.zeros(1), jnp.cumsum(jnp.asarray(dts, float))])[: solver.history]
    ys = jnp.stack([y(t) for t in ts])
    return ts, ys, jnp.asarray(solver.history, jnp.int32), f(t0, y(t0)), jac


@pytest.mark.parametrize("order", [2, 3, 5])
def test_constant_steps_converge_at_the_methods_order(order):
    """With a full (exact) history, halving a constant step divides the global
    error by 2^order."""
    solver = BDF(order, root_finder=CHORD)

    @jax.jit
    def error(dt):
        state = seeded(solver, lambda t, y: A @ y, exact, 0.0, [dt] * solver.history, A)
        sol = dfx.diffeqsolve(LINEAR, solver, 0.0, 4.0, dt, Y0, solver_state=state,
                              stepsize_controller=dfx.ConstantStepSize(), max_steps=1000)
        return jnp.max(jnp.abs(sol.ys[-1] - exact(4.0)))

    errors = [float(error(4.0 / n)) for n in (40, 80, 160)]
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(rates - order) < 0.35), (errors, rates)


@pytest.mark.parametrize("order", [1, 3, 5])
def test_exact_for_polynomials_up_to_the_order_with_uneven_steps(order):
    """y' = p(t) of degree order - 1 (y of degree order) is integrated exactly, over
    uneven steps from an uneven history, and so is the dense output between them."""
    rng = np.random.default_rng(order)
    coeffs = jnp.asarray(rng.normal(size=order))  # p, highest degree first
    p = lambda t: jnp.polyval(coeffs, t)
    y = lambda t: jnp.atleast_1d(jnp.polyval(jnp.polyint(coeffs), t))
    term = dfx.ODETerm(lambda t, y_, args: jnp.atleast_1d(p(t)))
    solver = BDF(order, root_finder=CHORD)
    ts = jnp.asarray(np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.3, 12))]))
    state = seeded(solver, lambda t, y_: jnp.atleast_1d(p(t)), y, 0.0, rng.uniform(0.05, 0.3, 6), jnp.zeros((1, 1)))
    mid = 0.5 * (ts[1:] + ts[:-1])
    sol = dfx.diffeqsolve(term, solver, ts[0], ts[-1], None, y(0.0), solver_state=state,
                          stepsize_controller=dfx.StepTo(ts), saveat=dfx.SaveAt(ts=jnp.sort(jnp.concatenate([ts, mid]))))
    want = jnp.stack([y(t) for t in sol.ts])
    np.testing.assert_allclose(sol.ys, want, rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(want))))


def test_lagrange_weights_interpolate_and_differentiate_and_ignore_the_nodes_past_the_count():
    nodes = jnp.array([1.0, 0.0, -0.7, -1.9, 123.0, np.nan])
    sigma = 0.37
    w, dw = lagrange_weights(nodes, 4, sigma), lagrange_weights(nodes, 4, sigma, derivative=True)
    assert bool(jnp.all(w[4:] == 0)) and bool(jnp.all(dw[4:] == 0))
    for degree in range(4):  # exact for cubics on the four valid nodes
        np.testing.assert_allclose(w @ jnp.nan_to_num(nodes) ** degree, sigma**degree, atol=1e-14)
        np.testing.assert_allclose(dw @ jnp.nan_to_num(nodes) ** degree, degree * sigma ** max(degree - 1, 0),
                                   atol=1e-13)


@pytest.mark.parametrize("order", [1, 2, 4, 5])
def test_error_estimate_is_the_local_error_for_uneven_steps(order):
    """One step of y' = cos(t) y (y = exp(sin t)) from an exact, unevenly spaced
    history: the estimate is the step's true local error to leading order (their
    ratio within 10 % of 1 at h = 0.01), Euler's first step (order 1 from a cold
    start) included."""
    rng = np.random.default_rng(order)
    term = dfx.ODETerm(lambda t, y, args: jnp.cos(t) * y)
    f = lambda t, y: jnp.cos(t) * y
    y = lambda t: jnp.atleast_1d(jnp.exp(jnp.sin(t)))
    solver = BDF(order, root_finder=CHORD)
    h, t0 = 0.01, 0.3
    state = seeded(solver, f, y, t0, h * rng.uniform(0.6, 1.5, solver.history), jnp.cos(t0)[None, None])
    if order == 1:  # a cold start: the history is one value
        state = solver.init(term, t0, t0 + h, y(t0), None)
    y1, err, _, _, _ = solver.step(term, t0, t0 + h, y(t0), None, state, False)
    np.testing.assert_allclose(err / (y1 - y(t0 + h)), 1.0, rtol=0.1)


def test_error_is_proportional_to_the_tolerance_with_a_pid_controller():
    """From a cold start (the order ramping up from 1): the error at t = 10 follows
    rtol over six decades."""
    errs = []
    for rtol in (1e-4, 1e-6, 1e-8, 1e-10):
        sol = dfx.diffeqsolve(LINEAR, BDF(), 0.0, 10.0, None, Y0, max_steps=100_000,
                              stepsize_controller=dfx.PIDController(rtol=rtol, atol=rtol / 100))
        errs.append(float(jnp.max(jnp.abs(sol.ys[-1] - exact(10.0)))) / rtol)
    errs = np.array(errs)
    assert np.all(errs < 500) and errs.max() / errs.min() < 30, errs


def test_a_coordinate_the_field_holds_still_stays_bitwise_constant():
    """A coordinate whose derivative is exactly zero (a held contact's, in a walker's
    mode) keeps its value to the last bit, in the steps and in the dense output, as
    under an explicit method: the formulae are written in increments from the step's
    start. (Written in the values themselves, their rounding moved the biped's held
    stance heel by 4e-14 m over one mode, and 126 of 200 lanes then failed with a
    scuff at the next mode's start, the heel rising from its drifted height.)"""
    c = 0.7123456789012345
    term = dfx.ODETerm(lambda t, y, args: jnp.stack([0.0 * y[0], -30.0 * y[1] + jnp.sin(y[0] + t)]))
    ts = jnp.linspace(0.0, 3.0, 77)
    sol = dfx.diffeqsolve(term, BDF(), 0.0, 3.0, None, jnp.array([c, 1.0]), saveat=dfx.SaveAt(ts=ts),
                          stepsize_controller=dfx.PIDController(rtol=1e-9, atol=1e-11))
    assert int(sol.stats["num_steps"]) > 50
    np.testing.assert_array_equal(np.asarray(sol.ys[:, 0]), np.full(77, c))


def test_a_stiff_problem_takes_steps_set_by_accuracy_not_stability():
    """y' = -5e4 (y - cos t) over 2 s: BDF's steps follow the slow solution (as
    diffrax's implicit Kvaerno5's, within 2x of its count), where the explicit
    Adams method's are held by stability (h ~ 3e-5: ~70,000 steps)."""
    term = dfx.ODETerm(lambda t, y, args: -5e4 * (y - jnp.cos(t)))
    ctrl = dfx.PIDController(rtol=1e-8, atol=1e-10)
    out = {}
    for name, solver in (("bdf", BDF()), ("kvaerno5", dfx.Kvaerno5()), ("adams", Adams())):
        sol = dfx.diffeqsolve(term, solver, 0.0, 2.0, None, jnp.array([1.0]), stepsize_controller=ctrl,
                              max_steps=20_000, throw=False)
        out[name] = (int(sol.stats["num_steps"]), sol.result == dfx.RESULTS.successful, sol.ys[-1, 0])
    steps, ok, y = out["bdf"]
    assert ok and steps < 2 * out["kvaerno5"][0], out
    np.testing.assert_allclose(y, jnp.cos(2.0) + jnp.sin(2.0) / 5e4, atol=1e-8)
    assert not out["adams"][1], out  # 20,000 steps are not enough for it


def test_a_wrong_kept_jacobian_is_evaluated_afresh_inside_the_step():
    """A kept Jacobian of zero on a stiff linear field: the chord iteration diverges,
    the step evaluates the Jacobian at its predictor and solves again, giving the
    step a fresh Jacobian would (to the iteration's tolerance), and keeps the new one."""
    K = jnp.array([[-2e4, 1.0], [0.0, -3.0]])
    term = dfx.ODETerm(lambda t, y, args: K @ y)
    solver = BDF(root_finder=dfx.VeryChord(rtol=1e-10, atol=1e-12))
    good = solver.init(term, 0.0, 0.01, Y0, None)
    bad = good[:-1] + (jnp.zeros((2, 2)),)
    y_good, err_good, _, s_good, _ = solver.step(term, 0.0, 0.01, Y0, None, good, False)
    y_bad, err_bad, _, s_bad, _ = solver.step(term, 0.0, 0.01, Y0, None, bad, False)
    np.testing.assert_allclose(y_bad, y_good, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(err_bad, err_good, rtol=1e-6, atol=1e-14)
    np.testing.assert_allclose(s_bad[-1], K, rtol=1e-12)
    np.testing.assert_array_equal(s_good[-1], K)  # the kept one, not evaluated again


def test_a_jump_restarts_the_history():
    """``made_jump`` at t0 discards the history passed in: the solve is a cold start's."""
    solver = BDF(root_finder=CHORD)
    kw = dict(stepsize_controller=dfx.ConstantStepSize())
    cold = dfx.diffeqsolve(LINEAR, solver, 0.0, 3.0, 0.1, Y0, **kw)
    junk = (jnp.linspace(0.0, -1.0, solver.history), jnp.full((solver.history, 2), 7.0),
            jnp.asarray(solver.history, jnp.int32), jnp.ones(2), jnp.eye(2))
    jumped = dfx.diffeqsolve(LINEAR, solver, 0.0, 3.0, 0.1, Y0, solver_state=junk, made_jump=jnp.asarray(True), **kw)
    wrong = dfx.diffeqsolve(LINEAR, solver, 0.0, 3.0, 0.1, Y0, solver_state=junk, made_jump=False, **kw)
    np.testing.assert_allclose(jumped.ys, cold.ys, rtol=0, atol=1e-15)
    assert float(jnp.max(jnp.abs(wrong.ys - cold.ys))) > 1e-3


def test_event_time_from_the_dense_output():
    """x(t) = cos t crossing -0.5 downwards, at 2 pi / 3: bisection on the dense
    output inside the step that brackets it finds the crossing of the solution as
    computed, so the time's error is the solution's own there (its error over x's
    rate, within a factor of 1.5) and the dense output adds none."""
    term = dfx.ODETerm(lambda t, y, args: jnp.stack([y[1], -y[0]]))
    ctrl = dfx.PIDController(rtol=1e-12, atol=1e-14)
    y0, t_true = jnp.array([1.0, 0.0]), 2 * np.pi / 3
    event = dfx.Event(lambda t, y, args, **kw: y[0] + 0.5,
                      root_finder=optx.Bisection(rtol=1e-15, atol=1e-15), direction=False)
    sol = dfx.diffeqsolve(term, BDF(), 0.0, 10.0, None, y0, event=event, max_steps=100_000, stepsize_controller=ctrl)
    assert sol.result == dfx.RESULTS.event_occurred
    at = dfx.diffeqsolve(term, BDF(), 0.0, 10.0, None, y0, saveat=dfx.SaveAt(ts=[t_true]), max_steps=100_000,
                         stepsize_controller=ctrl)
    solution_error = abs(float(at.ys[0, 0]) + 0.5) / np.sin(t_true)  # x' = -sin t
    err = abs(float(sol.ts[-1]) - t_true)
    assert solution_error / 1.5 < err < 1.5 * solution_error, (err, solution_error)
    assert err < 1e-9, err
    np.testing.assert_allclose(sol.ys[-1, 0], -0.5, atol=1e-13)
