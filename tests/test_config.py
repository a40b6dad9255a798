"""Strict config validation: every bad input is one clear line naming the field."""

import json

import pytest

from jaxwalk.cli import main
from jaxwalk.config import ConfigError, apply_set, from_dict, load

GOOD = {"model": "compass", "params": {"slope": 0.05}, "initial": {"th_st": 0.3, "thd_st": 1.5, "thd_sw": 1.8}}


def _with(**kw):
    raw = json.loads(json.dumps(GOOD))
    for path, v in kw.items():
        node = raw
        *head, last = path.split("__")
        for h in head:
            node = node.setdefault(h, {})
        if v is DELETE:
            node.pop(last)
        else:
            node[last] = v
    return raw


DELETE = object()

BAD = [
    ("unknown top-level key", _with(colour="red"), "colour: unknown key"),
    ("missing model", _with(model=DELETE), "model: missing"),
    ("unknown model", _with(model="hexapod"), "unknown model 'hexapod'"),
    ("model not a string", _with(model=3), "model: expected a string"),
    ("params not a table", _with(params=5), "params: expected a table"),
    ("unknown parameter", _with(params__hip_mas=10.0), "params.hip_mas: unknown key"),
    ("negative mass", _with(params__hip_mass=-1.0), "params.hip_mass: must be >= 0.0001"),
    ("zero length", _with(params__a=0.0), "params.a: must be >= 0.001"),
    ("slope out of range", _with(params__slope=1.0), "params.slope: must be <= 0.5"),
    ("string for a number", _with(params__leg_mass="five"), "params.leg_mass: expected a number"),
    ("bool for a number", _with(params__g=True), "params.g: expected a number"),
    ("nan parameter", _with(params__g=float("nan")), "params.g: must be finite"),
    ("inf initial state", _with(initial__th_st=float("inf")), "initial.th_st: must be finite"),
    ("unknown initial coordinate", _with(initial__th_knee=0.1), "initial.th_knee: unknown key"),
    ("incomplete initial state", _with(initial__thd_sw=DELETE), "initial.thd_sw: missing"),
    ("initial state as a list", _with(initial=[0.3, 1.5, 1.8]), "initial: expected a table"),
    ("unknown solver method", _with(solver__method="euler"), "solver.method: must be one of"),
    ("negative rtol", _with(solver__rtol=-1e-8), "solver.rtol: must be in (0.0"),
    ("huge rtol", _with(solver__rtol=0.5), "solver.rtol: must be in (0.0, 0.01]"),
    ("max_steps not an integer", _with(solver__max_steps=10.5), "solver.max_steps: expected an integer"),
    ("zero steps", _with(simulate__steps=0), "simulate.steps: must be in [1"),
    ("unknown solver key", _with(solver__order=5), "solver.order: unknown key"),
    ("fixedpoint tol negative", _with(fixedpoint__tol=-1.0), "fixedpoint.tol: must be in (0.0"),
    ("description not a string", _with(description=1), "description: expected a string"),
    ("fall height above one", _with(params__fall_height=2.0), "params.fall_height: must be <= 1.0"),
]


@pytest.mark.parametrize("label,raw,message", BAD, ids=[b[0] for b in BAD])
def test_bad_config_gives_one_line_naming_the_field(label, raw, message):
    with pytest.raises(ConfigError) as e:
        from_dict(raw)
    text = str(e.value)
    assert message in text
    assert "\n" not in text


def test_good_config_gives_array_parameters_and_the_initial_state():
    cfg = from_dict(GOOD)
    assert float(cfg.params.slope) == 0.05 and cfg.params.slope.dtype.name == "float64"
    assert [float(v) for v in cfg.initial] == [0.3, 1.5, 1.8]
    assert cfg.raw["params"]["hip_mass"] == 10.0  # defaults filled in


def test_set_overrides_a_nested_value_and_reads_toml_values():
    raw = apply_set(GOOD, "params.slope=0.02")
    assert raw["params"]["slope"] == 0.02 and GOOD["params"]["slope"] == 0.05
    assert apply_set(GOOD, "model=kneed")["model"] == "kneed"
    assert apply_set(GOOD, "solver.method='dopri5'")["solver"]["method"] == "dopri5"


@pytest.mark.parametrize(
    "assignment,message",
    [("params.slope", "expected KEY=VALUE"), ("=3", "bad key"), ("model.x=1", "model is not a table")],
)
def test_bad_set_is_a_clear_error(assignment, message):
    with pytest.raises(ConfigError, match=message):
        apply_set(GOOD, assignment)


