"""Continuation of a gait in a parameter, with its bifurcations marked."""

import json

from jaxwalk.analysis import bifurcations_between as classify
from jaxwalk.cli import main


def test_classify_reads_fold_flip_and_neimark_sacker_off_the_eigenvalues():
    assert classify([0.5, 0.9], [0.5, 1.1]) == ["fold"]
    assert classify([-0.9, 0.2], [-1.2, 0.2]) == ["flip"]
    assert classify([0.6 + 0.7j, 0.6 - 0.7j], [0.7 + 0.8j, 0.7 - 0.8j]) == ["neimark_sacker"]
    assert classify([0.3, 0.2], [0.4, -0.2]) == []


def test_compass_branch_in_slope_loses_stability_by_a_flip(tmp_path):
    """The passive compass gait, continued from 3 to 5 degrees: converged at every
    point, and stability is lost where a real eigenvalue passes through -1
    (period doubling), which the summary marks."""
    args = ["continue", "configs/compass.toml", "--param", "slope", "--from", "0.0523598775598",
            "--to", "0.0872664626", "--points", "6", "--out", str(tmp_path)]
    assert main(args) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["end"] == "reached" and len(s["values"]) == 6
    assert max(s["residuals"]) < 1e-10
    assert [b["type"] for b in s["bifurcations"]] == ["flip"]
    a, b = s["bifurcations"][0]["between"]
    i = s["values"].index(a)
    lo = min(e[0] for e in s["eigenvalues"][i] if abs(e[1]) < 1e-9)
    hi = min(e[0] for e in s["eigenvalues"][i + 1] if abs(e[1]) < 1e-9)
    assert lo > -1 > hi
    assert s["stable"][: i + 1] == [True] * (i + 1) and not any(s["stable"][i + 1 :])
    assert (tmp_path / "bifurcation.png").stat().st_size > 1000


def test_continue_rejects_unknown_parameter_and_range(tmp_path, capsys):
    base = ["continue", "configs/compass.toml", "--out", str(tmp_path)]
    assert main(base + ["--param", "colour", "--from", "0", "--to", "1"]) == 2
    assert "not a parameter" in capsys.readouterr().err
    assert main(base + ["--param", "slope", "--from", "0.05", "--to", "0.9"]) == 2
    assert main(base + ["--param", "slope", "--from", "0.05", "--to", "0.05"]) == 2


def test_continuation_starting_beyond_the_gait_finds_it_and_follows_it_back(tmp_path):
    """From a slope where the guess gives no gait (0.2 rad: the compass falls), the
    parameter is stepped until one is found, then the branch is followed back
    towards the start until it is lost (here: it stops walking)."""
    from jaxwalk.analysis import continue_gait
    from jaxwalk.config import load

    cfg = load("configs/compass.toml")
    b = continue_gait(cfg.model, cfg.initial, cfg.params, cfg.solver, "slope", 0.2, 0.0523598775598,
                      points=5, min_step=0.01)
    assert b.values and b.values[-1] == 0.0523598775598
    assert b.values == sorted(b.values, reverse=True)
    assert b.end.startswith("no gait at slope in [0.2")
    assert max(b.residuals) < 1e-10


def _saddle_node():
    """A scalar map with a saddle-node: P(z) = z + mu - z^2 has fixed points
    z = +-sqrt(mu) for mu > 0 and none below; the stable one has multiplier
    1 - 2 sqrt(mu) -> +1 at the fold mu = 0. ``(model, Params)``."""
    import equinox as eqx
    import jax.numpy as jnp

    from jaxwalk.hybrid import Domain, HybridModel, Section
    from jaxwalk.params import param

    class Mu(eqx.Module):
        mu: float = param(0.04, "fold parameter", lo=-1.0, hi=1.0)

    # the "flow" moves x by P(x) - x in unit time (a constant vector field)
    def vf(t, x, entry, p):
        z = entry.x0[0]
        return jnp.stack([p.mu - z**2, 0.0])

    dom = Domain("map", ("x",), vf, guard=lambda t, x, e, p: 1.0 - (t - e.t0),
                 reset=lambda x, p: x, max_duration=2.0)
    model = HybridModel("saddle_node", (dom,), Section(("x",), lambda z, p: jnp.stack([z[0], 0.0]),
                        lambda x, p: x[:1]), skeleton=None, advance=None)
    return model, Mu


