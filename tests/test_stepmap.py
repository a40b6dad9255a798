"""The step map under jacfwd, grad and vmap; named failures instead of NaN; its
dense samples."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TIGHT, counting_compiles, flow_of, gait

import jaxwalk as jw
from jaxwalk import checks
from jaxwalk.models import compass
from jaxwalk.multistep import Adams
from jaxwalk.status import CODE


def _central_fd(f, z, h):
    """Fourth-order central differences, columns of df/dz."""
    cols = []
    for i in range(z.shape[0]):
        e = jnp.zeros_like(z).at[i].set(h)
        cols.append((-f(z + 2 * e) + 8 * f(z + e) - 8 * f(z - e) + f(z - 2 * e)) / (12 * h))
    return jnp.stack(cols, axis=1)


@pytest.mark.parametrize("name", ["compass", "kneed", "simplest"])
def test_jacfwd_of_step_map_matches_central_finite_differences(name):
    """FD at h = 1e-4 (4th order, truncation ~h^4) on solves at rtol 1e-12:
    rounding/solver noise ~1e-13/h = 1e-9; the bound is the issue's 1e-6."""
    m, p, g = gait(name)
    P = jax.jit(jw.step_map(m.MODEL, p, TIGHT))
    fd = _central_fd(P, g.z, 1e-4)
    err = float(jnp.max(jnp.abs(fd - g.jacobian)))
    assert err < 1e-6, err


@pytest.mark.parametrize("method", ["adams", "bdf"])
def test_jacfwd_of_step_map_with_a_multistep_solver_matches_its_finite_differences(method):
    """The Poincare Jacobian through jaxwalk.multistep's solvers (bdf: each step's
    root by the implicit function theorem), against central differences of the same
    solver's step map; bounds as above."""
    m, p, g = gait("compass")
    P = jax.jit(jw.step_map(m.MODEL, p, TIGHT.replace(method=method)))
    J = jax.jit(jax.jacfwd(P))(g.z)
    err = float(jnp.max(jnp.abs(_central_fd(P, g.z, 1e-4) - J)))
    assert err < 1e-6, err
    assert float(jnp.max(jnp.abs(J - g.jacobian))) < 1e-6


def test_vmap_over_64_states_equals_64_single_calls():
    m, p, g = gait("compass")
    zs = g.z + 0.01 * jax.random.normal(jax.random.PRNGKey(0), (64, 3))
    batched, binfo = jax.jit(jax.vmap(lambda z: jw.step(m.MODEL, z, p, TIGHT)))(zs)
    single = jnp.stack([jw.simulate.step_jit(m.MODEL, z, p, TIGHT)[0] for z in zs])
    assert bool(jnp.all(binfo.status == 0))
    np.testing.assert_allclose(batched, single, rtol=0, atol=1e-12)


def test_grad_with_reverse_adjoint_equals_jacfwd_in_state_and_parameters():
    m, p, g = gait("compass")
    rev = TIGHT.replace(adjoint="reverse")
    w = jnp.array([0.3, -1.0, 0.5])

    def scalar(z, slope, solver):
        return w @ jw.step(m.MODEL, z, eqx.tree_at(lambda q: q.slope, p, slope), solver)[0]

    # each compiled as one program (op by op, every primitive compiled on its own)
    gz, gs = eqx.filter_jit(jax.grad(scalar, argnums=(0, 1)))(g.z, p.slope, rev)
    fz, fs = eqx.filter_jit(jax.jacfwd(scalar, argnums=(0, 1)))(g.z, p.slope, TIGHT)
    np.testing.assert_allclose(gz, w @ g.jacobian, atol=1e-9)
    np.testing.assert_allclose(gz, fz, atol=1e-10)
    np.testing.assert_allclose(gs, fs, atol=1e-10)
    # and against finite differences in the parameter
    h = 1e-5
    f = jax.jit(lambda s: scalar(g.z, s, TIGHT))
    fd = (-f(p.slope + 2 * h) + 8 * f(p.slope + h) - 8 * f(p.slope - h) + f(p.slope - 2 * h)) / (12 * h)
    np.testing.assert_allclose(fs, fd, atol=1e-6)


