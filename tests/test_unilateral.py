"""Unilateral contacts (jaxwalk.hybrid.contacts) against closed-form and conserved
answers, on small chains built with the same compiler as the biped's table:

- a body standing on one point, pulled up by a force ``a t``: the contact lets go
  at ``t = m g / a``, not before;
- a two-link pendulum striking its joint stop: the plastic impact keeps the angular
  momentum about the pivot, the links stay on the stop while its torque pushes,
  and they let go where it falls to zero (closed form: where the links pass the
  vertical);
- a foot on its heel and toe, its centre of pressure driven back by a push: it
  pivots on the heel when the toe's share of the moment reaches zero (closed form),
  not before;
- the compass gait (point feet) under unilateral contacts: the paper's answers.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwalk as jw
from jaxwalk.control import Push
from jaxwalk.hybrid import HybridModel, Section
from jaxwalk.hybrid.chain import Chain, Chart, Mode, angles_of, compile, reaction, virtual_work
from jaxwalk.hybrid.contacts import Edge, Unilateral, transition
from jaxwalk.mechanics import unit
from jaxwalk.params import param

TIGHT = jw.Solver(rtol=1e-12, atol=1e-13)
TOL = 1e-9


class P(eqx.Module):
    g: float = param(9.81, "gravity")
    push: float = param(0.0, "push rate [N/s]")
    mu: float = param(10.0, "friction")
    m1: float = param(1.0, "mass 1")
    m2: float = param(1.0, "mass 2")
    l1: float = param(1.0, "length 1")
    l2: float = param(1.0, "length 2")


def _table(points, masses, unilateral, modes, edges, forces, rows=(), pushes=(), max_visits=4):
    """A graph table of a small chain: ``points(a, root, p)``; ``modes``: ``(name, chart,
    active constraints, rows held)``; ``forces(chain, dyn, qdd, lam, u, p) -> (K,)``
    each constraint's force where active (its gap comes from ``unilateral.gaps``)."""
    chain = Chain(points, masses, lambda p: p.g, lambda a: jnp.zeros(0), rows, fixed=0.0)
    n = max(len(c.coordinates) for _, c, _, _ in modes)
    declared = tuple(Mode(name, chart, held, (), (), ("fall",), {}, pushes=pushes) for name, chart, _, held in modes)
    active = {name: act for name, _, act, _ in modes}
    from jaxwalk.hybrid import contacts

    extra = contacts.columns(unilateral, tuple(active), active, edges, {m: c for m, c, _, _ in modes}, n, 2)

    def conditions(dyn, u, qdd, lam, p):
        a = angles_of(dyn.row["angles"], dyn.q, 0.0)
        gaps = unilateral.gaps(chain, a, dyn.row["root"], p)
        edges_ = jnp.where(dyn.row["constraint_active"], forces(chain, dyn, qdd, lam, u, p), gaps)
        return jnp.where(dyn.row["edge_on"], edges_, 1.0), jnp.ones(1)

    def outputs(dyn, u, qdd, lam, p):
        a = angles_of(dyn.row["angles"], dyn.q, 0.0)
        return {"force": forces(chain, dyn, qdd, lam, u, p), "gap": unilateral.gaps(chain, a, dyn.row["root"], p)}

    table = compile(chain, declared, edges=unilateral.names, failures=("fall",), section=(0, len(unilateral.names)),
                    conditions=conditions, outputs=outputs, own_outputs=lambda d, out: out,
                    transition=lambda *a: transition(unilateral, TOL, *a), cycle=False, max_visits=max_visits,
                    max_duration=3.0, columns=extra)
    return HybridModel("chain", (), Section((), lambda z, p: z, lambda x, p: x), lambda i, x, p: jnp.zeros((1, 2)),
                       lambda info, p: jnp.zeros(2), modes=table)


def _log(info, names):
    return [(names[int(m)], float(t), float(d)) for m, t, d in zip(info.modes, info.t_entry, info.durations) if m >= 0]


