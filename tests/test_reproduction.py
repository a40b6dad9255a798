"""The reproduction's own arithmetic and report (the full run is `jaxwalk
reproduce`; its committed output is experiments/reproduction/)."""

import pytest

from jaxwalk.models.knees_feet import timing
from jaxwalk.studies.reproduce import markdown as report


def test_gait_timing_of_one_leg_over_two_steps():
    # one step: ts + tl = 2 of 10 s; the leg is in stance for a step plus the
    # other leg's double support, heel-off is after its own ts, tl, kl, hl
    t = timing({"hl": 1.0, "hs": 1.0, "ts": 1.5, "tl": 0.5, "kl": 6.0})
    assert t["stance"] == pytest.approx(60.0)
    assert t["double support (each)"] == pytest.approx(10.0)
    assert t["heel-off"] == pytest.approx(45.0)
    assert t["toe-off"] == pytest.approx(60.0)
    assert t["kl share of the step"] == pytest.approx(60.0)


def test_report_states_a_missing_first_return_and_gait_without_failing():
    s = {
        "paper": {"x_star": [0.0] * 8, "eigenvalue_magnitudes": [0.9] * 7, "gamma": 0.08},
        "first_return": None,
        "walk": {"status": "fall", "steps_completed": 0,
                 "steps": [{"step": 0, "status": "fall", "durations": {"kl": 0.1},
                            "failure": {"domain": "kl", "time": 0.1, "state": {}}}]},
        "fixed_point_at_gamma": {"status": "not_converged", "residual": 0.4, "iterations": 3},
        "branch": {"values": [], "residuals": [], "spectral_radius": [], "stable": [],
                   "bifurcations": [], "eigenvalues": [], "end": "no gait found"},
        "gait": None,
        "wall_time_s": 1.0,
    }
    text = report(s)
    assert "Status: **fall**" in text and "| th_st | — | 0 | — |" in text
    assert "ends with `fall` in kl of step 0" in text
    assert "no fixed point near x*" in text


def test_an_interrupted_reproduction_resumes_at_its_phase_with_the_same_summary(tmp_path, monkeypatch):
    """Kill the run in its second phase, rerun: the first phase is loaded, not
    redone, and the summary equals an uninterrupted run's. (The phases are stand-ins
    that return what the real ones return, shaped alike; the full biped run is
    `jaxwalk reproduce`, minutes.)"""
    import json

    import numpy as np

    from jaxwalk.config import load
    from jaxwalk.studies import reproduce as R

    calls = {name: 0 for name in R.PHASES}

    def phase(name, payload):
        def run(*args):
            calls[name] += 1
            if name == "newton" and calls[name] == 1:
                raise KeyboardInterrupt  # the first run dies here
            return {"json": np.array(json.dumps(payload)), "ts_0": np.linspace(0.0, 1.0, 5)}
        return run

    branch = {"param": "gamma", "values": [0.07, 0.06], "states": [[0.1] * 7, [0.2] * 7], "residuals": [1e-12, 2e-12],
              "eigenvalues": [[[0.5, 0.1]], [[0.4, 0.0]]], "bifurcations": [], "end": "reached"}
    monkeypatch.setattr(R, "walk_phase", phase("walk", {"walk": {"status": "fall", "steps_completed": 0, "steps": []},
                                                        "first_return": [0.25] * 8}))
    monkeypatch.setattr(R, "newton_phase", phase("newton", {"status": "not_converged", "residual": 0.3,
                                                            "iterations": 4}))
    monkeypatch.setattr(R, "branch_phase", phase("branch", branch))
    monkeypatch.setattr(R, "gait_phase", phase("gait", {"gamma": 0.07}))
    job = R.Job(load("configs/paper_original.toml"), 0.04, 3, 2)
    with pytest.raises(KeyboardInterrupt):
        R.run(job, tmp_path / "killed")
    assert calls == {"walk": 1, "newton": 1, "branch": 0, "gait": 0}
    resumed = R.run(job, tmp_path / "killed").summary
    assert calls == {"walk": 1, "newton": 2, "branch": 1, "gait": 1}  # the walk was loaded
    whole = R.run(job, tmp_path / "whole").summary
    assert calls["walk"] == 2
    assert json.dumps(resumed["walk"]) == json.dumps(whole["walk"]) and resumed["branch"] == branch
    for s in (resumed, whole):  # phase times are the measured ones, and differ
        s.pop("wall_time_by_phase_s")
    assert json.dumps(resumed, sort_keys=True) == json.dumps(whole, sort_keys=True)
    # another job in the same folder is refused, not mixed in
    from jaxwalk.config import ConfigError

    with pytest.raises(ConfigError, match="another config"):
        R.run(R.Job(job.cfg, 0.05, 3, 2), tmp_path / "killed")
