"""Derivatives of a gait (IFT) and ``jaxwalk optimize`` on the compass gait.

The biped's version of these checks is experiments/design (its nested forward
derivatives take minutes to compile); the code path is the same.
"""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk.analysis import find_gait, fixed_point, quantities
from jaxwalk.cli import main
from jaxwalk.config import from_dict
from jaxwalk.design import evaluate, problem, to_u, valid
from jaxwalk.params import replace
from jaxwalk.studies import design


def run(cfg, out, log=None, verify_steps=50):
    """``jaxwalk optimize``'s numerics on ``cfg`` into ``out``: its summary."""
    return design.run(design.Job(cfg, verify_steps), out).summary

from conftest import TIGHT, gait

ROOT = Path(__file__).parents[1]
NAMES = ("hip_mass", "a", "slope")
QS = ("spectral_radius", "period", "speed", "step_length", "cost_of_transport", "margin_fall")


def _gait_of(theta, z0, p0, M):
    p = replace(p0, **theta)
    z, _ = fixed_point(M, z0, p, TIGHT, tol=1e-13)
    return z, quantities(M, z, p, TIGHT, QS)[0]


def test_ift_gradients_match_central_differences_of_resolved_fixed_points():
    # gamma != 0 so that the cost of transport is not identically zero
    m, p0, g = gait("compass", gamma=0.01)
    M = m.MODEL
    theta = {k: getattr(p0, k) for k in NAMES}
    dz, dq = jax.jit(jax.jacfwd(lambda th: _gait_of(th, g.z, p0, M)))(theta)
    # h = 1e-5: the error of a central difference fell as h^2 from h = 1e-3 to 1e-4
    # (truncation), and at 1e-5 is ~1e-8 relative: solver noise / h is still small.
    h = 1e-5
    for k in NAMES:
        fd = []
        for s in (+1, -1):
            pk = replace(p0, **{k: theta[k] + s * h})
            gk = find_gait(M, g.z, pk, TIGHT, tol=1e-13)  # fully re-solved
            assert float(gk.residual) < 1e-12
            fd.append((gk.z, quantities(M, gk.z, pk, TIGHT, QS)[0]))
        fz = (fd[0][0] - fd[1][0]) / (2 * h)
        assert np.all(np.isfinite(dz[k]))
        assert np.max(np.abs(fz - dz[k])) <= 1e-5 * np.max(np.abs(dz[k])), k
        for q in QS:
            fq = (fd[0][1][q] - fd[1][1][q]) / (2 * h)
            assert np.isfinite(dq[q][k])
            assert abs(fq - dq[q][k]) <= 1e-5 * abs(dq[q][k]), (k, q, float(fq), float(dq[q][k]))


def test_a_fixed_point_at_the_maps_rounding_floor_keeps_its_ift_derivative():
    # at tol = 1e-14 Newton's own rule (|F| < tol / 100 = 1e-16) is out of reach of
    # the map's rounding noise (~1e-15 here): the answer is still a fixed point to
    # tol, and its derivative is the IFT's, not a silent zero: central differences of
    # fully re-solved fixed points (h = 1e-5, as above)
    m, p0, g = gait("compass", gamma=0.01)
    M = m.MODEL
    dz = jax.jit(jax.jacfwd(lambda s: fixed_point(M, g.z, replace(p0, slope=s), TIGHT, tol=1e-14)[0]))(
        p0.slope)
    h = 1e-5
    fz = [find_gait(M, g.z, replace(p0, slope=p0.slope + s * h), TIGHT, tol=1e-13) for s in (1, -1)]
    assert all(float(f.residual) < 1e-12 for f in fz)
    fd = (fz[0].z - fz[1].z) / (2 * h)
    assert np.max(np.abs(fd)) > 0.1
    assert np.max(np.abs(fd - dz)) <= 1e-5 * np.max(np.abs(fd)), (dz, fd)


def _config(**optimize):
    raw = {
        "model": "compass",
        "solver": {"rtol": 1e-10, "atol": 1e-12},
        "fixedpoint": {"tol": 1e-10},
        "optimize": {
            "iterations": 4,
            "learning_rate": 0.05,
            "tune": {"hip_mass": [2.0, 20.0], "slope": [0.02, 0.3]},
            "objective": [{"quantity": "spectral_radius"}],
            **optimize,
        },
    }
    return from_dict(raw)


def test_a_parameter_step_into_failure_is_shrunk_not_crashed(tmp_path):
    # Maximise speed (steeper slope) with the gait kept stable: big steps in slope
    # reach an unstable or failing gait and must be halved or refused.
    cfg = _config(learning_rate=0.6, objective=[{"quantity": "speed", "weight": -1.0}],
                  require={"spectral_radius": [0.0, 1.0]}, iterations=3)
    prob = problem(cfg)
    u_far = jnp.array([0.5, 1.0])  # slope 0.3 rad: no walking gait from this guess
    ev = evaluate(cfg.model, prob, cfg.params, u_far, cfg.initial, cfg.solver, 1e-10)
    assert valid(prob, ev) is not None
    s = run(cfg, tmp_path, log=lambda *a: None, verify_steps=3)
    acc = [h for h in s["history"] if h["accepted"]]
    assert all(h["spectral_radius"] < 1.0 for h in acc)
    assert any(h["halvings"] > 0 for h in s["history"][1:]) or s["status"] == "stuck"
    assert all(np.isfinite(h["objective"]) for h in acc)
    assert s["final"]["verification"]["status"] == "converged"


