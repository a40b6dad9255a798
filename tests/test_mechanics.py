"""Mechanics by autodiff against hand derivations."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxwalk  # noqa: F401  (float64)
from jaxwalk.hybrid import Mechanics
from jaxwalk.mechanics import Lagrangian, PointMasses, point_mass_energies, unit

m1, m2, l1, l2, g = 1.3, 0.7, 0.9, 0.6, 9.81


def _double_pendulum(kind="energies"):
    """From its energies (the generic Hessian path) or as PointMasses (the
    Jacobian path): both must give the hand-derived matrices."""

    def pos(q, p):
        a = l1 * jnp.stack([jnp.sin(q[0]), -jnp.cos(q[0])])
        return jnp.stack([a, a + l2 * jnp.stack([jnp.sin(q[1]), -jnp.cos(q[1])])])

    masses, grav = (lambda p: jnp.array([m1, m2])), (lambda p: g)
    if kind == "points":
        return PointMasses(pos, masses, grav)
    return Lagrangian(*point_mass_energies(pos, masses, grav))


KINDS = pytest.mark.parametrize("kind", ["energies", "points"])


@KINDS
def test_double_pendulum_mass_matrix_equals_hand_derived(kind):
    L = _double_pendulum(kind)
    for q in np.random.default_rng(0).uniform(-3, 3, (5, 2)):
        c = np.cos(q[0] - q[1])
        hand = np.array([[(m1 + m2) * l1**2, m2 * l1 * l2 * c], [m2 * l1 * l2 * c, m2 * l2**2]])
        np.testing.assert_allclose(L.mass_matrix(jnp.array(q), None), hand, rtol=0, atol=1e-12)


@KINDS
def test_double_pendulum_coriolis_and_gravity_equal_hand_derived(kind):
    L = _double_pendulum(kind)
    rng = np.random.default_rng(1)
    for q, qd in zip(rng.uniform(-3, 3, (5, 2)), rng.uniform(-4, 4, (5, 2))):
        s = np.sin(q[0] - q[1])
        hand_c = np.array([m2 * l1 * l2 * s * qd[1] ** 2, -m2 * l1 * l2 * s * qd[0] ** 2])
        hand_n = np.array([(m1 + m2) * g * l1 * np.sin(q[0]), m2 * g * l2 * np.sin(q[1])])
        np.testing.assert_allclose(L.coriolis(jnp.array(q), jnp.array(qd), None), hand_c, atol=1e-12)
        np.testing.assert_allclose(L.gravity(jnp.array(q), None), hand_n, atol=1e-12)


def test_unit_vector_convention_is_clockwise_from_vertical():
    np.testing.assert_allclose(unit(jnp.array(0.0)), [0.0, 1.0])
    np.testing.assert_allclose(unit(jnp.array(np.pi / 2)), [1.0, 0.0], atol=1e-15)


def test_holonomic_multiplier_of_a_cartesian_pendulum_is_the_rod_tension():
    """A mass on a rod, in Cartesian (x, y) with eta = (x^2 + y^2 - l^2)/2: lambda
    times |A| is the rod tension m (v^2/l + g cos) (pointing inwards)."""
    m, l = 2.0, 1.5
    L = Lagrangian(
        lambda q, qd, p: 0.5 * m * qd @ qd, lambda q, p: m * g * q[1]
    )
    mech = Mechanics(L, constraint=lambda q, p: jnp.array([(q @ q - l**2) / 2]))
    th, thd = 0.4, 1.7  # angle from the downward vertical
    q = l * jnp.array([jnp.sin(th), -jnp.cos(th)])
    qd = l * thd * jnp.array([jnp.cos(th), jnp.sin(th)])
    dyn = mech.at(q, qd, None)
    qdd, lam = dyn.accelerations(jnp.zeros(0))
    tension = m * (l * thd**2 + g * np.cos(th))
    force = dyn.A.T @ lam  # constraint force on the mass
    np.testing.assert_allclose(force, -tension * q / l, atol=1e-12)
    np.testing.assert_allclose(dyn.A @ qdd + dyn.a, 0.0, atol=1e-12)
    np.testing.assert_allclose(qdd @ jnp.array([jnp.cos(th), jnp.sin(th)]), -g * np.sin(th), atol=1e-12)


@KINDS
def test_double_pendulum_energies_equal_hand_derived(kind):
    """T = (m1 + m2) l1^2 w1^2 / 2 + m2 l1 l2 cos(q1 - q2) w1 w2 + m2 l2^2 w2^2 / 2 and
    V = -(m1 + m2) g l1 cos q1 - m2 g l2 cos q2 (angles from the downward vertical),
    at random states; and T = qd^T M qd / 2 with the mass matrix, which on the
    point-mass path comes from the position Jacobians (J^T m J), not from T."""
    L = _double_pendulum(kind)
    rng = np.random.default_rng(2)
    for q, qd in zip(rng.uniform(-3, 3, (5, 2)), rng.uniform(-4, 4, (5, 2))):
        c = np.cos(q[0] - q[1])
        hand_t = 0.5 * (m1 + m2) * l1**2 * qd[0] ** 2 + m2 * l1 * l2 * c * qd[0] * qd[1] + 0.5 * m2 * l2**2 * qd[1] ** 2
        hand_v = -(m1 + m2) * g * l1 * np.cos(q[0]) - m2 * g * l2 * np.cos(q[1])
        q, qd = jnp.array(q), jnp.array(qd)
        np.testing.assert_allclose(L.kinetic(q, qd, None), hand_t, rtol=1e-13)
        np.testing.assert_allclose(L.potential(q, None), hand_v, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(L.energy(q, qd, None), hand_t + hand_v, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(0.5 * qd @ L.mass_matrix(q, None) @ qd, hand_t, rtol=1e-13)