def test_diffrax_calls_event_conditions_positionally_to_check_steps_and_by_keyword_to_find_roots():
    """jaxwalk.checks.root_derivative_only makes a positional call (the checks at
    the start and after each step, where only the sign is used) one with
    ``root=False``, and a keyword call (the root find, whose implicit derivative is
    the event time's) one with ``root=True``. Here on y' = -y from y0 to y = 1/2:
    t* = log(2 y0), dt*/dy0 = 1/y0."""
    import diffrax as dfx
    import optimistix as optx

    calls = []

    def guard(t, y, args, root):
        calls.append("keyword" if root else "positional")
        return y[0] - 0.5

    def t_event(y0):
        sol = dfx.diffeqsolve(dfx.ODETerm(lambda t, y, a: -y), dfx.Tsit5(), 0.0, 5.0, 0.1, y0[None],
                              stepsize_controller=dfx.PIDController(rtol=1e-12, atol=1e-12),
                              event=dfx.Event(checks.root_derivative_only(guard),
                                              root_finder=optx.Newton(1e-12, 1e-12)),
                              adjoint=dfx.ForwardMode())
        return sol.ts[-1]

    t, dt = jax.jvp(t_event, (jnp.asarray(1.5),), (jnp.asarray(1.0),))
    assert set(calls) == {"positional", "keyword"}
    np.testing.assert_allclose(t, np.log(3.0), rtol=1e-10)
    np.testing.assert_allclose(dt, 1 / 1.5, rtol=1e-8)


def _compass_flow_args():
    m, p, g = gait("compass")
    modes = m.MODEL.table
    x0 = modes.pad(m.MODEL.section.embed(g.z, p), modes.section[0])  # the gait's, on the section
    memory, (g0, f0) = modes.enter(0, 0.0, x0, p)
    scales = jnp.maximum(1.0, jnp.abs(jnp.concatenate([g0, f0])))
    return modes, x0, p, (modes, 0, memory, p, scales, 0.0, TIGHT.arm_time)


def test_step_checks_carry_no_derivative():
    """The guard's and the failures' checks after each step read only signs: under
    jvp the guard's check has a zero tangent, its root-find form a nonzero one."""
    _, x0, _, args = _compass_flow_args()
    v = jnp.ones_like(x0)
    check = lambda x: checks.guard(0.01, x, args, root=False)  # noqa: E731
    root = lambda x: checks.guard(0.01, x, args, root=True)  # noqa: E731
    assert float(jax.jvp(check, (x0,), (v,))[1]) == 0.0
    assert float(jax.jvp(root, (x0,), (v,))[1]) != 0.0  # in seconds of ramp: scaled by arm_time


def test_guard_and_failures_checks_of_a_state_are_one_evaluation(monkeypatch):
    """diffrax calls the guard and the failures one after the other on the same state;
    the pair evaluates the mode's conditions once (XLA does not merge two copies once
    the mode index is traced). Every failures check in a traced flow is paired so:
    there are as many evaluations as failures checks, not as many as both checks.
    The same objects give the kept value; other objects a new evaluation."""
    modes, x0, p, args = _compass_flow_args()
    calls = {"evaluations": 0, "failed": 0}
    checks_of, failed = checks.checks_of, checks.failed

    def counting_checks_of(*a):
        calls["evaluations"] += 1
        return checks_of(*a)

    def counting_failed(*a, **k):
        calls["failed"] += 1
        return failed(*a, **k)

    monkeypatch.setattr(checks, "checks_of", counting_checks_of)
    monkeypatch.setattr(checks, "failed", counting_failed)
    jax.make_jaxpr(lambda x: jw.flow(modes, jnp.asarray(0), 0.0, x, p, TIGHT))(x0)
    assert calls["failed"] >= 2 and calls["evaluations"] == calls["failed"], calls

    once = checks.OncePerState()
    t = jnp.asarray(0.01)
    first = once(t, x0, args)
    assert once(t, x0, args) is first  # the pair's second call: kept, then released
    assert once(t, x0, args) is not first
    assert once(t, x0 + 0.0, args) is not first


