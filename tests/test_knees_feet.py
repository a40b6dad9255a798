"""Physics checks of the knees-and-feet biped (jaxwalk.models.knees_feet), on the
per-domain specification the mode table is held to (tests/reference_biped.py;
tests/test_modes.py holds the two equal) and on the step the table runs.

Compile time dominates: one step map (~70 s on 2 CPU cores), one kl flow
(~10 s) and one event-free integrator per domain (~3 s each) are compiled once
per module and reused; every state below comes from them.

Tolerances: the event-free integrations run at rtol 1e-12 / atol 1e-14 (Tsit5),
so energy and constraint drift over the short intervals used are expected near
1e-12; the bounds (1e-9) are the issue's. Impacts and control identities are
linear algebra at one state: 1e-12 (impacts), 1e-8 (lambda-zeroing: a multiplier
of ~10 N solved through the ill-conditioned mass matrix of a 2.5 g foot),
1e-10 (controlled symmetries, relative).
"""

import functools

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwalk as jw
from jaxwalk.hybrid.domain import split
from jaxwalk.mechanics import Lagrangian
from jaxwalk.models import knees_feet as kf
from jaxwalk.params import replace
from jaxwalk.simulate import flow, step_jit
from jaxwalk.status import OK, name
import reference_biped as rb
from conftest import flow_of
from reference_biped import ControlledSymmetries, PartialControlledSymmetries

P = kf.Params()
SOLVER = jw.Solver()  # rtol 1e-10, atol 1e-12: entry states only
# every gain off: a passive, undamped, conservative flow in every domain
PASSIVE = replace(P, gamma=0.0, k=0.0, c=0.0, alpha=0.0, lambda_zeroing=0.0)
LZ = {"hl": "a_hl", "hs": "a_hs", "ts": "a_ts", "tl": "a_tl"}


INDEX = {n: i for i, n in enumerate(kf.ORDER)}  # hl 0, hs 1, ts 2, tl 3, kl 4


@eqx.filter_jit
def _kl_flow(x0, p):
    return flow_of(rb.DOMAINS["kl"], 0.0, x0, p, SOLVER)


def _step(z, p):  # the step program `walk` compiles (tests/test_paper_gait.py runs on the same worker)
    return step_jit(kf.MODEL, z, p, SOLVER)


@eqx.filter_jit
def _dense(domain, t0, x0, ts, p):
    """``domain``'s flow sampled at ``ts`` (no events, tight tolerances)."""
    entry = domain.entry(t0, x0, p)
    sol = dfx.diffeqsolve(
        dfx.ODETerm(lambda t, x, args: domain.vector_field(t, x, entry, p)),
        dfx.Tsit5(),
        t0,
        ts[-1],
        None,
        x0,
        None,
        saveat=dfx.SaveAt(ts=ts),
        stepsize_controller=dfx.PIDController(rtol=1e-12, atol=1e-14),
        max_steps=100_000,
    )
    return sol.ys


@pytest.fixture(scope="module")
def paper_flow():
    """kl from the paper's initial condition to knee-lock."""
    return _kl_flow(kf.paper_initial_state(), P)


@pytest.fixture(scope="module")
def first_step(paper_flow):
    """One step from the knee-lock state reached from the paper's initial condition."""
    assert int(paper_flow.status) == OK
    z1, info = _step(kf.MODEL.section.project(paper_flow.x, P), P)
    assert int(info.status) == OK, name(info.status)
    return z1, _Visits(info)


class _Visits:
    """A cycle's step log with each visit's states in its domain's own coordinates."""

    def __init__(self, info):
        unpad = kf.MODEL.table.unpad
        self.status, self.t_entry, self.durations = info.status, info.t_entry, info.durations
        self.x_entry = tuple(unpad(info.x_entry[j], j) for j in range(len(kf.ORDER)))
        self.x_exit = tuple(unpad(info.x_exit[j], j) for j in range(len(kf.ORDER)))


@functools.cache
def _energies(dom):
    L = rb.LAGRANGIANS[dom]
    return jax.jit(jax.vmap(lambda x, p: L.energy(*split(x), p), in_axes=(0, None)))


@functools.cache
def _ramp(dom):
    """Per sample: (controlled multiplier, domain multiplier component or nan,
    the law's reference lambda_0 - a (t - t0) - b (s - s0)) along the flow."""
    lz = rb.CONTROLS[dom].correction

    def one(t, x, entry, p):
        dyn, u, _, lam = rb.solve(dom, t, x, entry, p)
        own = lam[lz.component] if lz.constraint is None else jnp.nan
        return lz.multiplier(dyn, u, p), own, lz.reference(t, dyn, entry, p)

    return eqx.filter_jit(jax.vmap(one, in_axes=(0, 0, None, None)))


