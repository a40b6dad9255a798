"""The biped's mode table (one vector field, one set of conditions, one reset,
indexed by the domain: the model's declarations, compiled) is the same hybrid
system as its five domains written one by one (tests/reference_biped.py, the laws
as the paper writes them): pointwise (with the same outputs), and through a whole
step."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import counting_compiles, flow_of

import jaxwalk as jw
import reference_biped as rb
from jaxwalk.models import knees_feet as kf

# states inside each domain (q then qd, the domain's own coordinates), near the
# paper's gait; perturbed at random below
STATES = {
    "kl": [0.07, -0.3, -0.25, -1.86, 0.9, -0.03, -7.4, -7.3],
    "hl": [-1.5, 0.1, -0.3, -1.9, 0.5, 0.8, -1.0, -3.0],
    "hs": [-1.4, 0.15, -0.25, -1.8, 0.6, 0.7, 1.0, -2.0],
    "ts": [-1.4, 0.2, 0.2, -0.25, -1.6, 0.3, 0.6, 0.6, 1.0, 2.0],
    "tl": [0.2, -0.2, -0.15, -1.6, 0.6, 0.5, 0.9, 2.0],
}
# Both sides evaluate the same formulas in a different order (one padded 5x5
# Cholesky solve for M against LAPACK's LU of the domain's own matrix, multipliers
# through M^-1 A^T); the differences are rounding: ~1e-15 relative, amplified by
# cond(M) ~ 1e3 (a 2.5 g foot against a 0.5 kg hip). 1e-11 relative bounds it.
REL = 1e-11


def _close(new, old):
    new, old = np.asarray(new), np.asarray(old)
    return np.max(np.abs(new - old)) <= REL * max(1.0, np.max(np.abs(old)))


def _domain_side(dom):
    """Domain ``dom``'s own entry memory, vector field, guard, failures, reset and
    outputs at one state, as one compiled program (op by op, they compiled each primitive)."""

    def at(t, x, x_in, p):
        entry = dom.entry(0.0, x_in, p)
        failures = {n: f(t, x, entry, p) for n, f in dom.failures}
        return (entry.memory, dom.vector_field(t, x, entry, p), dom.guard(t, x, entry, p), failures, dom.reset(x, p),
                dom.outputs(t, x, entry, p))

    return jax.jit(at)


@pytest.mark.parametrize("ground_checks", [False, True])
def test_mode_table_equals_the_domains_pointwise(ground_checks):
    model = kf.build(ground_checks=ground_checks)
    # both lambda laws at once: the ramp in time and the phase (hip position) law
    # (and a stance-ankle rest angle of its own)
    modes, p = model.modes, kf.Params(gamma=0.07, b_hl=300.0, b_hs=50.0, b_ts=-200.0, b_tl=90.0, dtheta0_stance=-0.2)
    key = jax.random.PRNGKey(0)
    reference = rb.build(ground_checks=ground_checks)
    for d, name in enumerate(kf.ORDER):
        dom = reference.domains[d]
        own_side = _domain_side(dom)
        for _ in range(3):
            key, k = jax.random.split(key)
            x = jnp.asarray(STATES[name]) + 0.05 * jax.random.normal(k, (len(STATES[name]),))
            x_in = x + 0.02 * jax.random.normal(jax.random.split(k)[0], x.shape)  # entered here
            t = 0.013  # lambda-zeroing's reference has moved on from lambda_0
            lam0, own_vf, own_guard, own, own_reset, own_outputs = own_side(t, x, x_in, p)
            xp = modes.pad(x, d)
            memory = modes.enter(d, 0.0, modes.pad(x_in, d), p)[0]
            assert _close(memory[1], 0.0 if lam0 is None else lam0), name
            vf = modes.vector_field(d, t, xp, memory, p)
            assert _close(modes.unpad(vf, d), own_vf), name
            assert np.all(np.asarray(vf)[[i for i in range(10) if i % 5 >= modes.dims[d]]] == 0.0)
            g, f = modes.conditions(d, t, xp, memory, p)
            assert _close(g[0], own_guard), name
            for fname, v in zip(modes.failures, f):
                assert _close(v, own[fname]) if fname in own else float(v) == 1.0, (name, fname)
            assert set(own) <= set(modes.failures)
            nxt, after, code = modes.transition(d, 0, t, xp, p)
            assert int(nxt) == (d + 1) % 5 and int(code) == 0
            assert _close(modes.unpad(after, (d + 1) % 5), own_reset), name
            outputs = modes.own_outputs(d, modes.outputs(d, t, xp, memory, p), p)
            assert set(outputs) == set(own_outputs), (name, set(outputs) ^ set(own_outputs))
            for k, v in own_outputs.items():
                assert np.shape(outputs[k]) == np.shape(v) and (np.size(v) == 0 or _close(outputs[k], v)), (name, k)


def test_calling_the_table_for_another_domain_or_time_does_not_compile_it_again():
    """From Python, with the domain an ``int`` and the time a ``float``: each of the
    table's compiled functions compiles at most once for all five domains and every
    time (through ``eqx.filter_jit`` a Python scalar is static: five domains times
    four times of entry compiled ``enter`` twenty times)."""
    # a table no other test has compiled (the time limit is static; these functions
    # do not read it), so that each function compiles here exactly once
    modes, p = dataclasses.replace(kf.MODEL.modes, max_duration=2.5), kf.Params()
    with counting_compiles() as compiled:
        for d, name in enumerate(kf.ORDER):
            xp = modes.pad(jnp.asarray(STATES[name]), d)
            for t in (0.0, 0.25, 1.0, 5.0):
                memory = modes.enter(d, t, xp, p)[0]
                jax.block_until_ready((modes.vector_field(d, t + 0.01, xp, memory, p),
                                       modes.conditions(d, t + 0.01, xp, memory, p),
                                       modes.transition(d, 0, t, xp, p)))
    table = {k: n for k, n in compiled.items() if any(w in k for w in ("enter", "closed_loop", "conditions", "reset"))}
    assert table and max(table.values()) == 1, table


def test_biped_step_on_the_mode_table_equals_the_unrolled_domains():
    """A whole step (rtol 1e-8, the basin's) on the table, against the domains one by
    one (a table of them, each its own program): the same solver steps in every
    domain, and the same answer to 1e-10 (rounding, carried through ~1,400 adaptive
    steps)."""
    solver = jw.Solver(rtol=1e-8, atol=1e-10)
    z = jnp.asarray([kf.GUESS[c] for c in kf.SECTION])
    p = kf.Params()
    unrolled = rb.MODEL
    z_new, info_new = jax.jit(lambda z: jw.step(kf.MODEL, z, p, solver))(z)
    z_old, info_old = jax.jit(lambda z: jw.step(unrolled, z, p, solver))(z)
    assert int(info_new.status) == int(info_old.status) == 0
    assert np.array_equal(np.asarray(info_new.num_steps), np.asarray(info_old.num_steps))
    assert float(jnp.max(jnp.abs(z_new - z_old))) < 1e-10
    assert float(jnp.max(jnp.abs(info_new.durations - info_old.durations))) < 1e-10
    for j in range(5):
        a, b = kf.MODEL.table.unpad(info_new.x_exit[j], j), rb.MODEL.table.unpad(info_old.x_exit[j], j)
        assert float(jnp.max(jnp.abs(a - b))) < 1e-9


def test_a_failure_crossing_in_the_first_solver_step_is_caught_on_the_table():
    """ts entered with the swing knee straight and bending backwards: the
    hyperextension margin starts at 0 and falls, so the domain must end as
    ``hyperextension`` at the end of its first solver step (a failure is a boolean
    event), on the table as in the domain's own flow. (With the guard
    inside the failures' minimum, its arming -- at or below 0 at entry -- hid this
    crossing and the lane ran on: 126 of 1,000 basin states became solver_failed.)"""
    solver = jw.Solver(rtol=1e-8, atol=1e-10)
    p = kf.Params()
    # the ts entry state of basin_paper state 82 (its knee exactly straight after
    # heel strike), with the knee's rate turned backwards
    x = jnp.asarray([-1.8348124070064806, -0.25953890513452643, 0.2316693137996909, 0.2316693137996909,
                     -1.5403746915478875, 10.10529223975063, 0.7130089969160147, 1.2086905522957754,
                     1.2086905522957754 - 0.5, 0.8421453761002865])
    d = kf.ORDER.index("ts")
    own = jax.jit(lambda x: flow_of(rb.DOMAINS["ts"], 0.0, x, p, solver))(x)
    table = jax.jit(lambda x: jw.flow(kf.MODEL.modes, d, 0.0, kf.MODEL.modes.pad(x, d), p, solver))(x)
    hyper = jw.STATUSES.index("hyperextension")
    assert int(own.status) == int(table.status) == hyper
    # its first accepted solver step ends at 5.0 ms; ts lasts ~0.1 s on the gait
    assert 0.0 < float(table.t) < 0.01 and abs(float(table.t) - float(own.t)) < 1e-9
