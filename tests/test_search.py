"""Batched Newton and ``jaxwalk search`` on the compass gait."""

import json

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import finish, processes

import jaxwalk as jw
from jaxwalk import models
from jaxwalk.analysis import continue_gait, find_gait, find_gaits, gait_status
from jaxwalk.analysis.batched import OUTCOMES, stack
from jaxwalk.cli import main
from jaxwalk.params import replace

COMPASS = models.get("compass")
GUESS = np.array([COMPASS.GUESS[c] for c in COMPASS.MODEL.section.coordinates])
SLOPE_3_TO_5_DEG = [0.0523598775598, 0.0872664626]


def _lanes():
    """Guesses and slopes: converging, falling at the guess, falling at the first
    iterate, converging at a steeper slope."""
    p0 = COMPASS.Params()
    z0 = np.array([GUESS, GUESS, [0.32, 1.678, 2.503], [0.32, 1.5, 3.3], GUESS])
    ps = [p0, replace(p0, slope=jnp.asarray(0.3)), p0, p0, replace(p0, slope=jnp.asarray(0.07))]
    return z0, ps


def test_batched_newton_equals_find_gait_lane_by_lane():
    """Converged lanes equal the unbatched Newton to 1e-10 in the same number of
    iterations; a guess that falls is named; an iterate that falls is named (where
    find_gait goes back to its guess); any batch width gives the same bits."""
    z0, ps = _lanes()
    solver = jw.Solver()
    lanes = find_gaits(COMPASS.MODEL, z0, stack(ps), solver, batch=2)
    names = [OUTCOMES[o] for o in lanes.outcome]
    assert names == ["converged", "fall", "fall", "converged", "converged"]
    for i in range(len(z0)):
        g = find_gait(COMPASS.MODEL, jnp.asarray(z0[i]), ps[i], solver)
        if names[i] == "converged":
            assert gait_status(g, 1e-10) == "converged"
            assert np.max(np.abs(lanes.z[i] - np.asarray(g.z))) < 1e-10
            assert lanes.iterations[i] == int(g.iterations)
            assert np.max(np.abs(lanes.jacobian[i] - np.asarray(g.jacobian))) < 1e-8
            assert lanes.residual[i] <= 1e-10
        else:
            assert not np.isfinite(lanes.residual[i])
    assert lanes.iterations[1] == 0 and lanes.iterations[2] == 1  # fell at the guess / the first iterate
    assert gait_status(find_gait(COMPASS.MODEL, jnp.asarray(z0[2]), ps[2], solver), 1e-10) == "not_converged"
    wide = find_gaits(COMPASS.MODEL, z0, stack(ps), solver, batch=8)
    for k in ("z", "jacobian", "outcome", "iterations", "failed_domain"):
        assert np.array_equal(getattr(wide, k), getattr(lanes, k)), k


def test_iteration_limit_is_not_converged_at_the_same_iterate():
    p0 = COMPASS.Params()
    lanes = find_gaits(COMPASS.MODEL, GUESS[None], stack([p0]), jw.Solver(), max_iter=2, batch=2)
    g = find_gait(COMPASS.MODEL, jnp.asarray(GUESS), p0, jw.Solver(), max_iter=2)
    assert OUTCOMES[lanes.outcome[0]] == "not_converged" == gait_status(g, 1e-10)
    assert lanes.iterations[0] == 2 and np.max(np.abs(lanes.z[0] - np.asarray(g.z))) < 1e-12


def _config(tmp_path, grid: str, extra: str = "") -> str:
    path = tmp_path / "search.toml"
    base = (models.__file__.rsplit("/jaxwalk/", 1)[0] + "/configs/compass.toml")
    path.write_text(f'base = "{base}"\n[search]\nchunk = 4\nbatch = 4\n{extra}\n[search.grid]\n{grid}\n')
    return str(path)


def test_compass_search_loses_stability_where_continue_does(tmp_path):
    """A 1-D grid in slope from 3 to 5 degrees: grid continuation carries the stable
    gait along the whole grid (the guess alone finds the long-step gait at steeper
    slopes) and the stable family's last stable point is within one grid cell of
    the flip that ``continue`` finds."""
    cfg = _config(tmp_path, f"slope = [{SLOPE_3_TO_5_DEG[0]}, {SLOPE_3_TO_5_DEG[1]}, 9]")
    assert main(["search", cfg, "--out", str(tmp_path / "s")]) == 0
    s = json.loads((tmp_path / "s" / "summary.json").read_text())
    a = np.load(tmp_path / "s" / "search.npz")
    assert s["counts"] == {"converged": 9} and s["n_gaits"] == 18 and len(s["families"]) == 2
    x = a["points"][:, 0]
    fam0 = a["gait_family"][np.argmin(a["gait_spectral_radius"])]  # the stable family
    m = a["gait_family"] == fam0
    xs, rho = x[a["gait_point"][m]], a["gait_spectral_radius"][m]
    o = np.argsort(xs)
    xs, rho = xs[o], rho[o]
    assert len(xs) == 9 and rho[0] < 1 < rho[-1]
    k = int(np.flatnonzero(rho < 1).max())
    assert np.all(rho[: k + 1] < 1) and np.all(rho[k + 1:] > 1)
    m0 = COMPASS.MODEL
    branch = continue_gait(m0, jnp.asarray(GUESS), COMPASS.Params(), jw.Solver(), "slope", *SLOPE_3_TO_5_DEG, 6)
    (flip,) = [b for b in branch.bifurcations if b["type"] == "flip"]
    lo, hi = flip["between"]
    assert xs[k] <= hi and xs[k + 1] >= lo  # the grid cell and the continuation's interval overlap
    assert (tmp_path / "s" / "search_branches.png").stat().st_size > 1000