def _samples(info, dom, p, n=40, span=None):
    """(ts, xs, entry) of ``dom`` over its duration in ``info`` (or ``span`` s)."""
    i = INDEX[dom]
    t0, x0 = info.t_entry[i], info.x_entry[i]
    dur = info.durations[i] if span is None else span
    ts = t0 + dur * jnp.linspace(0.0, 1.0, n)
    domain = rb.DOMAINS[dom]
    return ts, _dense(domain, t0, x0, ts, p), domain.entry(t0, x0, p)


# ------------------------------------------------------------------ (a) energy


@pytest.mark.parametrize("dom", ["kl", "hl", "hs", "ts", "tl"])
def test_uncontrolled_undamped_flow_conserves_energy(first_step, dom):
    _, info = first_step
    ts, xs, _ = _samples(info, dom, PASSIVE, span=0.03)
    e = np.asarray(_energies(dom)(xs, P))
    drift = np.max(np.abs(e - e[0])) / np.abs(e[0])
    assert drift < 1e-9, drift
    # the same check sees the controllers: with the paper's gains energy moves
    ts, xs, _ = _samples(info, dom, P, span=0.03)
    e = np.asarray(_energies(dom)(xs, P))
    assert np.max(np.abs(e - e[0])) / np.abs(e[0]) > 1e-6


# ------------------------------------------------------------------ (b) drift


@pytest.mark.parametrize("dom", ["hl", "ts", "tl"])
def test_constraint_drift(first_step, dom):
    _, info = first_step
    eta = rb.MECHANICS[dom].constraint
    ts, xs, _ = _samples(info, dom, P)
    n = xs.shape[1] // 2
    etas = jax.vmap(lambda q: eta(q, P))(xs[:, :n])
    rates = jax.vmap(lambda q, qd: jax.jacfwd(eta)(q, P) @ qd)(xs[:, :n], xs[:, n:])
    pos = float(jnp.max(jnp.abs(etas - etas[0])))
    vel = float(jnp.max(jnp.abs(rates)))
    assert pos < 1e-9 and vel < 1e-9, (pos, vel)


# ------------------------------------------------------------------ (c) impacts


def _impulse_residual(M, E, dqd):
    """Part of the momentum jump M dqd outside range(E^T) (relative): a plastic
    impact changes momentum only along the constraint normals."""
    jump = M @ dqd
    mu, *_ = np.linalg.lstsq(np.asarray(E.T), np.asarray(jump), rcond=None)
    return float(jnp.max(jnp.abs(jump - E.T @ mu)) / (jnp.max(jnp.abs(jump)) + 1e-300))


def _ke(L, q, qd):
    return float(L.kinetic(q, qd, P))


def test_knee_lock_impact(first_step):
    _, info = first_step
    x = info.x_exit[INDEX["kl"]]
    q, qd = split(x)
    assert abs(float(q[2] - q[1])) < 1e-10  # on the guard
    y = rb.RESETS["kl"](x, P)  # hl coordinates
    qh, qdh = split(y)
    assert float(qh[0]) == pytest.approx(-np.pi / 2, abs=1e-15) and float(qdh[0]) == 0.0
    np.testing.assert_allclose(qh[1:], q[jnp.array([0, 1, 3])], atol=1e-15)
    qd_plus = jnp.stack([qdh[1], qdh[2], qdh[2], qdh[3]])  # back in kl coordinates
    E = jnp.array([[0.0, -1.0, 1.0, 0.0]])
    L = rb.LAGRANGIANS["kl"]
    assert float(jnp.abs(E @ qd_plus)[0]) < 1e-12
    assert _impulse_residual(L.mass_matrix(q, P), E, qd_plus - qd) < 1e-12
    ke_minus, ke_plus = _ke(L, q, qd), _ke(L, q, qd_plus)
    assert ke_plus <= ke_minus and ke_minus - ke_plus > 1e-6
    # the hl Lagrangian sees the same kinetic energy (stance foot flat and still)
    assert _ke(rb.LAGRANGIANS["hl"], qh, qdh) == pytest.approx(ke_plus, rel=1e-12)