# ---------------------------------------------------------------- a body pulled off the ground


def test_a_body_pulled_up_by_a_growing_force_lets_go_at_its_weight_and_not_before():
    """A point mass on a rod standing upright on one contact point, pulled up at the
    mass by ``F = a t``: the ground's force is ``m g - a t`` (nothing moves), so the
    contact lets go at ``t = m g / a``, into a set the model does not declare
    (flight): ``undeclared``, at that time, to the event tolerance."""
    def points(a, root, p):
        top = p.l1 * unit(a[0])
        return {"foot": jnp.zeros(2), "top": top, "masses": top[None]}

    U = Unilateral(points=(("foot", "foot"),), stops=(), swap=(0,), swapped={"foot": "foot"})
    model = _table(points, lambda p: jnp.stack([p.m1]), U, [("stand", Chart(("th",), (0,), True), ("foot",), ())],
                   {"stand": {}}, lambda chain, dyn, qdd, lam, u, p: jnp.stack(
                       [reaction(chain, dyn, qdd, lam, p, jnp.zeros(0, bool))[0][1]]),
                   pushes=(Push(jnp.asarray(True), 0, (0.0, 1.0)),))
    p = P(push=8.0, m1=1.3)
    x0 = jnp.zeros(2)  # upright, at rest: balanced exactly
    _, info = jw.approach(model, 0, x0, p, TIGHT)
    assert jw.STATUSES[int(info.status)] == "undeclared"
    (mode, t0, duration), = _log(info, model.domain_names)
    expected = float(p.m1 * p.g / p.push)
    assert abs(duration - expected) < 1e-9 * expected
    samples = jw.trajectory(model, info, p, TIGHT, n=20)[0][3]["force"][:, 0]
    ts = np.linspace(0.0, duration, 20)
    np.testing.assert_allclose(samples, float(p.m1 * p.g) - float(p.push) * ts, atol=1e-9)
    assert np.all(samples[:-1] > 0)


# ---------------------------------------------------------------- a pendulum and its stop


def _pendulum():
    def points(a, root, p):
        joint = p.l1 * unit(a[0])
        tip = joint + p.l2 * unit(a[1])
        # masses half way along the upper link, at the joint and at the tip (the floating
        # impact model needs the pivot's position fixed by the masses: not all on a line
        # through a massless end with nothing off it)
        return {"pivot": jnp.zeros(2), "joint": joint, "tip": tip, "masses": jnp.stack([joint / 2, joint, tip])}

    U = Unilateral(points=(("pivot", "base"),), stops=(("stop", (1, 0)),), swap=(0, 1),
                   swapped={"pivot": "pivot", "stop": "stop"})

    def forces(chain, dyn, qdd, lam, u, p):
        F = reaction(chain, dyn, qdd, lam, p, jnp.zeros(0, bool))[0]
        return jnp.stack([F[1], virtual_work(chain, dyn, qdd, lam, u, jnp.asarray([0.0, 1.0]), p)])

    modes = [("free", Chart(("a0", "a1"), (0, 1), True), ("pivot",), ()),
             ("stopped", Chart(("a0",), (0, 0), True), ("pivot", "stop"), ())]
    edges = {"free": {"stop": Edge((("stopped", False, None),))}, "stopped": {"stop": Edge((("free", False, None),))}}
    return _table(points, lambda p: jnp.stack([p.m1, p.m1, p.m2]), U, modes, edges, forces, max_visits=3)


def _angular_momentum(a, ad, p):
    """About the pivot: m1 half way along the first link and m1 at the joint, m2 at the tip."""
    joint, tip = p.l1 * unit(a[0]), p.l1 * unit(a[0]) + p.l2 * unit(a[1])
    vj = p.l1 * ad[0] * jnp.stack([jnp.cos(a[0]), -jnp.sin(a[0])])
    vt = vj + p.l2 * ad[1] * jnp.stack([jnp.cos(a[1]), -jnp.sin(a[1])])
    cross = lambda r, v: r[0] * v[1] - r[1] * v[0]  # noqa: E731
    return p.m1 * cross(joint / 2, vj / 2) + p.m1 * cross(joint, vj) + p.m2 * cross(tip, vt)


