"""A bad-input fuzzer: malformed configs and command lines, drawn from the config
schema, each refused with exit 2 and one line naming the field or argument,
before anything is written.

Each example starts from a valid config of a command (compass: simulate,
fixedpoint, continue, basin, search; the paper's biped: optimize) and breaks it in
exactly one way: a field of a wrong type, outside its range, NaN or infinite, an
unknown key, broken TOML, a bad ``--set``, a bad ``--out`` or a bad argument. Every
mutation is invalid by construction (``MUTATIONS``), so exit 2 is the only right
answer. Runs in-process (``jaxwalk.cli.main``). How fast a refusal is, is measured,
not asserted: ``experiments/first_hour/bad_inputs.py`` times each case in a
process of its own (``bad_inputs.md``); tests/test_first_hour.py checks that a
config error is refused before JAX is imported.
"""

import contextlib
import importlib
import io
import math
import tempfile
import tomllib
from pathlib import Path
from unittest import mock

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from jaxwalk import models  # noqa: E402
from jaxwalk.cli import COMMANDS as STUDY_OF, main  # noqa: E402
from jaxwalk.studies.walk import MAX_STEPS  # noqa: E402
from jaxwalk.config import SECTIONS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = 1000
COMPASS = models.schema("compass")


def _read(name: str) -> dict:
    """A shipped config with its base merged in (both compass configs' bases are
    compass.toml, whose tables they do not repeat)."""
    raw = tomllib.loads((ROOT / "configs" / name).read_text())
    base = _read(raw.pop("base")) if "base" in raw else {}
    return {**base, **raw}


BASE = {"simulate": _read("compass.toml"), "basin": _read("basin_compass.toml"), "search": _read("search_compass.toml"),
        "optimize": _read("optimize_stable.toml")}
BIPED = _read("paper_original.toml")  # the biped's structural options and [laws]
EXTRA_ARGS = {"continue": ["--param", "slope", "--from", "0.05", "--to", "0.06"]}
# (gamma and th_st are fields of both models: the compass and the paper's biped)
SETS = [("params.gamma", "--set"), ("=1", "--set"), ("params..gamma=1", "--set"), ("params.gamma.x=1", "--set"),
        ("params.gamma=abc", "params.gamma"), ("params.hip_mass=-1", "params.hip_mass"), ("base=nope.toml", "base"),
        ("solver.method=rk4", "solver.method"), ("params.nope=1", "params.nope"), ("initial.th_st=100", "initial.th_st")]
COMMANDS = ("simulate", "fixedpoint", "continue", "basin", "search", "optimize")
STUDIES = [importlib.import_module(f"jaxwalk.studies.{STUDY_OF[c][0]}") for c in COMMANDS]
WRONG_TYPES = st.sampled_from(["five", True, [1.0, 2.0], {"x": 1}])
NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f'"{k}" = {_toml_value(x)}' for k, x in v.items()) + "}"
    return repr(v)


def _toml(d: dict, prefix="") -> str:
    """TOML text of nested dicts (tables as [a.b] headers, lists of tables as arrays)."""
    plain = [f'"{k}" = {_toml_value(v)}' for k, v in d.items() if not isinstance(v, dict)]
    tables = [f"\n[{prefix}{k}]\n" + _toml(v, f"{prefix}{k}.") for k, v in d.items() if isinstance(v, dict)]
    return "\n".join(plain) + "\n" + "".join(tables)


def _set(d: dict, path: tuple, value) -> dict:
    out = dict(d)
    node = out
    for part in path[:-1]:
        node[part] = dict(node.get(part, {}))
        node = node[part]
    node[path[-1]] = value
    return out


@st.composite
def param_out_of_range(draw):
    name = draw(st.sampled_from(sorted(COMPASS["params"])))
    s = COMPASS["params"][name]
    side = draw(st.sampled_from([x for x in ("lo", "hi") if s[x] is not None]))
    if side == "lo":  # at an open lower bound, or below it
        gap = draw(st.floats(0.0 if s["open_lo"] else 1e-6, 1e6)) * max(1.0, abs(s["lo"]))
        v = s["lo"] - gap
    else:
        v = s["hi"] + draw(st.floats(1e-6, 1e6)) * max(1.0, abs(s["hi"]))
    return ("params", name), v, f"params.{name}"


