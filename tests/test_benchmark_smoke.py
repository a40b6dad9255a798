"""Smoke test of experiments/benchmarks/throughput.py on the compass gait: its SciPy
step map (solve_ivp + terminal events + resets) agrees with jaxwalk's batched one,
failures included, and the ratio line has the advertised format; programs.py and
profile.py measure what they say (programs, XLA settings, the solves' baseline)."""

import importlib.util
import json
import re
from pathlib import Path

import diffrax as dfx
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import jaxwalk as jw
from jaxwalk import config, linalg, simulate
from jaxwalk.status import CODE, OK

from conftest import compass_field_hlo

pytest.importorskip("scipy")

ROOT = Path(__file__).resolve().parents[1]


def _bench(name):
    """experiments/benchmarks/<name>.py as a module."""
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "experiments" / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def tp():
    return _bench("throughput")


def test_scipy_and_batched_jax_step_maps_agree(tp):
    solver = jw.Solver()
    model, p, z = tp.compass_setup(solver, z=tp.COMPASS_Z)
    zs = np.concatenate([np.asarray(tp.perturbed(z, 2, 0.01)), np.asarray(z)[None] + [0.0, -0.8, 0.0]])
    jx = tp.jax_throughput(model, p, solver, zs, repeats=1)
    sp = tp.scipy_throughput(tp.ScipyStep(model, p, solver), zs)

    assert list(jx["_status"]) == [OK, OK, CODE["fall"]]
    ag = tp.agreement(sp, jx)
    assert ag["agree"], ag
    assert ag["status_equal"] == 3 and ag["max_abs_diff"] < tp.AGREE_TOL
    # the first state is the fixed point: both step maps return it
    assert np.max(np.abs(jx["_z1"][0] - np.asarray(z))) < 1e-8
    assert np.max(np.abs(sp["_z1"][0] - np.asarray(z))) < 1e-8
    assert sp["rhs_calls"] > 0 and sp["nfev_mean"] > 0

    ratio = jx["steps_per_s"] / sp["steps_per_s"]
    line = tp.ratio_line(ratio)
    assert re.fullmatch(r"ratio_vs_scipy: \d+\.\d", line), line
    assert float(line.split(": ")[1]) == pytest.approx(ratio, abs=0.05)


def test_throughputs_batch_option_runs_one_configs_batched_step_map_alone(tp, tmp_path):
    out = tp.main(["--batch", str(ROOT / "configs" / "simplest.toml"), "--batch-ns", "1", "3",
                   "--json", str(tmp_path / "b.json")])
    rows = out["batch"]
    assert rows["config"].endswith("simplest.toml") and set(rows) == {"config", "1", "3"}
    assert rows["3"]["n"] == 3 and rows["3"]["statuses"] == {"ok": 3} and rows["3"]["steps_per_s"] > 0
    assert json.loads((tmp_path / "b.json").read_text())["batch"]["3"]["n"] == 3


def test_throughputs_solvers_option_compares_methods_on_one_configs_gait(tp):
    out = tp.main(["--solvers", str(ROOT / "configs" / "simplest.toml"), "--solver-runs", "tsit5:1e-6", "dopri8:1e-6"])
    runs = out["solvers"]["runs"]
    assert [(r["method"], r["rtol"]) for r in runs] == [("tsit5", 1e-6), ("dopri8", 1e-6)]
    # against dopri8 at 1e-13, a 1e-6 solve is off by more than rounding and less than its tolerance allows
    assert all(1e-14 < r["error"] < 1e-4 for r in runs), runs
    with pytest.raises(SystemExit):
        tp.main(["--solvers", "x.toml", "--solver-runs", "euler:1e-3"])