def test_a_pendulum_striking_its_stop_keeps_its_angular_momentum_and_lets_go_at_the_vertical():
    """Hanging from its pivot, bent, the lower link closing onto the stop (masses: m1
    half way along the upper link and m1 at the joint, m2 at the tip): the plastic impact keeps the
    angular momentum about the pivot (the pivot's impulse has no moment there, the
    stop's is internal); the straight pendulum then swings on the stop, whose torque
    (the tip's momentum balance about the joint) is ``l2 m2 g sin(phi) (1 - K L)``
    with ``K = (m1 c + m1 l1 + m2 L) / (m1 c^2 + m1 l1^2 + m2 L^2)``, ``c = l1 / 2``, ``L = l1 + l2``, phi
    from the hanging vertical: it pushes while the pendulum is on one side and falls
    to zero as it passes the vertical, where the links let go."""
    model = _pendulum()
    p = P(m1=0.7, m2=1.1, l1=0.6, l2=0.4)
    a0 = jnp.pi - 0.35  # hanging, swung to one side
    x0 = jnp.asarray([a0, a0 + 0.3, 0.0, -2.5])  # bent, the tip link closing onto the stop
    _, info = jw.approach(model, 0, x0, p, TIGHT)
    log = _log(info, model.domain_names)
    assert [m for m, _, _ in log] == ["free", "stopped", "free"], log
    # the impact: free's exit -> stopped's entry (one coordinate: a1 = a0)
    x1, x2 = np.asarray(info.x_exit[0]), np.asarray(info.x_entry[1])
    before = _angular_momentum(x1[:2], x1[2:], p)
    after = _angular_momentum(jnp.stack([x2[0], x2[0]]), jnp.stack([x2[2], x2[2]]), p)
    assert abs(float(after - before)) < 1e-12 * abs(float(before))
    # on the stop: its torque pushes until the visit ends, at the vertical
    (_, ts, xs, outs), = [s for s in jw.trajectory(model, info, p, TIGHT, n=40) if s[0] == 1]
    torque = np.asarray(outs["force"][:, 1])
    assert np.all(torque[:-1] > 0) and abs(torque[-1]) < 1e-8
    phi = np.asarray(xs[:, 0]) - np.pi
    c, L = p.l1 / 2, p.l1 + p.l2
    K = (p.m1 * c + p.m1 * p.l1 + p.m2 * L) / (p.m1 * c**2 + p.m1 * p.l1**2 + p.m2 * L**2)
    np.testing.assert_allclose(torque, float(p.l2 * p.m2 * p.g) * np.sin(phi) * (1 - float(K * L)), atol=1e-9)
    assert abs(float(phi[-1])) < 1e-9  # let go at the vertical
    assert float(info.durations[2]) > 0.0  # and swings on, bending


# ---------------------------------------------------------------- a foot pushed back onto its heel


