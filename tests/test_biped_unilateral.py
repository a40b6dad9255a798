"""The biped under ``contacts = "unilateral"``: one step from paper.toml's gait, held
to what the contacts must obey wherever the physics takes it (not to a sequence of
our own): every mode is entered with each active constraint pushing and each gap
open, a transition never raises the energy (a release is continuous, a touchdown a
plastic impact that leaves the new contact at rest), and the command line runs it
and names how the step ends."""

import json
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import step
from jaxwalk.cli import main
from jaxwalk.config import load
from jaxwalk.status import STEP

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.toml"
SETS = ("options.contacts=unilateral", "solver.rtol=1e-8", "solver.atol=1e-10")
# a force (N, N m) or a gap (m, rad) this far below 0 at a mode's entry: the event
# root find stops within event_tol = 1e-13 s of the crossing, where the edge that
# fired reads ~1e-11; the rest must be well inside
TOL = 1e-8


@pytest.fixture(scope="module")
def walked():
    cfg = load(PAPER, SETS)
    info = jax.jit(lambda z: step(cfg.model, z, cfg.params, cfg.solver)[1])(cfg.initial)
    return cfg, info


def test_every_mode_is_entered_with_its_contacts_pushing_and_its_gaps_open(walked):
    cfg, info = walked
    table = cfg.model.table
    visits = [(j, int(m)) for j, m in enumerate(np.asarray(info.modes)) if m >= 0]
    assert len(visits) >= 2, "the step must make at least one transition to test"
    enter = eqx.filter_jit(table.enter)
    for j, d in visits:
        _, (edges, _) = enter(jnp.asarray(d), info.t_entry[j], info.x_entry[j], cfg.params)
        assert float(jnp.min(edges)) >= -TOL, (table.names[d], np.asarray(edges))


def test_no_transition_of_the_step_raises_the_energy(walked):
    cfg, info = walked
    table, p = cfg.model.table, cfg.params
    visits = [(j, int(m)) for j, m in enumerate(np.asarray(info.modes)) if m >= 0]

    @eqx.filter_jit
    def energy(d, t, x, p):
        memory, _ = table.enter(d, t, x, p)
        return table.outputs(d, t, x, memory, p)["energy"]

    for (j, d), (k, d2) in zip(visits, visits[1:]):
        before = float(energy(jnp.asarray(d), info.t_entry[j] + info.durations[j], info.x_exit[j], p))
        after = float(energy(jnp.asarray(d2), info.t_entry[k], info.x_entry[k], p))
        # a release: the same state (rounding of ~13 J); a touchdown: an impact loses energy
        assert after <= before + 1e-9 * abs(before), (table.names[d], table.names[d2], before, after)


def test_simulate_under_unilateral_contacts_names_its_modes_and_how_the_step_ends(tmp_path):
    code = main(["simulate", str(PAPER), *sum((["--set", s] for s in SETS), []), "--set", "simulate.steps=1",
                 "--out", str(tmp_path), "--quiet"])
    assert code == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    first = s["steps"][0]
    assert first["status"] in STEP.names
    names = load(PAPER, SETS).model.table.names
    assert first["sequence"] and all(v["mode"] in names for v in first["sequence"])
    entries = [v["entry"] for v in first["sequence"]]
    assert entries == sorted(entries) and entries[0] == 0.0
    assert np.isclose(sum(v["duration"] for v in first["sequence"]), first["period"])
    if first["status"] != "ok":
        assert first["failure"]["domain"] in names