def test_file_errors_are_clear(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("model = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load(bad)


def test_cli_prints_one_line_and_exits_2_on_bad_input(tmp_path, capsys):
    assert main(["simulate", "configs/compass.toml", "--set", "params.leg_mass=-5", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jaxwalk: error: params.leg_mass: must be >= 0.0001") and "\n" not in err
    assert main(["fixedpoint", str(tmp_path / "nope.toml")]) == 2
    assert main(["simulate", "configs/compass.toml", "--steps", "0"]) == 2
    assert not (tmp_path / "summary.json").exists()


def test_every_shipped_config_is_valid():
    import pathlib

    from jaxwalk.design import problem

    root = pathlib.Path(__file__).parents[1] / "configs"
    for path in sorted(root.glob("*.toml")):
        cfg = load(path)  # a base (paper.toml) must exist: "no such file" otherwise
        if "optimize" in cfg.raw:
            problem(cfg)


START_BAD = [
    ({"domain": "flight", "state": [0.0] * 4}, "start.domain: must be one of ss"),
    ({"domain": "ss", "state": [0.0] * 3}, "start.state: expected a list of 4 numbers"),
    ({"domain": "ss", "state": [0.0, 0.0, "x", 0.0]}, "start.state[2]: expected a number"),
    ({"domain": "ss", "state": [0.0] * 4, "time": 1.0}, "start.time: unknown key"),
]


@pytest.mark.parametrize("start,message", START_BAD)
def test_bad_start_state_is_a_clear_error(start, message):
    raw = {k: v for k, v in GOOD.items() if k != "initial"}
    with pytest.raises(ConfigError) as e:
        from_dict({**raw, "start": start})
    assert message in str(e.value)
    both = from_dict({**GOOD, "start": {"domain": "ss", "state": [0.0] * 4}})
    assert both.start[0] == 0 and [float(v) for v in both.initial] == [0.3, 1.5, 1.8]


def test_structural_options_select_the_model_build():
    raw = {"model": "knees_feet", "options": {"ground_checks": True}}
    cfg = from_dict(raw)
    assert cfg.model.name == "knees_feet_ground" and cfg.model is from_dict(raw).model  # cached
    assert {"slip", "tip"} <= set(cfg.model.table.failures)
    assert from_dict({"model": "knees_feet"}).model.name == "knees_feet"
    with pytest.raises(ConfigError, match="options.ground_checks: expected true or false"):
        from_dict({"model": "knees_feet", "options": {"ground_checks": 1}})
    with pytest.raises(ConfigError, match="options.ground_checks: unknown key"):
        from_dict({**GOOD, "options": {"ground_checks": True}})
    uni = from_dict({"model": "knees_feet", "options": {"contacts": "unilateral"}}).model
    assert uni.name == "knees_feet_unilateral" and "tsk" in uni.domain_names
    assert "hyperextension" not in uni.table.failures and "contact_pull" not in uni.table.failures
    with pytest.raises(ConfigError, match="options.contacts: must be one of paper, unilateral, got 'springs'"):
        from_dict({"model": "knees_feet", "options": {"contacts": "springs"}})


def test_a_laws_table_names_modes_of_the_contacts_chosen_and_laws_they_can_take():
    """``[laws]``: each key a mode of the table ``[options] contacts`` selects, each value
    a non-empty list of laws that mode can take; refused in one line otherwise,
    before JAX; the model built takes them (a saturated ankle is a correction more)."""
    base = {"model": "knees_feet", "options": {"contacts": "unilateral"}}
    cfg = from_dict({**base, "laws": {"kl": ["spring_damper", "symmetries", "scuffing", "saturated_ankle"]}})
    assert cfg.laws == (("kl", ("spring_damper", "symmetries", "scuffing", "saturated_ankle")),)
    assert len(cfg.model.table.corrections) == 2  # lambda-zeroing and the saturated ankle
    for laws, message in [({"tsk": ["spring_damper"]}, "laws.tsk: unknown key"),  # a unilateral mode, paper contacts
                          ({"kl": []}, "laws.kl: expected a non-empty list"),
                          ({"kl": ["lambda_zeroing"]}, "laws.kl: 'lambda_zeroing' is not a law mode kl can take"),
                          ({"kl": ["spring_damper", "spring_damper"]}, "laws.kl: a law named twice")]:
        with pytest.raises(ConfigError, match=message):
            from_dict({"model": "knees_feet", "laws": laws})
    with pytest.raises(ConfigError, match="laws.xx: unknown key"):
        from_dict({**base, "laws": {"xx": ["spring_damper"]}})
    with pytest.raises(ConfigError, match="laws: model"):
        from_dict({**GOOD, "laws": {"ss": ["spring_damper"]}})


def test_the_checked_method_names_are_the_integrators():
    from jaxwalk.config import METHOD_NAMES
    from jaxwalk.simulate import METHODS

    assert set(METHOD_NAMES) == set(METHODS)


def test_a_model_first_built_inside_a_users_jit_is_built_eagerly():
    """``cfg.model`` first touched inside ``jax.jit`` (a fresh process: the biped's
    module and its ground-checks build run inside the trace) gives the model, not a
    TracerArrayConversionError from its mode table's constants."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).parents[1]
    script = (
        "import jax\n"
        "from jaxwalk.config import from_dict, read\n"
        "for sets in ((), ('options.ground_checks=true',)):\n"
        "    cfg = from_dict(read('configs/paper.toml', sets))\n"
        "    y = float(jax.jit(lambda x: x + len(cfg.model.modes.dims))(1.0))  # the first touch\n"
        "    print(cfg.model.name, y)\n"
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, cwd=root)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["knees_feet", "6.0", "knees_feet_ground", "6.0"]


def test_arrays_first_asked_for_inside_a_trace_are_not_its_tracers():
    """cfg.params and cfg.initial first read inside a jit (a closure) do not cache
    that trace's tracers: a later jit closing over them took them as extra arguments
    its second call did not pass ("Execution supplied 1 arguments but compiled
    program expected 35", JAX's fast path on a leaked constant)."""
    from pathlib import Path

    import jax

    cfg = load(Path(__file__).resolve().parents[1] / "configs" / "paper.toml")
    first = lambda x: x + sum(jax.tree.leaves(cfg.params)) + cfg.initial.sum()
    jax.jit(first)(1.0)
    assert not any(isinstance(v, jax.core.Tracer) for v in jax.tree.leaves((cfg.params, cfg.initial)))
    later = jax.jit(lambda x: x + sum(jax.tree.leaves(cfg.params)) + cfg.initial.sum())
    assert float(later(1.0)) == float(later(1.0))