def test_throughputs_methods_write_one_object_per_run_with_its_evaluations(tp, tmp_path):
    out = tp.main(["--solvers", str(ROOT / "configs" / "simplest.toml"), "--methods", "tsit5:1e-6", "adams:1e-6",
                   "--json", str(tmp_path / "s.json")])
    runs = json.loads((tmp_path / "s.json").read_text())["solvers"]["runs"]
    assert runs == out["solvers"]["runs"]
    for r, per in zip(runs, (6, 2)):
        assert {"method", "rtol", "error", "ms_per_step", "steps", "evaluations"} <= set(r)
        assert r["error"] < 1e-4 and r["ms_per_step"] > 0
        # one evaluation at each visit's start, then the method's cost per step
        assert r["evaluations"] > per * r["steps"] and (r["evaluations"] - per * r["steps"]) <= 20, r


def test_the_programs_benchmark_measures_a_step_and_a_design_program(tmp_path):
    mod = _bench("programs")
    cfg = tmp_path / "design.toml"
    cfg.write_text('model = "simplest"\n[optimize]\ntune = { slope = [0.005, 0.012] }\n'
                   'objective = [{ quantity = "spectral_radius" }]\nspectral_derivative = "central"\n')
    rows = mod.main(["--models", "simplest", "--programs", "step", "--no-compile", "--design", str(cfg)])
    assert [r["program"] for r in rows] == ["step", "design (central)"]
    # the design program holds the step map more than once (Newton, the IFT, the
    # quantities' Jacobian), and is counted whole
    assert rows[1]["stablehlo_lines"] > 2 * rows[0]["stablehlo_lines"] > 0


def test_the_emitters_benchmark_runs_each_xla_setting_in_a_process_of_its_own():
    mod = _bench("programs")
    rows = mod.main(["--emitters", "--models", "simplest", "--programs", "step", "--no-compile"])
    assert set(rows) == {"fusion", "elemental"}
    # the emitter acts after lowering: the same program, line for line
    (a,), (b,) = rows["fusion"], rows["elemental"]
    assert a["stablehlo_lines"] == b["stablehlo_lines"] > 0
    # each process ran with its own setting: importing jaxwalk keeps a user's
    assert a["xla_flags"] == mod.EMITTERS["fusion"] and b["xla_flags"] == mod.EMITTERS["elemental"]


def test_the_profile_benchmarks_baseline_is_lapack_and_the_shipped_solves_come_back():
    """Inside ``lapack_solves`` the compass vector field is traced anew with LAPACK's
    solves (the closed loop's jitted trace is not reused), outside with the shipped
    ones again."""
    mod = _bench("profile")
    shipped = linalg.spd_solve, linalg.solve
    assert "lapack" not in compass_field_hlo()
    with mod.lapack_solves():
        assert "lapack" in compass_field_hlo()
    assert (linalg.spd_solve, linalg.solve) == shipped
    assert "lapack" not in compass_field_hlo()
    mb = mod.solve_microbench(n=4, k=10)
    assert min(mb["lapack_us"], mb["unrolled_us"], mb["cholesky_us"], mb["none_us"]) > 0


def test_the_stiffness_benchmark_takes_stability_from_the_tableau_and_steps_from_the_solver():
    mod = _bench("stiffness")
    # the classical Runge-Kutta method: R(z) is e^z's Taylor polynomial to z^4, and
    # its real stability boundary is 2.785 (Hairer & Wanner II, IV.2)
    rk4 = dfx.ButcherTableau(c=np.array([0.5, 0.5, 1.0]), b_sol=np.array([1, 2, 2, 1]) / 6,
                             b_error=np.zeros(4), a_lower=(np.array([0.5]), np.array([0.0, 0.5]),
                                                           np.array([0.0, 0.0, 1.0])))
    R = mod.stability_function(rk4)
    z = -0.7 + 0.4j
    assert abs(R(z) - (1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)) < 1e-14
    assert mod.stable_step(R, [-1.0 + 0j]) == pytest.approx(2.785, rel=2e-3)
    assert mod.stable_step(R, [-100.0 + 0j, -1.0 + 0j]) == pytest.approx(0.02785, rel=2e-3)  # the fastest
    assert mod.stable_step(R, [1.0 + 0j]) == np.inf  # a growing mode limits no step
    # tsit5's own: e^z to fifth order
    assert abs(mod.stability_function(dfx.Tsit5.tableau)(-0.1) - np.exp(-0.1)) < 1e-8
    # the compass's flow (|eigenvalue| ~ 4 /s) is not stiff: its steps are accuracy's
    (row,) = mod.measure(config.load(ROOT / "configs" / "compass.toml"), samples=2)
    assert row["domain"] == "ss" and 0 < row["accepted_steps_here"] <= row["solver_steps_in_step_map"]
    assert row["stable_over_step_min"] > 10