def _arrays(path) -> dict:
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


@pytest.fixture(scope="module")
def one_run(tmp_path_factory):
    """``(config, output folder)`` of a search over a 3 x 3 grid in one process."""
    d = tmp_path_factory.mktemp("one")
    cfg = _config(d, "slope = [0.0523598775598, 0.07, 3]\nhip_mass = [8.0, 12.0, 3]")
    assert main(["search", cfg, "--out", str(d / "one")]) == 0
    return cfg, d / "one"


def test_resume_and_parts_give_the_arrays_of_one_run(one_run, tmp_path):
    cfg, one_out = one_run
    one = _arrays(one_out / "search.npz")
    for _ in range(20):  # one chunk per process call, as after an interruption
        assert main(["search", cfg, "--out", str(tmp_path / "resumed"), "--max-chunks", "1"]) == 0
        if (tmp_path / "resumed" / "search.npz").exists():
            break
    for _ in range(20):
        for k in ("0/2", "1/2"):
            assert main(["search", cfg, "--out", str(tmp_path / "parts"), "--part", k]) == 0
        if (tmp_path / "parts" / "search.npz").exists():
            break
    for other in ("resumed", "parts"):
        two = _arrays(tmp_path / other / "search.npz")
        assert one.keys() == two.keys()
        for k in one:
            assert np.array_equal(one[k], two[k]), (other, k)
    s = json.loads((one_out / "summary.json").read_text())
    assert s["n_points"] == 9 and s["counts"]["converged"] == 9
    assert 0 < s["stable_fraction"] <= 1 and s["best"]["spectral_radius"] < 1
    for f in ("search_map.png", "search_quantities.png"):
        assert (one_out / f).stat().st_size > 1000


def test_two_processes_give_the_arrays_of_one_run(one_run, tmp_path):
    """Two processes of one jax.distributed job on localhost: each runs its chunks
    of a pass, both wait until the pass is on disk, and both derive the same next
    pass from it (6 passes here, 18 chunks); process 0 writes search.npz, bitwise
    that of the one-process run."""
    cfg, one_out = one_run
    out = tmp_path / "two"
    assert finish(processes(["search", cfg, "--out", out], 2, tmp_path, tmp_path), timeout=600) == [0, 0], \
        [(tmp_path / f"p{k}.err").read_text()[-2000:] for k in (0, 1)]
    assert "process 1 of 2 is done; process 0 writes the outputs" in (tmp_path / "p1.out").read_text()
    one, two = _arrays(one_out / "search.npz"), _arrays(out / "search.npz")
    assert one.keys() == two.keys()
    assert not [k for k in one if not np.array_equal(one[k], two[k])], [(k, np.max(np.abs(one[k].astype(float) - two[k].astype(float))) if one[k].shape == two[k].shape else (one[k].shape, two[k].shape)) for k in one if not np.array_equal(one[k], two[k])]
    passes = {f.name[:8] for f in (out / "chunks").glob("pass_*.npz")}
    assert len(passes) == json.loads((out / "summary.json").read_text())["passes"] > 1


def test_three_fields_and_a_sample_run(tmp_path):
    cfg = _config(tmp_path, "slope = [0.05, 0.06, 2]\nhip_mass = [9.0, 11.0, 2]\nleg_mass = [4.5, 5.5, 2]")
    assert main(["search", cfg, "--out", str(tmp_path / "three")]) == 0
    assert (tmp_path / "three" / "search_slices.png").stat().st_size > 1000
    path = tmp_path / "sample.toml"
    base = models.__file__.rsplit("/jaxwalk/", 1)[0] + "/configs/compass.toml"
    path.write_text(f'base = "{base}"\n[search]\nbatch = 4\n[search.sample]\nn = 6\nseed = 3\n'
                    '[search.sample.box]\nslope = [0.05, 0.06]\nhip_mass = [9.0, 11.0]\nleg_mass = [4.9, 5.1]\n'
                    'g = [9.8, 9.82]\nmu = [0.8, 0.9]\n')
    assert main(["search", str(path), "--out", str(tmp_path / "sample")]) == 0
    s = json.loads((tmp_path / "sample" / "summary.json").read_text())
    assert s["n_points"] == 6 and s["counts"].get("converged") == 6
    assert "search_points.png" in s["files"]  # a sample of five fields (a grid takes 3): the points in pairs
    assert (tmp_path / "sample" / "search_points.png").stat().st_size > 1000