def test_heel_strike_impact(first_step):
    _, info = first_step
    x = info.x_exit[INDEX["hs"]]
    q, qd = split(x)
    assert abs(float(rb.frame("hs", q, P)["ns_heel"][1])) < 1e-10  # on the guard
    iota = lambda q: jnp.stack([q[0], q[1], q[1], q[2], q[3]])
    qe, qde = iota(q), iota(qd)
    y = rb.RESETS["hs"](x, P)  # ts coordinates, legs swapped
    qt, qdt = split(y)
    np.testing.assert_allclose(qt[::-1], qe, atol=1e-15)  # configuration continuous
    qde_plus = qdt[::-1]
    L = rb.LAGRANGIANS["hs_impact"]
    heel = lambda q_: rb.frame("hs_impact", q_, P)["ns_heel"]
    E = jax.jacfwd(heel)(qe)
    assert float(jnp.max(jnp.abs(E @ qde_plus))) < 1e-12
    assert _impulse_residual(L.mass_matrix(qe, P), E, qde_plus - qde) < 1e-12
    ke_minus, ke_plus = _ke(L, qe, qde), _ke(L, qe, qde_plus)
    assert ke_minus == pytest.approx(_ke(rb.LAGRANGIANS["hs"], q, qd), rel=1e-12)
    assert ke_plus <= ke_minus
    # after the swap, rooted at the new stance heel: the same motion and energy
    assert _ke(rb.LAGRANGIANS["ts"], qt, qdt) == pytest.approx(ke_plus, rel=1e-12)
    before, after = rb.frame("hs_impact", qe, P), rb.frame("ts", qt, P)
    for old, new in (("ns_heel", "s_heel"), ("s_toe", "ns_toe"), ("hip", "hip"), ("ns_ankle", "s_ankle")):
        np.testing.assert_allclose(after[new], before[old] - before["ns_heel"], atol=1e-14)
    # the held swing toe (old stance toe) is still, as ts's constraint requires
    A = jax.jacfwd(rb.swing_toe_ts)(qt, P)
    assert float(jnp.max(jnp.abs(A @ qdt))) < 1e-12
    assert float(qdt[3] - qdt[2]) >= 0.0  # the back knee unlocks by flexing


def test_toe_strike_impact(first_step):
    _, info = first_step
    x = info.x_exit[INDEX["ts"]]
    q, qd = split(x)
    assert abs(float(q[0] + np.pi / 2)) < 1e-9  # on the guard: stance foot flat
    y = rb.RESETS["ts"](x, P)  # tl coordinates
    ql, qdl = split(y)
    np.testing.assert_allclose(ql, q[1:], atol=1e-15)
    qd_plus = jnp.concatenate([jnp.zeros(1), qdl])  # thd_sf = 0 after the impact
    kappa = lambda q_: jnp.concatenate([rb.frame("ts", q_, P)["s_toe"][1:2], rb.frame("ts", q_, P)["ns_toe"]])
    E = jax.jacfwd(kappa)(q)
    L = rb.LAGRANGIANS["ts"]
    assert float(jnp.max(jnp.abs(E @ qd_plus))) < 1e-12
    assert _impulse_residual(L.mass_matrix(q, P), E, qd_plus - qd) < 1e-12
    ke_minus, ke_plus = _ke(L, q, qd), _ke(L, q, qd_plus)
    assert ke_plus <= ke_minus and ke_minus - ke_plus > 1e-6
    assert _ke(rb.LAGRANGIANS["tl"], ql, qdl) == pytest.approx(ke_plus, rel=1e-10)


# ------------------------------------------------------------------ (d) lambda-zeroing


@pytest.mark.parametrize("dom", ["hl", "hs", "ts", "tl"])
def test_lambda_zeroing_follows_the_ramp(first_step, dom):
    _, info = first_step
    ts, xs, entry = _samples(info, dom, P)
    lz = rb.CONTROLS[dom].correction
    a = float(getattr(P, LZ[dom]))
    lam0 = float(entry.memory)
    controlled, own, ref = (np.asarray(v) for v in _ramp(dom)(ts, xs, entry, P))
    if lz.constraint is None:  # the domain's own multiplier, as the flow sees it
        np.testing.assert_allclose(controlled, own, atol=1e-9)
    np.testing.assert_allclose(ref, lam0 - a * np.asarray(ts - ts[0]), atol=1e-12)
    err = np.max(np.abs(controlled - ref))
    assert err < 1e-8, err
    controlled = controlled[-1]
    # lambda_0: zero for hs (carried on from heel-lift), else the multiplier at
    # entry with lambda-zeroing off and every other law on
    x0 = xs[0]
    off = replace(P, lambda_zeroing=0.0)
    dyn, u_off, _, lam_off = rb.solve(dom, ts[0], x0, entry, off)
    expected = 0.0 if dom == "hs" else float(lz.multiplier(dyn, u_off, P))
    assert lam0 == pytest.approx(expected, abs=1e-12)
    if dom in ("hl", "tl"):  # the multiplier guards: the domain lasts lambda_0 / a
        assert float(info.durations[INDEX[dom]]) == pytest.approx(lam0 / a, rel=1e-9)
        assert lam0 > 0
    if dom == "ts":
        assert a < 0 and float(controlled) > lam0  # the toe pushes harder