@st.composite
def section_out_of_range(draw):
    table = draw(st.sampled_from(sorted(SECTIONS)))
    key = draw(st.sampled_from(sorted(k for k, v in SECTIONS[table].items() if v[0] != "choice")))
    kind, _, (lo, hi) = SECTIONS[table][key]
    v = draw(st.sampled_from([lo - 1, hi * 10 + 1, -abs(hi) - 1]))
    return (table, key), (int(v) if kind == "int" else float(v)), f"{table}.{key}"


@st.composite
def wrong_type(draw):
    where = draw(st.sampled_from(
        [("params", n) for n in COMPASS["params"]] + [("initial", n) for n in COMPASS["section"]]
        + [(t, k) for t in SECTIONS for k in SECTIONS[t]]))
    return where, draw(WRONG_TYPES), ".".join(where)


@st.composite
def nonfinite(draw):
    where = draw(st.sampled_from([("params", n) for n in COMPASS["params"]]
                                 + [("initial", n) for n in COMPASS["section"]]
                                 + [("solver", "rtol"), ("fixedpoint", "tol")]))
    return where, draw(NONFINITE), ".".join(where)


@st.composite
def unknown_key(draw):
    table = draw(st.sampled_from(["", "params", "initial", "solver", "simulate", "fixedpoint"]))
    key = "x_" + draw(st.from_regex(r"[a-z0-9_]{0,8}", fullmatch=True))  # no field starts with x_
    return ((table, key) if table else (key,)), 1.0, f"{table + '.' if table else ''}{key}"


@st.composite
def bad_angle(draw):
    name = draw(st.sampled_from(COMPASS["angles"]))
    v = draw(st.one_of(st.floats(math.pi + 1e-6, 1e6), st.floats(-1e6, -math.pi)))
    return ("initial", name), v, f"initial.{name}"


@st.composite
def basin_table(draw):
    key, v = draw(st.sampled_from([("steps", 0), ("steps", "many"), ("tol", -1.0), ("tol", 2.0), ("chunk", 0),
                                   ("batch", 1), ("stop_near", 3), ("bogus", 1)]))
    return ("basin", key), v, f"basin.{key}"


@st.composite
def search_table(draw):
    key, v = draw(st.sampled_from([("tol", -1.0), ("max_iter", 0), ("batch", 0), ("chunk", "x"),
                                   ("continuation", 2), ("family_tol", -1.0), ("bogus", 1)]))
    return ("search", key), v, f"search.{key}"


@st.composite
def optimize_table(draw):
    key, v = draw(st.sampled_from([("optimizer", "lbfgs"), ("optimizer", 3), ("learning_rate", -1.0),
                                   ("learning_rate", "fast"), ("iterations", -1), ("schedule", "linear"),
                                   ("tune", {}), ("tune", {"knee": [0.0, 1.0]}), ("tune", {"k": [5.0, 1.0]}),
                                   ("objective", []), ("objective", [{"quantity": "beauty"}]),
                                   ("require", {"beauty": [0, 1]}), ("bogus", 1)]))
    return ("optimize", key), v, f"optimize.{key}"


@st.composite
def biped_table(draw):
    """The biped's ``[options]`` and ``[laws]``: an unknown contacts model, a law for a
    mode the contacts chosen do not have, a mode without laws, a law a mode cannot take."""
    where, v = draw(st.sampled_from([
        (("options", "contacts"), "springs"), (("options", "contacts"), 3), (("options", "contacts"), True),
        (("laws", "kl"), []), (("laws", "kl"), ["lambda_zeroing"]), (("laws", "kl"), "spring_damper"),
        (("laws", "kl"), ["spring_damper", "rocket"]), (("laws", "kl"), ["spring_damper", "spring_damper"]),
        (("laws", "xx"), ["spring_damper"]), (("laws", "tsk"), ["spring_damper"]),  # unilateral modes, paper contacts
        (("laws", "hs"), [1.0])]))
    return where, v, ".".join(where)