def test_a_sobol_sample_covers_the_box_more_evenly_than_a_random_one():
    """Scrambled Sobol' points (``method = "sobol"``) lie in the box, are fixed by the
    seed, and have a lower discrepancy than the same number of random points."""
    from scipy.stats import qmc

    from jaxwalk.config import from_dict
    from jaxwalk.studies.search import points, spec

    def sample(method, seed=0):
        cfg = from_dict({"model": "compass", "search": {"sample": {
            "n": 256, "seed": seed, "method": method, "box": {"slope": [0.02, 0.08], "hip_mass": [5.0, 20.0]}}}})
        return points(spec(cfg))

    sob, rnd = sample("sobol"), sample("random")
    lo, hi = np.array([0.02, 5.0]), np.array([0.08, 20.0])
    assert sob.shape == (256, 2) and np.all((sob >= lo) & (sob <= hi))
    np.testing.assert_array_equal(sob, sample("sobol"))
    assert not np.array_equal(sob, sample("sobol", seed=1))
    d_sob, d_rnd = (qmc.discrepancy((x - lo) / (hi - lo)) for x in (sob, rnd))
    assert d_sob < 0.5 * d_rnd, (d_sob, d_rnd)


@pytest.mark.parametrize("table, message", [
    ("", "no [search] table"),
    ("[search]\n", "exactly one of"),
    ("[search.grid]\ncolour = [0, 1, 3]\n", "unknown key"),
    ("[search.grid]\nslope = [0.05, 0.04, 3]\n", "lo < hi"),
    ("[search.grid]\nslope = [0.05, 0.06, 0]\n", "search.grid.slope[2]"),
    ("[search.grid]\nslope = [0.05, 0.06]\n", "[lo, hi, n]"),
    ("[search.grid]\na = [0.5, 0.6, 2]\nb = [0.5, 0.6, 2]\nslope = [0.05, 0.06, 2]\nleg_mass = [5, 6, 2]\n",
     "1 to 3"),
    ("[search.grid]\nleg_mass = [-1.0, 5.0, 3]\n", "outside the range"),
    ("[search.sample]\nn = 100\nmethod = 'sobol'\n[search.sample.box]\nslope = [0.05, 0.06]\n", "(e.g. 128)"),
    ("[search.sample]\nmethod = 'halton'\n[search.sample.box]\nslope = [0.05, 0.06]\n", "must be one of random, sobol"),
    ("[search]\nbatch = 0\n[search.grid]\nslope = [0.05, 0.06, 2]\n", "search.batch"),
    ("[search.guesses]\nconfigs = ['nope.toml']\n[search.grid]\nslope = [0.05, 0.06, 2]\n", "not found"),
    ("[search.guesses]\nconfigs = ['configs/paper.toml']\n[search.grid]\nslope = [0.05, 0.06, 2]\n",
     "knees_feet config"),
])
def test_a_bad_search_table_is_one_line_and_exit_2(tmp_path, capsys, table, message):
    path = tmp_path / "bad.toml"
    base = models.__file__.rsplit("/jaxwalk/", 1)[0] + "/configs/compass.toml"
    path.write_text(f'base = "{base}"\n{table}')
    assert main(["search", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()  # refused before any work


def test_continuation_joins_a_family_whose_states_step_by_more_than_family_tol():
    """Two branches over a 1-D grid of 5 points whose states step by 0.3 a cell
    (family_tol 0.1): branch A at points 0-3, branch B at 1-4. Continuation lanes
    carried each branch from cell to cell; two lanes jumped from A to B (at point 3,
    which has A too, and at point 4, where A has ended). The links join each branch
    and keep the jumps out: two families, where family_tol alone leaves all eight apart."""
    from jaxwalk.studies.search import OUTCOME, continuation_links, families

    A = {k: np.array([0.3 * k, 0.0]) for k in range(4)}
    B = {k: np.array([5.0 + 0.3 * k, 1.0]) for k in range(1, 5)}
    gait_point = np.array(list(A) + list(B))
    states = np.array(list(A.values()) + list(B.values()))
    steps = [(k, k + 1, A[k], A[k + 1]) for k in range(3)] + [(k, k + 1, B[k], B[k + 1]) for k in range(1, 4)]
    steps += [(2, 3, A[2], B[3]), (3, 4, A[3], B[4])]  # Newton from A jumped to B
    lanes = {"point": np.array([q for _, q, _, _ in steps]), "source": np.array([r for r, _, _, _ in steps]),
             "z0": np.array([z0 for _, _, z0, _ in steps]), "z": np.array([z for *_, z in steps]),
             "outcome": np.full(len(steps), OUTCOME["converged"])}
    nbrs = [[1], [0, 2], [1, 3], [2, 4], [3]]
    links = continuation_links(lanes, gait_point, states, 1e-6)
    assert len(links) == 6  # the six steps along the branches, neither jump
    fam = families(gait_point, states, nbrs, 0.1, links)
    assert len(set(fam[:4])) == 1 and len(set(fam[4:])) == 1 and fam[0] != fam[4]
    assert len(set(families(gait_point, states, nbrs, 0.1))) == 8  # without the links: every gait alone
