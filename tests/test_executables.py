"""Executables kept on disk with their traces (jaxwalk.executables): a second
process loads the same program and gets the same bits; anything the key cannot
vouch for is not cached."""

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxwalk as jw
from jaxwalk import executables
from jaxwalk.config import load

ROOT = Path(__file__).parents[1]
SCRIPT = """
import json, sys
import numpy as np
import equinox as eqx
import jax
from jaxwalk import executables, simulate
from jaxwalk.analysis.fixedpoint import linearise
from jaxwalk.config import load
executables.enable(sys.argv[1])
if sys.argv[2] == "load":  # a second process must not trace, lower or compile them
    def refuse(*a):
        raise AssertionError("compiled again")
    executables._compile = refuse
cfg = load("configs/simplest.toml")
z1, info = simulate.step_jit(cfg.model, cfg.initial, cfg.params, cfg.solver)
J = linearise(cfg.model, cfg.initial, cfg.params, cfg.solver)[0]
direct = eqx.filter_jit(simulate.step)(cfg.model, cfg.initial, cfg.params, cfg.solver)[0]
print(json.dumps({"z1": np.asarray(z1).tolist(), "J": np.asarray(J).tolist(), "status": int(info.status),
                  "durations": np.asarray(info.durations).tolist(), "direct": np.asarray(direct).tolist(),
                  "first": info.first}))
"""


def _run(folder, mode):
    env = {k: v for k, v in os.environ.items() if k != "JAXWALK_CACHE"}
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(folder), mode], capture_output=True, text=True,
                       cwd=ROOT, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_the_executables_and_gets_the_same_bits(tmp_path):
    first = _run(tmp_path, "compile")
    files = sorted(p.name.split("-")[0] for p in tmp_path.glob("*.exe"))
    assert files == ["jacobian_program", "step"], files
    for p in tmp_path.glob("*.exe"):
        os.utime(p, (1.0, 1.0))
    second = _run(tmp_path, "load")
    assert all(p.stat().st_mtime > 1.0 for p in tmp_path.glob("*.exe"))  # a load marks them used
    assert second == first  # the same floats, to the last bit (JSON keeps every digit)
    assert first["z1"] == first["direct"]  # and those of eqx.filter_jit's program
    assert first["status"] == 0 and first["first"] == 0


def test_an_unreadable_executable_is_compiled_again_and_rewritten(tmp_path):
    cfg = load(ROOT / "configs" / "simplest.toml")
    args = (cfg.model, cfg.initial, cfg.params, cfg.solver)
    k = executables.key("jaxwalk.simulate.step", args)
    assert k is not None
    path = tmp_path / f"step-{k}.exe"
    path.write_bytes(b"not an executable")
    executables.enable(tmp_path)
    try:
        executables._LOADED.pop(k, None)
        z1 = jw.simulate.step_jit(*args)[0]
    finally:
        executables.enable(None)
    assert path.stat().st_size > 1000
    np.testing.assert_array_equal(z1, eqx.filter_jit(jw.simulate.step)(*args)[0])


def test_the_key_follows_every_static_value_and_no_array_value():
    cfg = load(ROOT / "configs" / "simplest.toml")
    m, z, p, s = cfg.model, cfg.initial, cfg.params, cfg.solver
    k = executables.key("f", (m, z, p, s))
    assert executables.key("f", (m, z + 1.0, jax.tree.map(lambda v: v + 0.001, p), s)) == k  # data
    assert executables.key("f", (m, z, p, s.replace(rtol=1e-9))) != k  # a static field
    assert executables.key("g", (m, z, p, s)) != k  # another function
    assert executables.key("f", (m, z.astype(jnp.float32), p, s)) != k  # a dtype
    assert executables.key("f", (m, z[:-1], p, s)) != k  # a shape


def _scaled(c, x):
    return c * x


def test_a_closure_is_keyed_by_what_it_holds():
    # the biped's stick figures are closures of one function over its modes' names
    from jaxwalk.models.knees_feet import MODES_U, ORDER, _skeleton

    assert executables.key("f", (_skeleton(ORDER),)) != executables.key("f", (_skeleton(MODES_U),))
    assert executables.key("f", (_skeleton(ORDER),)) == executables.key("f", (_skeleton(ORDER),))
    two, three = functools.partial(np.multiply, 2.0), functools.partial(np.multiply, 3.0)
    assert executables.key("f", (two,)) != executables.key("f", (three,)) and executables.key("f", (two,))
    # an array held by a partial or a closure is a constant of the program: its values count
    a, b = functools.partial(np.multiply, np.array([1.0, 2.0])), functools.partial(np.multiply, np.array([1.0, 3.0]))
    assert executables.key("f", (a,)) != executables.key("f", (b,))


class _Foreign(eqx.Module):  # defined outside jaxwalk: its code is not in the key
    c: float = eqx.field(static=True, default=1.0)


def test_what_the_key_cannot_vouch_for_is_not_cached():
    # a class or function from a user's file (here, this test module): its source
    # is not hashed, so the call is eqx.filter_jit's, never a stored program
    assert executables.key("f", (_Foreign(),)) is None
    assert executables.key("f", (_scaled,)) is None
    assert executables.key("f", (object(),)) is None
    wheel = jw.models.get(str(ROOT / "docs" / "recipes" / "rimless_wheel.py"))  # a model given by path
    assert executables.key("f", (wheel.MODEL,)) is None


def test_the_least_recently_used_executables_go_once_the_folder_is_full(tmp_path):
    for age, name in enumerate("abcd"):
        (tmp_path / f"{name}.exe").write_bytes(b"x" * 100)
        os.utime(tmp_path / f"{name}.exe", (1000.0 + age, 1000.0 + age))
    (tmp_path / "notes.txt").write_bytes(b"y" * 1000)  # not an executable: neither counted nor removed
    executables._evict(tmp_path, keep=tmp_path / "a.exe", limit=250)
    # 400 bytes: b and c, the oldest but the one just saved, go; 200 are left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.exe", "d.exe", "notes.txt"]
    executables._evict(tmp_path, keep=tmp_path / "d.exe", limit=250)  # within the limit: nothing goes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.exe", "d.exe", "notes.txt"]
