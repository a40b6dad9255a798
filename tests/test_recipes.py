"""The two recipes of docs/architecture.md, done exactly as written: a new model in
one file (a rimless wheel), a new control law in one class (a hip spring on the
compass), each walking through ``jaxwalk fixedpoint`` from a config that names
the file, with no other module touched.

Each runs in a process of its own, as a user would run it (and so that its
programs do not add to the test process's: a test process holding many hundreds
of compiled programs crashed in XLA; see tests/conftest.py)."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

RECIPES = Path(__file__).resolve().parents[1] / "docs" / "recipes"


def _jaxwalk(*argv):
    r = subprocess.run([sys.executable, "-m", "jaxwalk.cli", *map(str, argv), "--quiet"], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return r


def _fixedpoint(tmp_path, recipe: str, params: str, out: str) -> dict:
    shutil.copy(RECIPES / recipe, tmp_path / recipe)
    (tmp_path / "walker.toml").write_text(f'model = "{recipe}"\n[params]\n{params}\n[solver]\nrtol = 1e-12\natol = 1e-13\n')
    _jaxwalk("fixedpoint", tmp_path / "walker.toml", "--out", tmp_path / out)
    return json.loads((tmp_path / out / "summary.json").read_text())


def test_a_model_in_one_file_finds_the_rimless_wheels_closed_form_gait(tmp_path):
    s = _fixedpoint(tmp_path, "rimless_wheel.py", "alpha = 0.3\nslope = 0.1", "wheel")
    g, alpha, slope = 9.81, 0.3, 0.1
    c = math.cos(2 * alpha)
    w = math.sqrt(4 * g * math.sin(slope) * math.sin(alpha) / (1 - c * c))
    assert s["status"] == "converged" and s["model"] == "rimless_wheel"
    # rtol 1e-12: the flow's error, not Newton's, bounds the agreement
    assert abs(s["state"][0] - w) < 1e-9 and abs(s["eigenvalues"][0][0] - c * c) < 1e-8
    assert abs(s["step_length"] - 2 * math.sin(alpha)) < 1e-12  # chord between spoke tips, l = 1


def test_a_control_law_in_one_class_acts_as_written_and_vanishes_at_zero_gain(tmp_path):
    off = _fixedpoint(tmp_path, "hip_spring.py", "hip_k = 0.0", "off")
    on = _fixedpoint(tmp_path, "hip_spring.py", "hip_k = 2.0\nhip_rest = 0.1", "on")
    _jaxwalk("fixedpoint", RECIPES.parents[1] / "configs" / "compass.toml", "--set", "solver.rtol=1e-12",
             "--set", "solver.atol=1e-13", "--out", tmp_path / "compass")
    plain = json.loads((tmp_path / "compass" / "summary.json").read_text())
    assert max(abs(a - b) for a, b in zip(off["state"], plain["state"])) < 1e-12  # k = 0: the compass itself
    assert on["status"] == "converged" and max(abs(a - b) for a, b in zip(on["state"], plain["state"])) > 1e-3
    # the hip input along the new gait is -k (phi - phi0) at every sampled state
    script = f"""
import numpy as np
from jaxwalk import models
from jaxwalk.simulate import Solver, step, trajectory
module = models.get({str(tmp_path / "hip_spring.py")!r})
p = module.Params(hip_k=2.0, hip_rest=0.1)
solver = Solver(rtol=1e-12, atol=1e-13)
_, info = step(module.MODEL, np.asarray({on["state"]!r}), p, solver)
((_, ts, xs, outs),) = list(trajectory(module.MODEL, info, p, solver, 20))
phi = np.asarray(xs)[:, 1] - np.asarray(xs)[:, 0]
print(np.max(np.abs(np.asarray(outs["u"])[:, 1] + 2.0 * (phi - 0.1))))
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and float(r.stdout.split()[-1]) < 1e-12, r.stderr