@pytest.mark.parametrize("name", ["compass", "kneed"])
def test_adams_checks_read_from_its_last_evaluation_change_no_bit(name, monkeypatch):
    """With adams the step checks are the field's, carried in the state
    (checks.CarriedChecks), not evaluated again after each step: the step, its
    visits, their solver steps and the Jacobian are bitwise those of the same solver
    with the checks evaluated after each step; and no check evaluates the model."""
    m, p, g = gait(name)
    solver = TIGHT.replace(method="adams", rtol=1e-9, atol=1e-11)

    def run():
        f = lambda z: jw.step(m.MODEL, z, p, solver)  # noqa: E731
        z1, info = jax.jit(f)(g.z)
        return z1, info.durations, info.num_steps, jax.jit(jax.jacfwd(lambda z: f(z)[0]))(g.z)

    calls = {"checks": 0}
    once = checks.CHECKS

    def counting_checks(*a):
        calls["checks"] += 1
        return once(*a)

    monkeypatch.setattr(checks, "CHECKS", counting_checks)
    carried = run()
    assert calls["checks"] == 0, calls
    monkeypatch.setattr(checks, "carries", lambda solver: False)
    after_each_step = run()
    assert calls["checks"] > 0
    for a, b in zip(carried, after_each_step):
        np.testing.assert_array_equal(a, b)
    assert int(jnp.sum(carried[2])) > 10


def test_carried_checks_step_is_adams_step_with_the_checks_of_its_end_point():
    """One step of checks.CarriedChecks: x as Adams's own step, c the checks of the
    step's end point (as evaluated directly), no error on c."""
    import diffrax as dfx

    modes, x0, p, args = _compass_flow_args()
    term = dfx.ODETerm(checks.term_and_checks)
    y0 = (x0, checks.checks_of(*modes.conditions(0, 0.0, x0, args[2], p), 0.0, args))
    carried = checks.CarriedChecks(Adams())
    state = carried.init(term, 0.0, 0.01, y0, args)
    (x1, c1), (ex, ec), _, _, _ = carried.step(term, 0.0, 0.01, y0, args, state, False)
    plain = Adams()
    pterm = dfx.ODETerm(jw.simulate._term)
    px1, pex, _, _, _ = plain.step(pterm, 0.0, 0.01, x0, args, plain.init(pterm, 0.0, 0.01, x0, args), False)
    np.testing.assert_array_equal(x1, px1)
    np.testing.assert_array_equal(ex, pex)
    np.testing.assert_array_equal(ec, 0.0)
    direct = checks.checks_of(*modes.conditions(0, 0.01, x1, args[2], p), 0.01, args)
    np.testing.assert_array_equal(c1, direct)
    assert not np.array_equal(c1, y0[1])


def _status(z, p=None, solver=TIGHT, model=compass.MODEL):
    p = p or compass.Params()
    z1, info = jw.simulate.step_jit(model, jnp.asarray(z, float), p, solver)
    assert bool(jnp.all(jnp.isfinite(z1) | jnp.isnan(jnp.asarray(z, float))))
    return jw.STATUSES[int(info.status)], info


@pytest.mark.parametrize("method", ["tsit5", "adams", "bdf"])
def test_a_walker_that_falls_ends_with_status_fall(method):
    status, info = _status([0.32, 0.2, 1.8], solver=TIGHT.replace(method=method))  # too slow: it falls back
    assert status == "fall"
    assert int(info.failed_domain) == 0