# ------------------------------------------------------------------ (d') the time-independent lambda law


def _hip_x(dom, x):
    return float(rb.frame(dom, split(jnp.asarray(x))[0], P)["hip"][0])


@pytest.fixture(scope="module")
def phase_law(paper_flow, first_step):
    """The paper's gains with every ramp replaced by the phase law (a = 0), its
    rates b matched on the first step so that each multiplier moves by as much
    over its domain (a T = b dx_hip), and the step under it from the same state."""
    _, info = first_step
    rates = {}
    for dom, a in LZ.items():
        i = INDEX[dom]
        dx = _hip_x(dom, info.x_exit[i]) - _hip_x(dom, info.x_entry[i])
        assert dx > 0  # the phase grows through the domain
        rates[a] = 0.0
        rates["b" + a[1:]] = float(getattr(P, a)) * float(info.durations[i]) / dx
    p = replace(P, **rates)
    z1, info_p = _step(kf.MODEL.section.project(paper_flow.x, P), p)
    assert int(info_p.status) == OK, name(info_p.status)
    return p, _Visits(info_p)


@pytest.mark.parametrize("dom", ["hl", "hs", "ts", "tl"])
def test_time_independent_lambda_law_follows_the_phase_not_the_clock(phase_law, dom):
    p, info = phase_law
    ts, xs, entry = _samples(info, dom, p)
    b = float(getattr(p, "b_" + dom))
    lam0 = float(entry.memory)
    controlled, _, ref = (np.asarray(v) for v in _ramp(dom)(ts, xs, entry, p))
    # the reference is lambda_0 - b (x_hip - x_hip at entry), no clock in it
    s = np.array([_hip_x(dom, x) for x in xs])
    np.testing.assert_allclose(ref, lam0 - b * (s - s[0]), atol=1e-12)
    err = np.max(np.abs(controlled - ref))
    assert err < 1e-8, err  # as the ramp's (the same solve)
    if dom in ("hl", "tl"):  # the multiplier guards fire where the hip has moved lambda_0 / b
        assert lam0 > 0
        assert s[-1] - s[0] == pytest.approx(lam0 / b, rel=1e-9)


@pytest.mark.parametrize("dom", ["hl", "hs", "ts", "tl"])
def test_time_independent_lambda_law_does_not_depend_on_the_entry_time(phase_law, dom):
    """The same state entered at t0 = 0 and at t0 = 5: the same vector field at
    every later state whatever the time elapsed (the paper's ramp: not), on the
    domain and on the mode table the step runs, and the same flow to its guard."""
    p, info = phase_law
    i, modes = INDEX[dom], kf.MODEL.modes
    _, xs, _ = _samples(info, dom, p)
    x0, x = xs[0], xs[15]
    domain = rb.DOMAINS[dom]
    own = jax.jit(lambda t0, t, p_: domain.vector_field(t, x, domain.entry(t0, x0, p_), p_))  # one program

    def fields(p_):
        out = []
        for t0 in (0.0, 5.0):
            memory = modes.enter(i, t0, modes.pad(x0, i), p_)[0]
            for tau in (0.01, 0.05):
                out.append(np.asarray(own(t0, t0 + tau, p_)))
                out.append(np.asarray(modes.unpad(modes.vector_field(i, t0 + tau, modes.pad(x, i), memory, p_), i)))
        return out

    phase = fields(p)
    assert all(np.max(np.abs(f - phase[1])) <= 1e-11 * np.max(np.abs(phase[1])) for f in phase)  # table vs domain: rounding
    assert all(np.array_equal(f, phase[k % 2]) for k, f in enumerate(phase))  # no clock: bitwise
    ramp = fields(P)
    assert np.max(np.abs(ramp[0] - ramp[2])) > 1e-6  # the paper's law: the time since entry matters
    flows = [_mode_flow(jnp.asarray(i), jnp.asarray(t0), modes.pad(x0, i), p) for t0 in (0.0, 5.0)]  # one program
    assert all(int(f.status) == OK for f in flows)
    # the solver's times differ by the rounding of t0 + t (ulp(5) = 9e-16)
    assert float(flows[1].t - 5.0) == pytest.approx(float(flows[0].t), abs=1e-10)
    assert float(jnp.max(jnp.abs(flows[1].x - flows[0].x))) < 1e-10


@eqx.filter_jit
def _mode_flow(d, t0, x0, p):
    return flow(kf.MODEL.modes, d, t0, x0, p, SOLVER)