def test_a_branch_lost_next_to_a_multiplier_near_one_is_marked_as_a_fold():
    """Continuing the saddle-node from mu = 0.04 down to -0.01 loses the branch at
    the fold and marks it."""
    import jax.numpy as jnp
    import numpy as np

    from jaxwalk.analysis import continue_gait
    from jaxwalk.simulate import Solver

    model, Mu = _saddle_node()
    b = continue_gait(model, jnp.array([0.2]), Mu(), Solver(), "mu", 0.04, -0.01, points=6, min_step=1e-4)
    assert b.values[0] == 0.04 and min(b.values) > -1e-12 and max(b.residuals) < 1e-10
    far = [(v, s[0]) for v, s in zip(b.values, b.states) if v > 0.005]
    np.testing.assert_allclose([z for _, z in far], np.sqrt([v for v, _ in far]), atol=1e-9)
    folds = [x for x in b.bifurcations if x["type"] == "fold"]
    assert len(folds) == 1  # once: by the multiplier crossing +1, or where the branch is lost
    a, b_ = sorted(folds[0]["between"])
    assert -1e-3 < a <= 1e-12 and -1e-12 <= b_ < 0.011
    # the corrector's stall rule changes no point of the branch, only its cost
    free = continue_gait(model, jnp.array([0.2]), Mu(), Solver(), "mu", 0.04, -0.01, points=6, min_step=1e-4,
                         stall=None)
    assert free.values == b.values and free.end == b.end
    np.testing.assert_array_equal(np.asarray(free.states), np.asarray(b.states))


def test_newton_stops_where_it_stalls_but_not_at_a_singular_root():
    """At the fold (mu = 0, dP/dz - I singular) Newton only halves its error each
    iteration, and the stall rule (residual not halved in 6 iterations) lets it
    converge; beyond the fold (mu = -0.01, no fixed point) Newton wanders, and the
    rule stops it 6 iterations after the last halving instead of at max_iter."""
    import jax.numpy as jnp

    from jaxwalk.analysis import find_gait, gait_status
    from jaxwalk.analysis.fixedpoint import stalled
    from jaxwalk.simulate import Solver

    model, Mu = _saddle_node()
    # at the fold z halves (|F| = z^2 quarters) per iteration: Cauchy's step test
    # (|dz| < 1e-12) holds after 38 iterations from z = 0.2, none of them stalled
    at_fold = find_gait(model, jnp.array([0.2]), Mu(mu=jnp.asarray(0.0)), Solver(), 1e-10, 40, stall=6)
    assert gait_status(at_fold, 1e-10) == "converged" and abs(float(at_fold.z[0])) < 1e-11
    seen = []
    beyond = find_gait(model, jnp.array([0.2]), Mu(mu=jnp.asarray(-0.01)), Solver(), 1e-10, 40,
                       callback=lambda k, r, s: seen.append(r), stall=6)
    last = max(k for k in range(len(seen)) if seen[k] <= 0.5 * min(seen[:k], default=float("inf")))
    assert gait_status(beyond, 1e-10) == "not_converged" and int(beyond.iterations) == last + 6 < 10
    free = find_gait(model, jnp.array([0.2]), Mu(mu=jnp.asarray(-0.01)), Solver(), 1e-10, 40)
    assert int(free.iterations) == 40  # without the rule: every iteration of max_iter
    # the rule itself: a residual that halves resets the count; one that does not, stops
    assert stalled(1e-3, (2.1e-3, 0), 3, 6) == (False, (1e-3, 3))
    assert stalled(1.5e-3, (2e-3, 0), 5, 6) == (False, (2e-3, 0))
    assert stalled(1.5e-3, (2e-3, 0), 6, 6) == (True, (2e-3, 0))
    assert stalled(1.5e-3, (2e-3, 0), 99, None) == (False, (2e-3, 0))