@pytest.mark.parametrize("method", ["tsit5", "adams", "bdf"])
def test_time_limit_and_solver_failure_are_named(method):
    short = eqx.tree_at(lambda m: m.domains[0].max_duration, compass.MODEL, 0.05)
    solver = TIGHT.replace(method=method)
    assert _status([0.32, 1.5, 1.8], model=short, solver=solver)[0] == "time_limit"
    assert _status([0.32, 1.5, 1.8], solver=solver.replace(max_steps=3))[0] == "solver_failed"


@pytest.mark.parametrize("method", ["tsit5", "adams", "bdf"])
def test_nan_input_gives_a_named_status_not_nan_output(method):
    # (adams's first step is chosen from the entry state: a NaN one must not reach a solve)
    status, info = _status([np.nan, 1.5, 1.8], solver=TIGHT.replace(method=method))
    assert status == "nonfinite"
    assert int(info.failed_domain) == 0


def test_state_past_its_guard_is_guard_order():
    x = compass.MODEL.section.embed(jnp.array([0.32, 1.5, 1.8]), compass.Params())
    x = x.at[1].add(0.1)  # swing leg further forward than the guard allows
    f = flow_of(compass.SINGLE_SUPPORT, 0.0, x, compass.Params(), TIGHT)
    assert jw.STATUSES[int(f.status)] == "guard_order"
    assert float(f.t) == 0.0


def test_failed_lanes_in_a_batch_cost_no_steps_after_failure_and_do_not_poison_others():
    """A batch of four lanes: the gait, a state that falls, a perturbed gait state
    and a lane whose prior status is already a failure (how jaxwalk.batch idles a
    lane). Each walking lane takes exactly the solver steps of its own unbatched
    step (a fallen lane stops counting where it fell), the idle lane takes none and
    keeps its state, and the walking lanes' answers are bitwise those of a batch
    without the failures (the same program) and those of the unbatched step to a
    few ulps (another program, other fusions)."""
    p = compass.Params()
    _, _, g = gait("compass")
    fall, near = jnp.array([0.32, 0.2, 1.8]), g.z + jnp.array([0.01, -0.02, 0.03])
    zs = jnp.stack([g.z, fall, near, g.z])
    prior = jnp.array([0, 0, 0, CODE["fall"]])
    vstep = jax.jit(jax.vmap(lambda z, st: jw.step(compass.MODEL, z, p, TIGHT, prior=st)))
    z1, info = vstep(zs, prior)
    assert [int(s) for s in info.status] == [0, CODE["fall"], 0, CODE["fall"]]
    one = jax.jit(lambda z: jw.step(compass.MODEL, z, p, TIGHT))
    for i in range(3):
        zi, ii = one(zs[i])
        assert int(ii.status) == int(info.status[i])
        np.testing.assert_array_equal(info.num_steps[i], ii.num_steps)  # no step after the fall
        np.testing.assert_allclose(z1[i], zi, rtol=0, atol=1e-12)
    assert int(info.num_steps[1].sum()) > 0 and not np.any(info.num_steps[3])  # idle: integrates nothing
    np.testing.assert_array_equal(z1[1], zs[1])  # a failed step returns its input
    np.testing.assert_array_equal(z1[3], zs[3])
    healthy, hinfo = vstep(zs.at[1].set(near).at[3].set(g.z), jnp.zeros(4, int))
    for i in (0, 2):
        np.testing.assert_array_equal(z1[i], healthy[i])
        np.testing.assert_array_equal(info.num_steps[i], hinfo.num_steps[i])