# ------------------------------------------------------------------ (e) controlled symmetries


def _shaped_field(L, q, qd, gamma):
    """Passive field of T - V(q + gamma 1) by the generic (Hessian) Lagrangian."""
    G = Lagrangian(L.kinetic, L.potential)
    rhs = -G.coriolis(q, qd, P) - G.gravity(q + gamma, P)
    return jnp.linalg.solve(G.mass_matrix(q, P), rhs)


def test_controlled_symmetries_in_kl_is_the_shaped_lagrangian_flow(first_step):
    _, info = first_step
    only_cs = replace(P, k=0.0, c=0.0, alpha=0.0)
    d = rb.DOMAINS["kl"]
    L = rb.LAGRANGIANS["kl"]
    states = jnp.stack(
        [jnp.asarray(kf.PAPER_X_STAR), info.x_entry[INDEX["kl"]], info.x_exit[INDEX["tl"]]]
    )

    @jax.jit
    @jax.vmap
    def compare(x):
        q, qd = split(x)
        f = d.vector_field(0.0, x, d.entry(0.0, x, only_cs), only_cs)[4:]
        g = _shaped_field(L, q, qd, P.gamma)
        # eq. 12 with every coordinate and input is eq. 11
        dyn = rb.MECHANICS["kl"].at(q, qd, P)
        full = PartialControlledSymmetries(L, (0, 1, 2, 3), (0, 1, 2, 3))(0.0, dyn, None, P)
        return (
            jnp.max(jnp.abs(f - g)) / jnp.max(jnp.abs(g)),
            jnp.max(jnp.abs(g - _shaped_field(L, q, qd, 0.0))),
            jnp.max(jnp.abs(full - ControlledSymmetries(L)(0.0, dyn, None, P))),
        )

    rel, shaped, partial = (np.asarray(v) for v in compare(states))
    assert np.all(rel < 1e-10), rel
    assert np.all(shaped > 1e-2)  # gamma matters
    assert np.all(partial < 1e-13), partial


# ------------------------------------------------------------------ laws, reactions


def test_scuffing_prevention_lifts_the_toe():
    x = jnp.asarray(kf.PAPER_X_STAR)
    q, qd = split(x)
    dyn = rb.MECHANICS["kl"].at(q, qd, P)
    scuff = rb.CONTROLS["kl"].laws[2]
    u = scuff(0.0, dyn, None, P)
    assert float(u[3]) > 0 and float(jnp.max(jnp.abs(u[:3]))) == 0.0
    J = jax.jacfwd(rb._point("kl", "ns_toe"))(q, P)
    assert float((J @ jnp.linalg.solve(dyn.M, dyn.B @ u))[1]) > 0  # toe accelerates up


def test_flat_foot_centre_of_pressure_balances_the_foot(first_step):
    """The CoP from whole-body momentum equals the one from the stance foot's own
    moment balance about its ankle: x_p = x_A + (-r_a F_x + r_f m_f g - u_ankle) / F_y."""
    _, info = first_step
    ts, xs, entry = _samples(info, "kl", P, n=5)
    for t, x in zip(ts, xs):
        dyn, u, qdd, lam = rb.solve("kl", t, x, entry, P)
        r = rb.reactions("kl", dyn, qdd, lam, P)
        F = r["stance_force"]
        xa = rb.frame("kl", dyn.q, P)["s_ankle"][0]
        x_p = xa + (-P.r_a * F[0] + P.r_f * P.m_f * P.g - u[0]) / F[1]
        assert float(r["cop"]) == pytest.approx(float(x_p), abs=1e-10)


# ------------------------------------------------------------------ (e') feasibility on the feet

_FREE = {"kl": ("ns_toe", "ns_heel"), "hl": ("ns_toe", "ns_heel"), "hs": ("ns_toe", "s_heel"),
         "ts": ("ns_heel",), "tl": ("ns_heel",)}  # free foot points (the guard's and the held ones not)