def test_the_contacts_benchmark_measures_both_contact_models_on_one_gait(tmp_path):
    out = _bench("contacts").main(["--config", str(ROOT / "configs" / "compass.toml"), "--runs", "1",
                                   "--json", str(tmp_path / "c.json")])
    paper, uni = out["rows"]["paper"], out["rows"]["unilateral"]
    assert paper["model"] == "compass" and uni["model"] == "compass_unilateral"
    # point feet: the same gait either way (tests/test_unilateral.py pins it bitwise), one visit each
    assert paper["status"] == uni["status"] == "ok" and paper["solver_steps"] == uni["solver_steps"] > 0
    assert all(r["stablehlo_lines"] > 100 and r["ms_per_step"] > 0 for r in (paper, uni))
    assert out["ratio"]["stablehlo_lines"] == round(uni["stablehlo_lines"] / paper["stablehlo_lines"], 2)
    assert json.loads((tmp_path / "c.json").read_text())["ratio"] == out["ratio"]


def test_the_alternating_benchmark_times_each_run_in_turns_and_restores_the_step_control():
    mod = _bench("alternate")
    saved = dict(simulate.STEP_CONTROL)
    cfg = config.load(ROOT / "configs" / "compass.toml")
    runs = [mod.parse_run(r) for r in ("tsit5:1e-7", "adams:1e-7:1.0", "adams:1e-7")]
    assert runs[1] == ("adams", 1e-7, 1.0) and runs[2] == ("adams", 1e-7, None)
    rows = mod.alternate(cfg, runs, n=2, repeats=2, log=lambda *a: None)
    assert [r["run"] for r in rows] == ["tsit5:1e-07", "adams:1e-07:1.0", "adams:1e-07"]
    assert all(len(r["ms_per_lane_step"]) == 2 and r["median_ms_per_lane_step"] > 0 for r in rows)
    # the loop runs every visit until its slowest lane is done
    assert all(r["loop_iterations"] >= r["steps_mean"] > 0 for r in rows)
    assert rows[0]["ratio_to_first"] == 1.0
    # the gain given in the run is the one the flow was traced with, and only there
    assert rows[1]["steps_mean"] != rows[2]["steps_mean"]
    assert simulate.STEP_CONTROL == saved
    with pytest.raises(Exception, match="METHOD:RTOL"):
        mod.parse_run("rk4:1e-8")


def test_the_chord_counts_count_one_solve_per_step_and_restore_the_solver():
    mod = _bench("chord_counts")
    from jaxwalk import multistep
    jacobian = multistep.BDF._jacobian
    cfg = config.load(ROOT / "configs" / "compass.toml")
    r = mod.counts(cfg, "bdf", 1e-8)
    assert r["status"] == "ok" and r["visits"][0][0] == "ss" and r["steps"] == sum(s for _, s in r["visits"]) > 0
    # every step solves its formula at least once, each solve at least two chord iterations
    # (diffrax's VeryChord estimates its rate from two), and the visit's start has a Jacobian
    assert r["root_finds"] >= r["steps"] and min(r["iterations"]) >= 2 and r["jacobians"] >= 1
    assert r["root_finds"] - r["steps"] <= r["jacobians"] - 1  # a second solve only after a fresh Jacobian
    assert multistep.BDF._jacobian is jacobian and multistep.optx.root_find is optx.root_find
    assert mod.counts(cfg, "tsit5", 1e-8)["root_finds"] == 0
