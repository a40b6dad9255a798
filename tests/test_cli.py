"""`jaxwalk simulate` end to end: summary.json as documented in docs/guide.md."""

import json
import os

import numpy as np

from conftest import gait

from jaxwalk.analysis import eigenvalues, gait_status
from jaxwalk.cli import main
from jaxwalk.config import load
from jaxwalk.studies.walk import GIF_STEPS


def test_simulate_writes_states_durations_and_status_per_step(tmp_path):
    assert main(["simulate", "configs/compass.toml", "--steps", "8", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "ok" and s["steps_completed"] == 8 and len(s["steps"]) == 8
    assert s["coordinates"] == ["th_st", "thd_st", "thd_sw"] and s["domains"] == ["ss"]
    for k, rec in enumerate(s["steps"], 1):
        assert rec["step"] == k and rec["status"] == "ok"
        assert set(rec["state"]) == set(s["coordinates"])
        assert rec["durations"]["ss"] > 0.5 and rec["step_length"] > 0.2
        lo, hi = rec["outputs"]["ss"]["energy"]  # passive: energy constant over the step
        assert abs(hi - lo) < 1e-8 * abs(hi)
    # the passive gait (Newton's, from the same config) is stable: the walk from the
    # guess ends closer to it in every coordinate. Not step by step: the first step
    # throws thd_sw 0.24 rad/s off (the multipliers are a complex pair, |.| = 0.58)
    # (conftest's compass gait, shared with other tests: compass.toml's parameters are
    # the model's defaults, its slope written to 13 digits)
    cfg, (module, p, g) = load("configs/compass.toml"), gait("compass")
    for name, v in cfg.raw["params"].items():
        assert abs(v - float(getattr(p, name))) < 1e-12, name
    assert gait_status(g, 1e-10) == "converged" and np.max(np.abs(eigenvalues(g.jacobian))) < 1
    z_star = np.asarray(g.z)
    walk = [[cfg.raw["initial"][c] for c in s["coordinates"]]] + [[r["state"][c] for c in s["coordinates"]]
                                                                   for r in s["steps"]]
    assert np.all(np.abs(np.array(walk[-1]) - z_star) < np.abs(np.array(walk[0]) - z_star)), (walk, z_star)
    for f in ("angles.png", "stick.png"):
        assert (tmp_path / f).stat().st_size > 1000
    from PIL import Image

    # the first 5 steps of one domain, 6 frames each; Pillow merges a frame identical to
    # the one before (the pose at each impact ends one step and starts the next)
    with Image.open(tmp_path / "walk.gif") as gif:
        assert 6 * GIF_STEPS - (GIF_STEPS - 1) <= gif.n_frames <= 6 * GIF_STEPS


def test_simulate_of_a_falling_walker_names_the_failure(tmp_path):
    out = tmp_path / "fall"
    assert main(["simulate", "configs/compass.toml", "--set", "initial.thd_st=0.2", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "fall" and s["steps_completed"] == 0
    fail = s["steps"][0]["failure"]
    assert fail["domain"] == "ss" and fail["time"] > 0
    assert set(fail["state"]) == {"th_st", "th_sw", "th_st_dot", "th_sw_dot"}
    assert "NaN" not in (out / "summary.json").read_text()


def test_params_lists_every_parameter(capsys):
    assert main(["params", "kneed"]) == 0
    out = capsys.readouterr().out
    assert "thigh_mass" in out and "slope" in out
    assert main(["params", "hexapod"]) == 2


def test_a_start_inside_the_cycle_approaches_the_section_first(tmp_path):
    """[start] in kneed's first domain, at the entry state of a step from z: the
    approach's first return is P(z), and walking goes on from there."""
    import jax.numpy as jnp
    import numpy as np

    import jaxwalk as jw
    from jaxwalk.config import from_dict
    from jaxwalk.models import kneed
    from jaxwalk.studies.walk import steps_of, summary_of

    p = kneed.Params()
    z = jnp.array([0.2879, 1.534, 1.978])
    x0 = kneed.LOCKED_DOMAIN.reset(kneed.MODEL.section.embed(z, p), p)
    cfg = from_dict({"model": "kneed", "start": {"domain": "unlocked", "state": [float(v) for v in x0]},
                     "simulate": {"steps": 1}})
    s = summary_of(cfg, 1, steps_of(cfg, 1)[0])
    first = s["steps"][0]
    assert first["approach"] and first["status"] == "ok" and set(first["durations"]) == {"unlocked", "locked"}
    z1 = jw.simulate.step_jit(kneed.MODEL, z, p, cfg.solver)[0]
    np.testing.assert_allclose([first["state"][c] for c in s["coordinates"]], z1, atol=1e-12)
    assert s["steps_completed"] == 1 and len(s["steps"]) == 2 and s["initial_state"] is None


def test_optimize_asks_glibc_for_two_malloc_arenas_unless_the_user_chose(monkeypatch):
    """(XLA's compile threads each fragment an arena of their own: the optimize
    command's peak RSS fell from 4.55 to 3.79 GiB with two.) mallopt answers 1 when
    it took the setting; a MALLOC_ARENA_MAX of the user's is left alone."""
    import sys

    from jaxwalk.cli import fewer_malloc_arenas

    monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    assert fewer_malloc_arenas() is sys.platform.startswith("linux")
    monkeypatch.setenv("MALLOC_ARENA_MAX", "8")
    assert fewer_malloc_arenas() is False


def test_optimize_asks_xla_for_its_elemental_emitter_unless_the_user_chose(monkeypatch):
    """(On one core it compiles 1.6-2.5x faster in about half the memory: the optimize
    command's peak RSS fell from 3.91 to 3.13 GB.) Added to XLA_FLAGS beside the
    user's other flags; a setting of the user's own is left alone."""
    from jaxwalk.cli import ELEMENTAL, elemental_emitter

    for flags, want in ((None, ELEMENTAL), ("--xla_cpu_enable_fast_math=false", f"--xla_cpu_enable_fast_math=false {ELEMENTAL}"),
                        ("--xla_cpu_use_fusion_emitters=true", "--xla_cpu_use_fusion_emitters=true")):
        if flags is None:
            monkeypatch.delenv("XLA_FLAGS", raising=False)
        else:
            monkeypatch.setenv("XLA_FLAGS", flags)
        assert elemental_emitter() is (want != flags)
        assert os.environ["XLA_FLAGS"] == want