def _foot():
    """A rigid foot, heel to toe ``l1``, its mass ``m1`` at ``(l2, l2)`` from the heel
    (forward, up), its angle ``phi`` counter-clockwise (toe up)."""
    def points(a, root, p):
        c, s_ = jnp.cos(a[0]), jnp.sin(a[0])
        toe_from_heel = p.l1 * jnp.stack([c, s_])
        mass_from_heel = jnp.stack([c * p.l2 - s_ * p.l2, s_ * p.l2 + c * p.l2])
        heel = jnp.where(root, jnp.zeros(2), -toe_from_heel)
        return {"heel": heel, "toe": heel + toe_from_heel, "masses": (heel + mass_from_heel)[None]}

    U = Unilateral(points=(("heel", "foot"), ("toe", "foot")), stops=(), swap=(0,),
                   swapped={"heel": "heel", "toe": "toe"})

    def forces(chain, dyn, qdd, lam, u, p):
        F, Mo = reaction(chain, dyn, qdd, lam, p, jnp.ones(1, bool))
        toe = lam[0]
        return jnp.stack([F[1], jnp.where(dyn.row["held"][0], toe, F[1])])  # flat: the toe's row

    modes = [("flat", Chart(("phi",), (0,), True), ("heel", "toe"), (True,)),  # the toe's height a row
             ("heel", Chart(("phi",), (0,), True), ("heel",), (False,))]
    edges = {"flat": {"toe": Edge((("heel", False, None),))}, "heel": {"toe": Edge((("flat", False, None),))}}
    return _table(points, lambda p: jnp.stack([p.m1]), U, modes, edges, forces, rows=(("toe", 1),),
                  pushes=(Push(jnp.asarray(True), 0, (-1.0, 0.0)),))


def test_a_foot_pushed_back_pivots_on_its_heel_when_its_centre_of_pressure_reaches_it_and_not_before():
    """A push ``b t`` backwards at the foot's mass, height ``H`` above the sole, ``x_c``
    ahead of the heel: flat, nothing moves, and the toe's force is ``(m g x_c - H b
    t) / l`` (the moments about the heel), so the centre of pressure reaches the heel
    at ``t = m g x_c / (H b)``, where the toe lets go and the foot pivots on its heel
    (the heel stays, the toe rises)."""
    model = _foot()
    p = P(m1=0.8, l1=0.2, l2=0.05, push=5.0)
    _, info = jw.approach(model, 0, jnp.zeros(2), p, TIGHT)
    log = _log(info, model.domain_names)
    assert [m for m, _, _ in log][:2] == ["flat", "heel"], log
    expected = float(p.m1 * p.g * p.l2 / (p.l2 * p.push))
    assert abs(log[0][2] - expected) < 1e-9 * expected
    flat, heel = jw.trajectory(model, info, p, TIGHT, n=30)[:2]
    toe = np.asarray(flat[3]["force"][:, 1])
    np.testing.assert_allclose(toe, (float(p.m1 * p.g * p.l2) - float(p.l2 * p.push) * np.asarray(flat[1]))
                               / float(p.l1), atol=1e-9)
    assert np.all(toe[:-1] > 0)
    assert np.all(np.diff(np.asarray(heel[3]["gap"][:, 1])) > 0)  # the toe rises


# ---------------------------------------------------------------- the compass


def test_the_compass_under_unilateral_contacts_walks_the_papers_gait():
    """Point feet as unilateral contacts change nothing where the stance foot pushes,
    within the friction cone, and the old foot leaves the ground at heel strike: the
    compass's fixed point and Jacobian are the paper's (to 1e-12; here bitwise)."""
    from jaxwalk.analysis import find_gait
    from jaxwalk.models import compass

    p, z0 = compass.Params(), jnp.asarray([0.32, 1.5, 1.8])
    paper = find_gait(compass.MODEL, z0, p, TIGHT, tol=1e-12)
    uni = find_gait(compass.build("unilateral"), z0, p, TIGHT, tol=1e-12)
    assert jw.STATUSES[int(uni.status)] == "ok"
    np.testing.assert_allclose(np.asarray(uni.z), np.asarray(paper.z), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(uni.jacobian), np.asarray(paper.jacobian), rtol=0, atol=1e-12)


def test_a_compass_stance_foot_that_would_need_more_friction_slips():
    from jaxwalk.models import compass

    p = compass.Params(mu=0.05)
    _, info = jw.step(compass.build("unilateral"), jnp.asarray([0.32, 1.5, 1.8]), p, TIGHT)
    assert jw.STATUSES[int(info.status)] == "slip"