@functools.cache
def _balance(dom):
    """Per sample: (stance normal, friction ratio, centre of pressure ahead of the
    stance heel, pinned point's normal, held toe's (normal, ratio), least free
    point height, knee margin) from the momentum balance of the seven point
    masses, sum m_i (a_i + g y) = ground forces, with a_i differentiated twice
    from their positions along the closed loop's (qdd, lambda)."""
    n = len(kf.COORDINATES[dom])

    def one(t, x, entry, p):
        q, qd = x[:n], x[n:]
        _, _, qdd, lam = rb.solve(dom, t, x, entry, p)
        pos = lambda q_: rb.frame(dom, q_, p)["masses"]
        vel = lambda q_, v_: jax.jvp(pos, (q_,), (v_,))[1]
        acc = jax.jvp(vel, (q, qd), (qd, qdd))[1]
        m = jnp.stack([p.M, p.m_t, p.m_c, p.m_f, p.m_t, p.m_c, p.m_f])[:, None]
        f = m * (acc + jnp.stack([0.0, p.g]))
        pts = rb.frame(dom, q, p)
        toe = lam if dom in ("ts", "tl") else jnp.zeros(2)
        cross = lambda r, v: r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]
        F = f.sum(0) - toe
        moment = cross(pos(q), f).sum() - cross(pts["ns_toe"], toe)
        pinned = F[1] - (lam[0] if dom == "hl" else 0.0)
        knee = q[3] - q[2] if dom == "ts" else q[2] - q[1]
        low = jnp.min(jnp.stack([pts[k][1] for k in _FREE[dom]]))
        return (F[1], jnp.abs(F[0]) / F[1], moment / F[1] - pts["s_heel"][0], pinned,
                toe[1], jnp.abs(toe[0]) / toe[1], low, knee)

    return eqx.filter_jit(jax.vmap(one, in_axes=(0, 0, None, None)))


def test_feasibility_margins_are_the_ground_reactions_at_the_sampled_states(paper_flow, first_step):
    """Each feasibility margin of the gait quantities equals its direct computation
    at the step's sampled states, and each smooth minimum lies within its stated
    bound, [exact - tau log n, exact]. The direct side integrates each domain
    again (rtol 1e-12, the gait quantities' at rtol 1e-10: states agree to ~1e-9)
    and takes the ground reaction from the point masses' momentum balance, not
    from the model's ``reactions``; forces of ~10 N: 1e-6 N, metres 1e-7."""
    from jaxwalk.studies.records import feasibility_of

    _, info = first_step
    n = 40  # samples per domain (as _samples: its integrators compiled once)
    block = feasibility_of(kf.MODEL, kf.MODEL.section.project(paper_flow.x, P), P, SOLVER, n)
    got = {dom: [np.asarray(v) for v in _balance(dom)(*_samples(info, dom, P, n), P)] for dom in kf.ORDER}
    normal = np.concatenate([got[d][0] for d in kf.ORDER] + [got["ts"][4]])
    ratio = np.concatenate([got[d][1] for d in kf.ORDER] + [got["ts"][5]])
    cop = np.concatenate([got[d][2] for d in ("kl", "hl", "tl")])
    foot = float(P.r_h + P.r_t)
    direct = {
        "min_normal": normal.min(),
        "friction_margin": float(P.mu) - ratio.max(),
        "cop_margin": np.minimum(cop, foot - cop).min(),
        "pinned_margin": np.concatenate([got[d][3] for d in ("hl", "hs", "ts")]).min(),
        "margin_scuff": np.concatenate([got[d][6][1:] for d in kf.ORDER]).min(),  # entry samples left out
        "margin_hyperextension": np.concatenate([got[d][7][1:] for d in ("ts", "tl")]).min(),
    }
    tol = {"min_normal": 1e-6, "friction_margin": 1e-7, "cop_margin": 1e-7, "pinned_margin": 1e-6,
           "margin_scuff": 1e-7, "margin_hyperextension": 1e-7}
    assert set(block["margins"]) == set(direct)
    for k, v in direct.items():
        exact, smooth = block["margins"][k], block["smooth"][k]
        assert exact == pytest.approx(v, abs=tol[k]), k
        assert exact - kf.FEASIBILITY[k] * np.log(5 * n) <= smooth <= exact, k
    # the paper's gains are not feasible on their feet: the centre of pressure leaves
    # the foot (and the pinned toe pulls in hl), though the foot is pressed down
    assert not block["feasible"] and {"cop_margin", "pinned_margin"} <= set(block["violated"])
    assert block["violated"] == [k for k in direct if block["margins"][k] < 0]
    assert block["margins"]["min_normal"] > 0


def test_the_ground_figure_draws_the_step_with_the_sole_flat_where_the_cop_margin_is_taken(first_step, tmp_path):
    """``fixedpoint``'s ground.png: the stance foot's forces, friction ratios and centre
    of pressure along the step. Its inputs are the domains' outputs: ``foot_flat`` is 1
    exactly in the domains whose centre of pressure ``cop_margin`` reads (kl, hl, tl)
    and 0 elsewhere, ``sole_length`` is r_h + r_t and ``friction_limit`` mu."""
    from jaxwalk import plots

    _, info = first_step
    samples = []
    for dom in kf.ORDER:
        ts, xs, entry = _samples(info, dom, P, 40)  # the feasibility test's samples: compiled once
        outs = jax.jit(jax.vmap(lambda t, x, e: rb.DOMAINS[dom].outputs(t, x, e, P), in_axes=(0, 0, None)))(
            ts, xs, entry)
        assert np.all(np.asarray(outs["foot_flat"]) == float(dom in ("kl", "hl", "tl"))), dom
        assert np.allclose(outs["sole_length"], float(P.r_h + P.r_t)) and np.allclose(outs["friction_limit"], P.mu)
        samples.append((INDEX[dom], ts, xs, outs))
    plots.ground(kf.MODEL, samples, tmp_path / "ground.png")
    assert (tmp_path / "ground.png").stat().st_size > 10_000


