"""What a new user hits in the first hour: no gait is an answer, bad places and
interruptions are one line, caps apply, nothing is silently misread, feedback is
fast, figures carry units."""

import json
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from jaxwalk import plots
from jaxwalk.studies.basin import Slice, Spec, Survival, warnings_of
from jaxwalk.cli import main
from jaxwalk.config import ConfigError, load

ROOT = Path(__file__).resolve().parents[1]
COMPASS = str(ROOT / "configs" / "compass.toml")


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


# 1. fixedpoint when there is no gait ----------------------------------------------------------

def test_fixedpoint_without_a_gait_exits_0_names_why_and_invents_no_eigenvalues(tmp_path, capsys):
    out = tmp_path / "fp"
    out.mkdir()
    (out / "eigenvalues.png").write_bytes(b"stale, from an earlier run")
    assert main(["fixedpoint", COMPASS, "--set", "params.slope=0", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] not in ("converged", "ok") and s["eigenvalues"] is None and s["spectral_radius"] is None
    assert s["state"] is None and s["stable"] is False and "continue" in s["hint"]
    assert s["failure"] is None or {"domain", "time", "state"} <= set(s["failure"])
    assert not any((out / f).exists() for f in ("eigenvalues.png", "angles.png", "stick.png"))
    assert "no gait" in capsys.readouterr().out


def test_continue_where_no_gait_exists_draws_no_empty_plot(tmp_path):
    out = tmp_path / "up"
    assert main(["continue", COMPASS, "--param", "slope", "--from", "-0.05", "--to", "-0.04", "--points", "3",
                 "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["values"] == [] and "no gait" in s["end"] and "fixedpoint" in s["hint"]
    assert not (out / "bifurcation.png").exists()


# 2. output folders and interruptions ------------------------------------------------------------

@pytest.mark.parametrize("where", ["file", "below_file", "proc"])
def test_a_bad_out_is_one_line_and_exit_2(tmp_path, capsys, where):
    (tmp_path / "f").write_text("")
    out = {"file": tmp_path / "f", "below_file": tmp_path / "f" / "x", "proc": Path("/proc/jaxwalk-test")}[where]
    assert main(["simulate", COMPASS, "--out", str(out)]) == 2
    assert _one_line(capsys).startswith("jaxwalk: error: --out")


def test_ctrl_c_is_one_line_exit_130_with_the_resume_hint(tmp_path, capsys, monkeypatch):
    import jaxwalk.studies.basin

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(jaxwalk.studies.basin, "run", interrupted)
    assert main(["basin", str(ROOT / "configs" / "basin_compass.toml"), "--out", str(tmp_path)]) == 130
    assert "rerun the same command to resume" in _one_line(capsys)


def test_sigterm_is_one_line_and_exit_143(tmp_path):
    script = ("import os, signal, sys\n"
              "import jaxwalk.studies.walk as walk_study\n"
              "from jaxwalk.cli import main\n"
              "def walk(*a, **k):\n"
              "    os.kill(os.getpid(), signal.SIGTERM)\n"
              "    import time; time.sleep(5)\n"
              "walk_study.run = walk\n"
              f"sys.exit(main(['simulate', {COMPASS!r}, '--out', {str(tmp_path)!r}]))\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 143 and r.stderr.strip() == "jaxwalk: interrupted", r.stderr


# 3. caps -------------------------------------------------------------------------------------------

def test_steps_beyond_the_config_cap_is_refused(tmp_path, capsys):
    assert main(["simulate", COMPASS, "--steps", "100000000", "--out", str(tmp_path)]) == 2
    assert "--steps: must be in [1, 100000]" in _one_line(capsys)


# 4. silent misconfigurations --------------------------------------------------------------------------

def test_set_base_is_applied_not_ignored(tmp_path):
    with pytest.raises(ConfigError, match="base: 'nope.toml'"):
        load(ROOT / "configs" / "basin_compass.toml", ("base=nope.toml",))
    other = tmp_path / "flat.toml"
    other.write_text(f'base = "{ROOT / "configs" / "compass.toml"}"\n[params]\nslope = 0.01\n')
    cfg = load(ROOT / "configs" / "basin_compass.toml", (f"base={other}",))
    assert cfg.raw["params"]["slope"] == 0.01 and "basin" in cfg.raw


@pytest.mark.parametrize("assignment, message", [
    ("initial.th_st=100", "initial.th_st: an angle must lie in (-pi, pi]"),
    ("initial.thd_st=1e6", "initial.thd_st: an angular rate must lie within"),
    ("params.hip_mass=1e308", "params.hip_mass: must be <= 10000.0"),
    ("params.leg_mass=1e-300", "params.leg_mass: must be >= 0.0001"),
    ("params.a=1e-9", "params.a: must be >= 0.001"),
])
def test_physically_meaningless_values_are_refused(assignment, message):
    with pytest.raises(ConfigError) as e:
        load(COMPASS, (assignment,))
    assert message in str(e.value)


def _spec(steps, tol, half=0.1, radii=(0.01,)):
    return Spec(steps, tol, False, "gait", 64, 8, (Slice((0, 1), (5, 5), (half, half)),),
                Survival(radii, 10, "ball", (1.0, 1.0, 1.0), 0))


def test_basin_warns_when_steps_cannot_reach_tol_at_the_gaits_rate():
    (w,) = warnings_of(_spec(20, 1e-6), 0.58, np.zeros(3))  # 0.58^20 * 0.1 ~ 2e-6 > 1e-6
    assert "not_converged" in w and "steps >= 22" in w
    assert warnings_of(_spec(22, 1e-6), 0.58, np.zeros(3)) == []  # 0.58^22 * 0.1 ~ 6e-7
    assert "not stable" in warnings_of(_spec(40, 1e-6), 1.2, np.zeros(3))[0]
    names = ("th_st", "thd_st", "thd_sw")
    (wide,) = warnings_of(_spec(200, 1e-6, half=3.0), 0.58, np.zeros(3), names, ("th_st",))
    assert "half_widths: 3 rad on th_st" in wide


def test_basin_reports_no_gait_as_a_status_not_an_error(tmp_path):
    cfg = tmp_path / "b.toml"
    cfg.write_text((ROOT / "configs" / "basin_compass.toml").read_text().replace(
        'base = "compass.toml"', f'base = "{ROOT / "configs" / "compass.toml"}"\n[params]\nslope = 0.0'))
    assert main(["basin", str(cfg), "--out", str(tmp_path / "o")]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["status"] != "converged" and "fixed_point" not in s and "Newton" in s["reason"]


def test_a_fully_resumed_basin_or_search_only_loads(tmp_path, monkeypatch):
    """A rerun of a finished basin solves no Newton and runs no chunk; a rerun of a
    finished search runs no lane and evaluates no quantity (so compiles nothing)."""
    import jaxwalk.analysis.batched
    import jaxwalk.analysis.fixedpoint
    import jaxwalk.studies.search

    base = ROOT / "configs" / "compass.toml"
    (tmp_path / "b.toml").write_text(f'base = "{base}"\n[basin]\nsteps = 5\nchunk = 8\nbatch = 8\n'
                                     "[basin.survival]\nradii = [0.01]\nsamples = 8\n")
    (tmp_path / "s.toml").write_text(f'base = "{base}"\n[search]\nchunk = 4\nbatch = 4\n'
                                     "[search.grid]\nslope = [0.05, 0.06, 2]\n")
    for cmd, cfg in (("basin", "b.toml"), ("search", "s.toml")):
        assert main([cmd, str(tmp_path / cfg), "--out", str(tmp_path / cmd), "--quiet"]) == 0
    first = {c: json.loads((tmp_path / c / "summary.json").read_text()) for c in ("basin", "search")}

    def no(*a, **k):
        raise AssertionError("a resumed run with every chunk done did work")

    for mod, name in ((jaxwalk.analysis.fixedpoint, "find_gait"), (jaxwalk.analysis.batched, "find_gaits"),
                      (jaxwalk.studies.search, "_evaluate_quantities")):
        monkeypatch.setattr(mod, name, no)
    for cmd, cfg in (("basin", "b.toml"), ("search", "s.toml")):
        assert main([cmd, str(tmp_path / cfg), "--out", str(tmp_path / cmd), "--quiet"]) == 0
        again = json.loads((tmp_path / cmd / "summary.json").read_text())
        keep = ("outcomes", "fraction_converged") if cmd == "basin" else ("counts", "best", "families")
        assert all(again[k] == first[cmd][k] for k in keep)


# 5. fast feedback: no JAX before the input is checked --------------------------------------------

@pytest.mark.parametrize("argv", [
    ["--help"], ["params", "compass"], ["simulate", COMPASS, "--set", "params.hip_mass=-1"],
    ["basin", str(ROOT / "configs" / "basin_compass.toml"), "--set", "basin.steps=0"],
    ["search", str(ROOT / "configs" / "search_compass.toml"), "--set", "search.tol=-1"],
    ["optimize", str(ROOT / "configs" / "optimize_stable.toml"), "--set", "optimize.iterations=-1"],
])
def test_help_params_and_config_errors_import_no_jax(argv):
    script = ("import sys\nfrom jaxwalk.cli import main\n"
              f"try:\n    code = main({argv!r})\nexcept SystemExit as e:\n    code = e.code\n"
              "print('jax' in sys.modules, code)")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.stdout.strip().splitlines()[-1] in ("False 0", "False 2"), (r.stdout, r.stderr)


def test_the_committed_model_schema_is_current():
    from jaxwalk import models

    committed = json.loads((Path(models.__file__).parent / "schema.json").read_text())
    assert committed == {n: models.derive(n) for n in models.NAMES}, "run: python -m jaxwalk.models"


# 6. figures with units -------------------------------------------------------------------------

@pytest.fixture
def figures(monkeypatch):
    kept, close = [], plt.close
    monkeypatch.setattr(plots.plt, "close", lambda fig: kept.append(fig))
    yield kept
    for f in kept:
        close(f)


def test_angle_strip_and_bifurcation_figures_have_units_and_legends(tmp_path, figures):
    from conftest import gait

    from jaxwalk.analysis.continuation import Branch
    from jaxwalk.studies.records import segments_of

    m, p, g = gait("compass")
    segs, offsets = segments_of(m.MODEL, p, __import__("conftest").TIGHT, [g.info])
    plots.angles(m.MODEL, segs, tmp_path / "a.png")
    plots.strip(m.MODEL, p, segs, offsets, tmp_path / "s.png")
    ev = [np.array([0.5, 0.2]), np.array([1.2, 0.1])]
    branch = Branch("slope", [0.05, 0.06], [np.asarray(g.z)] * 2, [0.0, 0.0], ev, [], "reached")
    plots.bifurcation(branch, m.MODEL.section.coordinates, tmp_path / "b.png", model=m.MODEL,
                      param_doc="ground slope [rad]")
    (fa, fs, fb) = figures
    top, bottom = fa.axes
    assert "[rad]" in top.get_ylabel() and "[rad/s]" in bottom.get_ylabel() and "[s]" in bottom.get_xlabel()
    assert top.get_legend() and bottom.get_legend()
    (ax,) = fs.axes
    assert "[m]" in ax.get_xlabel() and "[m]" in ax.get_ylabel() and ax.get_aspect() == 1.0 and ax.get_legend()
    angles, rates, rho = fb.axes
    assert "[rad]" in angles.get_ylabel() and "[rad/s]" in rates.get_ylabel() and "slope [rad]" in rho.get_xlabel()
    markers = [ln for ln in rho.get_lines() if ln.get_label() in ("stable", "unstable")]
    assert [ln.get_markerfacecolor() == "none" for ln in markers] == [False, True]


# 7. the guide ------------------------------------------------------------------------------------

def test_the_guide_shows_set_as_a_repeated_flag_and_params_prints_ranges(capsys):
    text = (ROOT / "docs" / "guide.md").read_text()
    assert "[--set KEY=VALUE ...]" not in text and "--set KEY=VALUE]" in text
    assert main(["params", "compass"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("hip_mass"))
    assert "[0.0001, 10000]" in line and "[kg]" in line