def _mutations(command):
    if command == "optimize":  # the biped's [optimize] table
        return optimize_table()
    common = [param_out_of_range(), section_out_of_range(), wrong_type(), nonfinite(), unknown_key(), bad_angle()]
    return st.one_of(*common, *([basin_table()] if command == "basin" else []),
                     *([search_table()] if command == "search" else []))


@st.composite
def cases(draw):
    """``(command, kind of fault, config text, extra argv, what the error must name)``."""
    command = draw(st.sampled_from(COMMANDS))
    base = BASE.get(command, BASE["simulate"])
    how = draw(st.sampled_from(["config", "config", "config", "toml", "set", "out", "argument"]))
    args = list(EXTRA_ARGS.get(command, []))
    if how == "config":
        if command in ("simulate", "fixedpoint") and draw(st.booleans()):
            where, value, name = draw(biped_table())
            return command, "biped option or law", _toml(_set(BIPED, where, value)), args, name
        where, value, name = draw(_mutations(command))
        return command, "config field", _toml(_set(base, where, value)), args, name
    if how == "toml":
        text = _toml(base)
        cut = draw(st.integers(0, len(text)))
        junk = draw(st.sampled_from(["= = =", "[[[", '"unterminated', "\x00\x01", "[params]\n[params]"]))
        return command, "broken TOML", text[:cut] + "\n" + junk + "\n", args, "config"
    if how == "set":
        bad, name = draw(st.sampled_from(SETS))
        return command, "--set", _toml(base), args + ["--set", bad], name
    if how == "out":
        return command, "--out", _toml(base), args, draw(st.sampled_from(["--out:file", "--out:below", "--out:proc"]))
    big = st.integers(MAX_STEPS + 1, 2**62)
    flag = {"optimize": st.tuples(st.just("--verify-steps"), st.one_of(st.integers(-2**62, -1), big).map(str)),
            "simulate": st.tuples(st.just("--steps"), st.one_of(st.integers(-2**62, 0), big).map(str)),
            "continue": st.tuples(st.just("--points"), st.integers(-2**62, 1).map(str)),
            "basin": st.tuples(st.just("--max-chunks"), st.integers(-2**62, 0).map(str)),
            "search": st.tuples(st.just("--part"), st.one_of(
                st.integers(0, 99).flatmap(lambda k: st.integers(0, k).map(lambda n: f"{k}/{n}")), st.from_regex(r"[a-z/]{1,5}", fullmatch=True))),
            "fixedpoint": st.tuples(st.from_regex(r"--x[a-z]{0,6}", fullmatch=True))}[command]
    flag = list(draw(flag))
    return command, "argument", _toml(base), args + flag, flag[0]


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(cases())
def test_bad_input_gives_exit_2_one_line_naming_it_and_writes_nothing(case):
    command, kind, text, args, name = case
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        cfg = d / "case.toml"
        cfg.write_text(text)
        out = d / "out"
        if name.startswith("--out"):  # an existing file, a path below a file, a place not writable
            (d / "file").write_text("")
            out = {"--out:file": d / "file", "--out:below": d / "file" / "below",
                   "--out:proc": Path("/proc/jaxwalk-fuzz")}[name]
            name = "--out"
        err = io.StringIO()
        # refused before the work: a study's run() is never entered
        began = contextlib.ExitStack()
        for study in STUDIES:
            began.enter_context(mock.patch.object(study, "run", side_effect=AssertionError(f"{study.__name__}.run began")))
        with began, contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = main([command, str(cfg), "--out", str(out), *args])
            except SystemExit as e:
                code = e.code
        event(f"{command}: {kind}")
        event(f"exit {code}")
        lines = err.getvalue().splitlines()
        assert code == 2, (case, err.getvalue())
        assert len(lines) == 1 and lines[0].startswith("jaxwalk: error: ") and "Traceback" not in lines[0], lines
        assert name in lines[0], (name, lines[0])
        assert not out.is_dir() or not any(out.iterdir()), list(out.iterdir())