def test_a_stance_rest_angle_of_its_own_moves_the_stance_ankle_torque_alone(first_step):
    """dtheta0_stance shifts the stance ankle's spring by k dtheta0 in every domain
    and leaves the swing ankle's (and every other input) as it was; the flow sees
    it, on the mode table as on the domains, except in hs, where lambda-zeroing
    sets the stance-ankle torque."""
    _, info = first_step
    d = 0.1
    shifted = replace(P, dtheta0_stance=d)
    for dom in kf.ORDER:
        i = INDEX[dom]
        x = info.x_entry[i]
        sd = rb.CONTROLS[dom].laws[0]
        dyn = rb.MECHANICS[dom].at(*split(x), P)
        du = np.asarray(sd(0.0, dyn, None, shifted) - sd(0.0, dyn, None, P))
        assert du[0] == pytest.approx(float(P.k) * d, rel=1e-12) and np.all(du[1:] == 0.0), dom
        modes = kf.MODEL.modes
        xp = modes.pad(x, i)
        f0 = modes.vector_field(i, 0.0, xp, modes.enter(i, 0.0, xp, P)[0], P)
        f1 = modes.vector_field(i, 0.0, xp, modes.enter(i, 0.0, xp, shifted)[0], shifted)
        g0 = rb.DOMAINS[dom].vector_field(0.0, x, rb.DOMAINS[dom].entry(0.0, x, P), P)
        g1 = rb.DOMAINS[dom].vector_field(0.0, x, rb.DOMAINS[dom].entry(0.0, x, shifted), shifted)
        if dom == "hs":  # lambda-zeroing sets hs's stance-ankle torque (the virtual heel's) whatever the spring's
            assert float(jnp.max(jnp.abs(f1 - f0))) < 1e-9
        else:
            assert float(jnp.max(jnp.abs(f1 - f0))) > 1e-3  # the flow sees it
        np.testing.assert_allclose(modes.unpad(f1 - f0, i), g1 - g0, atol=1e-9)


# ------------------------------------------------------------------ (f) the paper's start


def test_paper_initial_condition_reaches_knee_lock_near_x_star(paper_flow):
    """From the paper's q0, qd0 kl ends at knee-lock after h0 / |hdot0| ~ 0.6 ms.

    The paper's x* is not the image of its own q0: th_st moves 0.00102 from q0 to
    x* while thd_st * t_lock = 0.00053, so the two differ by ~5e-4 in position
    in any model. We get positions within 5e-4 of x* and velocities within 0.014
    (swing calf and foot rates; the 2.5 g foot makes them the most model-sensitive
    numbers). The bounds are 2x those."""
    f = paper_flow
    assert int(f.status) == OK
    x, xs = np.asarray(f.x), np.asarray(kf.PAPER_X_STAR)
    assert abs(x[2] - x[1]) < 1e-10
    h0 = kf.PAPER_Q0[2] - kf.PAPER_Q0[1]
    hd0 = kf.PAPER_QD0[2] - kf.PAPER_QD0[1]
    assert float(f.t) == pytest.approx(-h0 / hd0, rel=0.02)
    assert np.max(np.abs(x[:4] - xs[:4])) < 1e-3
    assert np.max(np.abs(x[4:] - xs[4:])) < 0.03


def test_ground_checks_flag_the_paper_gait(first_step):
    """The model (knees_feet.py): with the paper's gains the controlled-symmetries stance-ankle torque
    (~0.8 N m) puts the centre of pressure behind the 5 cm heel: a real flat foot
    would tip. ``build(ground_checks=True)`` makes that the ``tip`` failure; the
    default model (the paper's) only reports it."""
    _, info = first_step
    x = jnp.asarray(kf.PAPER_X_STAR)
    checked = dict(rb.build(ground_checks=True).domains[INDEX["kl"]].failures)
    default = dict(rb.MODEL.domains[INDEX["kl"]].failures)
    assert "tip" not in default and "slip" not in default
    entry = rb.DOMAINS["kl"].entry(0.0, x, P)
    assert float(checked["tip"](0.0, x, entry, P)) < 0  # CoP behind the heel
    assert float(checked["slip"](0.0, x, entry, P)) > 0  # |f_x| / f_y ~ 0.16 < mu
    assert float(checked["contact_pull"](0.0, x, entry, P)) > 0
    out = rb.DOMAINS["kl"].outputs(0.0, x, entry, P)
    assert -0.05 < float(out["stance_cop"]) < 0.0  # metres ahead of the heel
    # the reason: the ankle torque exceeds what the normal force can hold at the heel
    assert float(out["u"][0]) > float(P.r_h * out["stance_normal"])


