"""Physics checks of the zoo's flows and impacts (the foundation's standards).

Tolerances: flows are integrated at rtol 1e-12 / atol 1e-13 (Tsit5), so energy
and constraint drift over one step are expected near 1e-11; the bound 1e-9 is
the issue's. Impacts are linear algebra at one state: 1e-12.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TIGHT, flow_of, gait

import jaxwalk as jw
from jaxwalk.hybrid import DomainModes, Mechanics, mechanical
from jaxwalk.mechanics import Lagrangian
from jaxwalk.models import compass, kneed


def _energy_drift(m, p, z):
    """Max relative energy change within each domain of one step from z."""
    _, info = jw.simulate.step_jit(m.MODEL, z, p, TIGHT)
    assert int(info.status) == 0
    drifts = []
    for _, ts, xs, out in jw.trajectory(m.MODEL, info, p, TIGHT, n=50):
        e = np.asarray(out["energy"] if "energy" in out else out["stance_energy"])
        drifts.append(np.max(np.abs(e - e[0])) / np.max(np.abs(e)))
    return drifts


@pytest.mark.parametrize("name", ["compass", "kneed", "simplest"])
def test_passive_flow_conserves_energy_over_a_step(name):
    m, p, g = gait(name)
    drifts = _energy_drift(m, p, g.z)
    assert max(drifts) < 1e-9, drifts


def test_controlled_symmetries_flow_is_the_shaped_lagrangian_flow():
    """Eq. 11: with u = B^-1 (N(q) - N(q + gamma)), the closed loop equals the
    passive flow of T - V(q + gamma 1)."""
    p = compass.Params(slope=0.0, gamma=0.07)
    L = compass.LAGRANGIAN
    shaped = Lagrangian(L.kinetic, lambda q, p_: L.potential(q + p_.gamma, p_))
    dom = compass.SINGLE_SUPPORT
    rng = np.random.default_rng(3)
    for x in rng.uniform(-1, 1, (5, 4)):
        x = jnp.array(x)
        f = dom.vector_field(0.0, x, None, p)
        q, qd = x[:2], x[2:]
        qdd = jnp.linalg.solve(shaped.mass_matrix(q, p), -shaped.coriolis(q, qd, p) - shaped.gravity(q, p))
        np.testing.assert_allclose(f[2:], qdd, rtol=1e-12, atol=1e-12)
        assert float(jnp.max(jnp.abs(f[2:] - dom.vector_field(0.0, x, None, compass.Params(slope=0.0))[2:]))) > 1e-3


IMPACTS = [
    ("compass heel-strike", compass, compass.SINGLE_SUPPORT.reset, compass.LAGRANGIAN, 0),
    ("kneed knee-lock", kneed, kneed.UNLOCKED_DOMAIN.reset, kneed.LOCKED, 0),
    ("kneed heel-strike", kneed, kneed.LOCKED_DOMAIN.reset, kneed.UNLOCKED, 1),
]


@pytest.mark.parametrize("label,m,reset,target_L,domain", IMPACTS, ids=[i[0] for i in IMPACTS])
def test_plastic_impact_zeroes_constrained_velocity_and_loses_energy(label, m, reset, target_L, domain):
    _, p, g = gait(m.__name__.split(".")[-1])
    _, info = jw.simulate.step_jit(m.MODEL, g.z, p, TIGHT)
    x = m.MODEL.table.unpad(info.x_exit[domain], domain)  # the state on this domain's guard
    q, qd_minus, qd_plus = reset.impact(x, p)
    E = jax.jacfwd(reset.kappa)(q, p)
    np.testing.assert_allclose(E @ qd_plus, 0.0, atol=1e-12)
    L = reset.lagrangian
    T_minus, T_plus = L.kinetic(q, qd_minus, p), L.kinetic(q, qd_plus, p)
    assert T_plus < T_minus
    # The target state (projected, relabelled) carries the same kinetic energy:
    # the new root really is at rest after the impact.
    y = reset(x, p)
    n = y.shape[0] // 2
    np.testing.assert_allclose(target_L.kinetic(y[:n], y[n:], p), T_plus, rtol=1e-12)


def test_compass_impact_conserves_angular_momentum_about_the_contact_and_the_hip():
    """Independent of eq. 9: the classical compass-gait impact conserves angular
    momentum of the whole walker about the new contact, and of the trailing leg
    about the hip (Goswami et al. 1996)."""
    _, p, g = gait("compass")
    x = compass.MODEL.section.embed(g.z, p)
    y = compass.SINGLE_SUPPORT.reset(x, p)

    def momenta(q, qd, foot):  # about `foot` (world) for all, about hip for the leg
        r, v = jax.jvp(lambda q_: compass._points(q_, p), (q,), (qd,))
        r = r + foot
        cross = lambda a, b: a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
        ms = np.array([p.hip_mass, p.leg_mass, p.leg_mass])
        return r, v, ms, cross

    # before: stance foot at 0, impact point = swing foot
    q0, qd0 = x[:2], x[2:]
    contact = compass.swing_foot(q0, p)
    r, v, ms, cross = momenta(q0, qd0, jnp.zeros(2))
    H_before = jnp.sum(ms * cross(r - contact, v))
    Hleg_before = ms[1] * cross(r[1] - r[0], v[1])  # old stance leg about the hip
    # after: new stance foot at `contact`
    r2, v2, _, _ = momenta(y[:2], y[2:], contact)
    H_after = jnp.sum(ms * cross(r2 - contact, v2))
    Hleg_after = ms[2] * cross(r2[2] - r2[0], v2[2])  # it is now the swing leg
    np.testing.assert_allclose(H_after, H_before, rtol=1e-12)
    np.testing.assert_allclose(Hleg_after, Hleg_before, rtol=1e-12)


def test_holonomic_constraint_drift_stays_below_1e9():
    """A Cartesian pendulum integrated as a constrained domain through the core
    (eq. 8): |eta| and |A qd| stay below 1e-9 over several swings."""
    m, l, g = 1.0, 1.0, 9.81
    L = Lagrangian(lambda q, qd, p: 0.5 * m * qd @ qd, lambda q, p: m * g * q[1])
    eta = lambda q, p: jnp.array([(q @ q - l**2) / 2])
    never = lambda t, x, entry, p: jnp.asarray(1.0)
    dom = mechanical("rod", ("x", "y"), Mechanics(L, constraint=eta), never, lambda x, p: x, max_duration=5.0)
    th = 1.2
    x0 = jnp.array([l * np.sin(th), -l * np.cos(th), 0.0, 0.0])
    f = flow_of(dom, 0.0, x0, None, TIGHT)
    assert jw.STATUSES[int(f.status)] == "time_limit"
    ts = jnp.linspace(0.0, 5.0, 200)
    xs = jw.simulate.sample_mode(DomainModes((dom,)), jnp.asarray(0), jnp.asarray(0.0), x0, ts, None, TIGHT)
    drift = jax.vmap(lambda x: eta(x[:2], None)[0])(xs)
    vel = jax.vmap(lambda x: x[:2] @ x[2:])(xs)
    assert float(jnp.max(jnp.abs(drift))) < 1e-9
    assert float(jnp.max(jnp.abs(vel))) < 1e-9
    energy = jax.vmap(lambda x: L.energy(x[:2], x[2:], None))(xs)
    assert float(jnp.max(jnp.abs(energy - energy[0]))) < 1e-9 * abs(float(energy[0]))