def test_until_stops_at_the_first_gait_inside_its_bounds(tmp_path):
    # minimising rho from the compass's 0.580: stop once rho <= 0.575, not at 10
    cfg = _config(iterations=10, until={"spectral_radius": [0.0, 0.575]})
    s = run(cfg, tmp_path, log=lambda *a: None, verify_steps=0)
    rhos = [h["spectral_radius"] for h in s["history"] if h["accepted"]]
    assert s["status"] == "reached" and rhos[0] > 0.575
    assert rhos[-1] <= 0.575 and all(r > 0.575 for r in rhos[:-1]) and len(s["history"]) < 11
    assert s["final"]["iteration"] == s["history"][-1]["iteration"]


def test_optimize_cli_improves_the_objective_and_resumes(tmp_path):
    cfg_path = tmp_path / "opt.toml"
    cfg_path.write_text(
        'model = "compass"\n[solver]\nrtol = 1e-10\natol = 1e-12\n[optimize]\niterations = 3\n'
        'learning_rate = 0.05\n[optimize.tune]\nhip_mass = [2.0, 20.0]\na = [0.3, 0.7]\nb = [0.5, 0.5]\n'
        '[[optimize.objective]]\nquantity = "spectral_radius"\n'
    )
    out = tmp_path / "out"
    assert main(["optimize", str(cfg_path), "--out", str(out), "--verify-steps", "3"]) == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("initial", "final"):
        assert {"params", "objective", "spectral_radius", "status"} <= set(s[key])
    assert s["final"]["objective"] < s["initial"]["objective"]
    assert len(s["history"]) == 4 and (out / "history.jsonl").exists()
    assert all(h["params"]["b"] == 0.5 for h in s["history"])  # [v, v]: frozen
    assert (out / "history.png").exists() and (out / "optimized.toml").exists()
    # the written config is a valid config whose fixed point is the final gait
    from jaxwalk.config import load

    again = load(out / "optimized.toml")
    assert abs(float(again.params.hip_mass) - s["final"]["params"]["hip_mass"]) == 0.0
    # the same command again resumes from the checkpoint: nothing left to do
    hist = (out / "history.jsonl").read_text()
    assert main(["optimize", str(cfg_path), "--out", str(out), "--verify-steps", "0"]) == 0
    assert (out / "history.jsonl").read_text() == hist
    assert json.loads((out / "summary.json").read_text())["final"]["params"] == s["final"]["params"]


@pytest.mark.parametrize("bad, field", [
    ({"tune": {"nope": [0, 1]}}, "optimize.tune.nope"),
    ({"tune": {"hip_mass": [20.0, 2.0]}}, "optimize.tune.hip_mass"),
    ({"tune": {"hip_mass": [11.0, 20.0]}}, "optimize.tune.hip_mass"),  # start outside
    ({"objective": [{"quantity": "happiness"}]}, "optimize.objective[0].quantity"),
    ({"objective": [{"quantity": "speed", "kind": "target"}]}, "optimize.objective[0].target"),
    ({"optimizer": "newton_raphson"}, "optimize.optimizer"),
    ({"iterations": -1}, "optimize.iterations"),
    ({"learning_rate": float("nan")}, "optimize.learning_rate"),
    ({"spectral_derivative": "guess"}, "optimize.spectral_derivative"),
    ({"until": {"spectral_radius": 1.0}}, "optimize.until.spectral_radius"),
])
def test_bad_optimize_tables_name_the_field(bad, field):
    from jaxwalk.config import ConfigError

    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        problem(_config(**bad))


def test_every_accepted_optimiser_is_an_optax_first_order_optimiser():
    import inspect

    import optax

    from jaxwalk.problem import OPTIMISERS

    for n in OPTIMISERS:
        assert "learning_rate" in inspect.signature(getattr(optax, n)).parameters, n


def test_every_feasibility_margin_and_its_smooth_minimum_is_an_optimize_term_of_the_biped():
    """The biped's feasibility margins (and their softmins) are gait quantities the
    [optimize] table accepts, as a penalty term and as a hard requirement; a
    margin the model does not have is refused."""
    from jaxwalk.config import ConfigError, read
    from jaxwalk.models import knees_feet as kf

    raw = read(ROOT / "configs" / "paper.toml")
    for k in kf.FEASIBILITY:
        raw["optimize"] = {"tune": {"k": [1.0, 5.0]},
                           "objective": [{"quantity": f"smooth_{k}", "kind": "above", "target": 0.0, "weight": 1.0}],
                           "require": {k: [0.0, 1e9]}}
        prob = problem(from_dict(raw))
        assert [t.quantity for t in prob.terms] == [f"smooth_{k}"]
    raw["optimize"]["objective"][0]["quantity"] = "smooth_speed"
    with pytest.raises(ConfigError, match="optimize.objective"):
        problem(from_dict(raw))