@pytest.mark.parametrize("dom, coords", [("hl", (1, 2, 3)), ("tl", (0, 1, 2))])
def test_partial_controlled_symmetries_shapes_the_actuated_block(first_step, dom, coords):
    """Eq. 12 as the model applies it: hl shapes (th_st, th_nst, th_nsf) through B's
    matching rows; tl the first 3 coordinates with the top-left 3x3 block, and the
    swing ankle gets nothing."""
    _, info = first_step
    q, qd = split(info.x_entry[INDEX[dom]])
    dyn = rb.MECHANICS[dom].at(q, qd, P)
    law = rb.CONTROLS[dom].laws[1]
    assert isinstance(law, PartialControlledSymmetries)
    u = law(0.0, dyn, None, P)
    c = jnp.array(coords)
    shift = jnp.zeros_like(q).at[c].set(P.gamma)
    G = Lagrangian(rb.LAGRANGIANS[dom].kinetic, rb.LAGRANGIANS[dom].potential)
    dN = G.gravity(q, P) - G.gravity(q + shift, P)
    np.testing.assert_allclose((dyn.B @ u)[c], dN[c], atol=1e-13)
    assert float(jnp.max(jnp.abs(dN[c]))) > 1e-2
    if dom == "tl":
        assert float(u[3]) == 0.0  # the swing ankle gets none


def test_forward_mode_derivative_of_the_biped_step_map_matches_finite_differences():
    """Near the branch point at gamma = 0.065 (below the fold; the paper's 0.08 has
    no fixed point), the forward-mode derivative of the step map along a direction
    matches 4th-order central differences (h = 1e-4, solves at rtol 1e-12: noise
    ~1e-13/h ~ 1e-9) to the issue's 1e-6. The full 7x7 Jacobian at the converged
    branch point is checked by experiments/biped_jacobian.py (it compiles Newton and
    jacfwd of the whole step: minutes, too slow for the test run)."""
    solver = jw.Solver(rtol=1e-12, atol=1e-13)
    p = kf.Params(gamma=0.065)
    z = jnp.array([0.0828, -0.372, -1.9396, 1.1198, -0.1993, -9.4115, -9.3927])
    v = jnp.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.6])
    # one program: the step map's values for the differences are the primal outputs
    # of its jvp (a second program for the step alone would double the compile)
    jvp = jax.jit(lambda z, v: jax.jvp(jw.step_map(kf.MODEL, p, solver), (z,), (v,)))
    f = lambda z_: jvp(z_, v)[0]
    z1, dz1 = jvp(z, v)
    h = 1e-4
    fd = (-f(z + 2 * h * v) + 8 * f(z + h * v) - 8 * f(z - h * v) + f(z - 2 * h * v)) / (12 * h)
    assert float(jnp.max(jnp.abs(z1 - z))) < 0.05  # near the fixed point
    err = float(jnp.max(jnp.abs(fd - dz1)))
    assert err < 1e-6, err
    assert float(jnp.max(jnp.abs(dz1))) > 0.1  # a derivative that is not trivially small


def test_a_domains_vector_field_guard_and_failures_share_one_traced_closed_loop():
    """hl's vector field, its guard (the heel's multiplier) and its failures (the
    ground reactions) call one jitted closed loop: one sub-program in the traced
    program, traced once, however many call sites there are (inlined, every call
    site traced the mass matrix, the control and the constraint solve again)."""
    dom = rb.MODEL.domains[INDEX["hl"]]
    x = jnp.asarray([-1.5, 0.1, -0.3, -1.9, 0.5, 0.8, -1.0, -3.0])

    def at(x):
        entry = dom.entry(0.0, x, P)
        return (dom.vector_field(0.1, x, entry, P), dom.guard(0.1, x, entry, P),
                [f(0.1, x, entry, P) for _, f in dom.failures])

    calls = [e for e in jax.make_jaxpr(at)(x).eqns if e.params.get("name") == "jitted"]
    assert len(calls) >= 3 and len({id(e.params["jaxpr"]) for e in calls}) == 1, len(calls)