@pytest.mark.parametrize("t0", [0.0, 0.6, 7.0])
def test_a_failure_that_starts_at_zero_and_goes_negative_fires_at_entry(t0):
    """After heel-strike the kneed walker's trailing knee unlocks at zero angle; if
    it is pushed backwards it hyperextends at once (a named failure at the end of
    the domain's first solver step, not a NaN or a time limit); pushed forwards it
    flexes and walks on. Entry times away from 0 (a domain entered mid-step) pin
    down that the arming works where float64 resolves t only to ~1e-16 |t|."""
    from jaxwalk.models import kneed

    m, p, g = gait("kneed")
    x0 = kneed.LOCKED_DOMAIN.reset(m.MODEL.section.embed(g.z, p), p)
    bad = flow_of(kneed.UNLOCKED_DOMAIN, t0, x0.at[5].add(-1.0), p, TIGHT)
    assert jw.STATUSES[int(bad.status)] == "hyperextension"
    # named at the end of its first accepted solver step (1.5 ms here; num_steps also
    # counts the rejected ones), not after the 0.1 s + the flexing knee's domain lasts
    assert 0.0 < float(bad.t) - t0 < 0.005
    assert bool(jnp.all(jnp.isfinite(bad.x)))
    good = flow_of(kneed.UNLOCKED_DOMAIN, t0, x0.at[5].add(1.0), p, TIGHT)
    assert jw.STATUSES[int(good.status)] == "ok" and float(good.t) - t0 > 0.1


def test_a_failure_whose_root_find_does_not_converge_is_still_named():
    """A condition that jumps across zero has no root to converge to (bisected to
    adjacent floats of t it still reads 1e-6 s of ramp, against a tolerance of
    1e-13). A failure crossing that way is still that failure, in the step where it
    crossed; a guard crossing that way is solver_failed (its exact time is needed
    for the reset), never a silently located exit."""
    from jaxwalk.hybrid.domain import Domain

    def field(t, x, entry, p):
        return jnp.array([x[1], 0.0])

    jump = lambda t, x, entry, p: jnp.where(t < 0.3, 1.0, -1.0)  # > 0 before t = 0.3
    later = lambda t, x, entry, p: 1.0 - t
    ident = lambda x, p: x
    x0 = jnp.array([0.0, 1.0])
    failing = Domain("d", ("q",), field, later, ident, failures=(("fall", jump),))
    f = flow_of(failing, 0.0, x0, None, TIGHT)
    assert jw.STATUSES[int(f.status)] == "fall"
    assert 0.0 < float(f.t) <= 1.0 and bool(jnp.all(jnp.isfinite(f.x)))
    guarded = Domain("d", ("q",), field, jump, ident, failures=(("fall", later),))
    g = flow_of(guarded, 0.0, x0, None, TIGHT)
    assert jw.STATUSES[int(g.status)] == "solver_failed"


def test_any_number_of_samples_comes_from_one_program_and_equals_saving_at_just_those_times():
    """``trajectory`` at 7 and at 30 samples per domain compiles its sampling
    programs once (they save at 128 times, the last ones repeated), and its states
    are those of a solve that saves at the 30 times alone, bit for bit: where a
    solve saves does not move its steps."""
    m, p, g = gait("compass")
    _, info = jw.simulate.step_jit(m.MODEL, g.z, p, TIGHT)
    with counting_compiles() as compiled:
        jw.trajectory(m.MODEL, info, p, TIGHT, n=7)
        ((i, ts, xs, outs),) = jw.trajectory(m.MODEL, info, p, TIGHT, n=30)
    assert compiled["sample_mode_outputs"] <= 1, compiled
    modes, t0, x0 = m.MODEL.table, info.t_entry[0], info.x_entry[0]
    alone = jw.simulate.sample_mode(modes, jnp.asarray(i), t0, x0, ts, p, TIGHT)
    assert ts.shape == (30,) and np.array_equal(np.asarray(xs), np.asarray(alone))
    memory = modes.enter(i, t0, x0, p)[0]
    direct = jax.jit(jax.vmap(lambda t, x: modes.outputs(i, t, x, memory, p)))(ts, alone)
    for k, v in direct.items():
        np.testing.assert_allclose(np.asarray(outs[k]), np.asarray(v), rtol=1e-14, atol=1e-14, err_msg=k)
