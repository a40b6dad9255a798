"""Batched stepping and basin maps: outcomes, bitwise reproducibility (chunking,
devices, resumption), the `jaxwalk basin` command and its config."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TIGHT, finish, gait, processes

import jaxwalk as jw
from jaxwalk.batch import OUTCOME, run_batch
from jaxwalk.cli import main
from jaxwalk.config import ConfigError, load

ROOT = Path(__file__).resolve().parents[1]
BATCH = 8  # one compiled shape for the whole file (the CLI config uses it too)
FIELDS = ("outcome", "survived", "failed_step", "z")

CONFIG = f"""
base = "{ROOT / 'configs' / 'compass.toml'}"
[solver]
rtol = 1e-12
atol = 1e-13
[basin]
steps = 12
tol = 1e-4
chunk = 20
batch = {BATCH}
[[basin.slices]]
coords = ["th_st", "thd_st"]
resolution = [7, 5]
half_widths = [0.1, 0.6]
[basin.survival]
radii = [0.01, 0.3]
samples = 8
scale = {{ th_st = 0.1, thd_st = 0.5, thd_sw = 1.0 }}
seed = 1
"""


def _mixed(n=24, seed=0):
    """The compass fixed point and ``n`` states around it, some converging, some falling."""
    m, p, g = gait("compass")
    rng = np.random.default_rng(seed)
    zs = np.asarray(g.z) + rng.uniform(-1, 1, (n, 3)) * np.array([0.05, 0.4, 0.4])
    return m, p, np.asarray(g.z), zs


def _equal(a, b):
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FIELDS)


def test_fixed_point_converges_far_state_falls_at_step_one_nan_is_nonfinite():
    m, p, z_star, _ = _mixed()
    zs = np.stack([z_star, z_star * [1, 0, 1] + [0, 0.2, 0], z_star + 0.02, z_star * np.nan])
    r = run_batch(m.MODEL, zs, p, TIGHT, 12, z_star, 1e-4, batch=BATCH)
    assert r.outcome[0] == OUTCOME["converged"] and r.survived[0] == 12 and r.failed_step[0] == -1
    assert r.outcome[1] == OUTCOME["fall"] and r.survived[1] == 0 and r.failed_step[1] == 1
    np.testing.assert_array_equal(r.z[1], zs[1])  # a failed lane keeps its last state
    assert r.outcome[3] == OUTCOME["nonfinite"] and r.failed_step[3] == 1
    # one step from a perturbed state: alive, but not yet at the gait
    r1 = run_batch(m.MODEL, zs[2:3], p, TIGHT, 1, z_star, 1e-4, batch=BATCH)
    assert r1.outcome[0] == OUTCOME["not_converged"] and r1.survived[0] == 1


def test_batched_walks_equal_jaxwalk_step_bitwise_batched_and_to_ulps_unbatched():
    m, p, z_star, zs = _mixed(8)
    K = 6
    r = run_batch(m.MODEL, zs, p, TIGHT, K, z_star, 1e-4, chunk=8, batch=BATCH)
    vstep = jax.jit(jax.vmap(lambda z: jw.step(m.MODEL, z, p, TIGHT)))
    z, alive, survived = jnp.asarray(zs), np.ones(8, bool), np.zeros(8, int)
    for _ in range(K):  # the public step, batched: fallen lanes keep their state
        z1, info = vstep(z)
        ok = np.asarray(info.status) == 0
        z = jnp.where((alive & ok)[:, None], z1, z)
        survived += alive & ok
        alive &= ok
    np.testing.assert_array_equal(r.z, np.asarray(z))
    np.testing.assert_array_equal(r.survived, survived)
    assert 0 < alive.sum() < 8
    for i in range(8):  # one state at a time: same outcome and steps, states to a few ulps
        z, k, status = jnp.asarray(zs[i]), 0, 0
        while k < K:
            z1, info = jw.simulate.step_jit(m.MODEL, z, p, TIGHT)
            status = int(info.status)
            if status:
                break
            z, k = z1, k + 1
        assert r.survived[i] == k and (r.failed_step[i] == -1) == (status == 0)
        if status:
            assert r.outcome[i] == OUTCOME[jw.STATUSES[status]]
        np.testing.assert_allclose(r.z[i], np.asarray(z), rtol=0, atol=1e-12)


def test_results_are_bitwise_equal_for_other_chunk_sizes_and_rounds():
    """Chunks of 30 and of 7 states (other lanes share each batch call). The
    compiled batch shape itself differs in the two-device test (4 lanes a device)."""
    m, p, z_star, zs = _mixed(30, seed=3)
    a = run_batch(m.MODEL, zs, p, TIGHT, 10, z_star, 1e-4, chunk=30, batch=BATCH, rounds=4)
    b = run_batch(m.MODEL, zs, p, TIGHT, 10, z_star, 1e-4, chunk=7, batch=BATCH, rounds=3)
    assert len(set(a.outcome.tolist())) > 1
    assert _equal(a, b)


def test_stop_near_ends_converging_lanes_early_and_they_stay_near():
    m, p, z_star, zs = _mixed(24, seed=5)
    K, tol = 30, 1e-4
    full = run_batch(m.MODEL, zs, p, TIGHT, K, z_star, tol, chunk=24, batch=BATCH)
    early = run_batch(m.MODEL, zs, p, TIGHT, K, z_star, tol, chunk=24, batch=BATCH, stop_near=True)
    conv = early.outcome == OUTCOME["converged"]
    assert 0 < conv.sum() < 24
    np.testing.assert_array_equal(early.outcome, full.outcome)  # same verdict, fewer steps
    assert np.all((early.survived[conv] > 0) & (early.survived[conv] < K))
    assert np.all(np.max(np.abs(early.z[conv] - z_star), axis=1) < tol)
    for f in FIELDS:  # lanes that fell are untouched
        np.testing.assert_array_equal(getattr(early, f)[~conv], getattr(full, f)[~conv])
    # K more steps from where they stopped: still within tol of the gait
    more = run_batch(m.MODEL, early.z[conv], p, TIGHT, K, z_star, tol, batch=BATCH)
    assert np.all(more.outcome == OUTCOME["converged"])


def test_two_devices_give_the_same_bits_as_one(tmp_path):
    m, p, z_star, zs = _mixed(20, seed=4)
    one = run_batch(m.MODEL, zs, p, TIGHT, 10, z_star, 1e-4, chunk=20, batch=BATCH)
    np.savez(tmp_path / "in.npz", zs=zs, z_star=z_star)
    script = f"""
import jax, numpy as np, jaxwalk as jw
from jaxwalk.models import compass
from jaxwalk.batch import run_batch
assert len(jax.local_devices()) == 2
d = np.load({str(tmp_path / 'in.npz')!r})
r = run_batch(compass.MODEL, d["zs"], compass.Params(), jw.Solver(rtol=1e-12, atol=1e-13), 10,
              d["z_star"], 1e-4, chunk=20, batch={BATCH})
np.savez({str(tmp_path / 'out.npz')!r}, **{{f: getattr(r, f) for f in {FIELDS!r}}})
"""
    # the same XLA settings as this process (conftest asks for the elemental emitter;
    # the fusion emitters round differently), with two host devices
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2".strip()
    env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
    subprocess.run([sys.executable, "-c", script], check=True, env=env, cwd=ROOT, timeout=300)
    two = np.load(tmp_path / "out.npz")
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(one, f), two[f])


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("basin")
    (d / "basin.toml").write_text(CONFIG)
    assert main(["basin", str(d / "basin.toml"), "--out", str(d / "full")]) == 0
    return d


def _arrays(out):
    with np.load(out / "basin.npz") as f:
        return {k: f[k] for k in f.files}


def test_cli_writes_summary_arrays_and_pictures(cli_run):
    out = cli_run / "full"
    s = json.loads((out / "summary.json").read_text())
    n = 7 * 5 + 2 * 8
    assert s["n"] == n and sum(s["outcomes"].values()) == n
    assert s["fraction_converged"] == s["outcomes"]["converged"] / n
    assert s["outcomes"]["converged"] > 0 and s["outcomes"]["fall"] > 0
    (sl,) = s["slices"]
    assert sl["coords"] == ["th_st", "thd_st"] and sl["n"] == 35 and len(sl["ci95"]) == 2
    small, large = s["survival"]["radii"]
    assert small["n"] == 8 and small["fraction_converged"] >= large["fraction_converged"]
    assert small["ci95"][0] <= small["fraction_converged"] <= small["ci95"][1]
    assert s["fixed_point"]["spectral_radius"] < 1
    a = _arrays(out)
    assert a["states"].shape == (n, 3) and a["outcome"].shape == (n,)
    assert list(a["outcome_names"][a["outcome"][a["survived"] < 12]]) == ["fall"] * int((a["survived"] < 12).sum())
    np.testing.assert_array_equal(a["states"][:35, 2], np.full(35, a["z_star"][2]))  # slice: thd_sw held
    assert np.all(np.abs(a["states"][35:43] - a["z_star"]) <= 0.01 * np.array([0.1, 0.5, 1.0]))
    for f in s["files"]:
        assert (out / f).stat().st_size > 1000


def test_centred_on_initial_it_walks_the_same_states_without_solving_for_a_gait(cli_run, monkeypatch):
    """center = "initial" with [initial] the gait the full run found: the same states
    and outcomes, bitwise, and no Newton (so no eigenvalues to report)."""
    import jaxwalk.analysis.fixedpoint as fp

    def no(*a, **k):
        raise AssertionError("center = initial must not run Newton")

    monkeypatch.setattr(fp, "find_gait", no)
    full = json.loads((cli_run / "full" / "summary.json").read_text())
    z = dict(zip(full["coordinates"], full["fixed_point"]["state"]))
    cfg = cli_run / "initial.toml"
    cfg.write_text(CONFIG.replace("[basin]\n", '[basin]\ncenter = "initial"\n') + "[initial]\n" + "".join(f"{k} = {v!r}\n" for k, v in z.items()))
    assert main(["basin", str(cfg), "--out", str(cli_run / "initial"), "--quiet"]) == 0
    s = json.loads((cli_run / "initial" / "summary.json").read_text())
    assert s["status"] == "initial" and s["center"] == "initial" and s["fixed_point"]["spectral_radius"] is None
    assert s["outcomes"] == full["outcomes"]
    a, ref = _arrays(cli_run / "initial"), _arrays(cli_run / "full")
    for k in ("states", "outcome", "survived", "failed_step", "final_state", "z_star"):
        np.testing.assert_array_equal(a[k], ref[k])


def test_interrupted_and_resumed_run_ends_with_the_same_arrays(cli_run):
    cfg, ref = str(cli_run / "basin.toml"), _arrays(cli_run / "full")
    out = cli_run / "resumed"
    assert main(["basin", cfg, "--out", str(out), "--max-chunks", "1"]) == 0
    assert not (out / "summary.json").exists() and len(list((out / "chunks").glob("chunk_*.npz"))) == 1
    (out / "chunks" / ".chunk_000001.npz.999.tmp").write_bytes(b"killed mid-write")
    assert main(["basin", cfg, "--out", str(out)]) == 0
    got = _arrays(out)
    assert all(np.array_equal(ref[k], got[k]) for k in ref)
    # lose chunks of a finished run: the rerun recomputes exactly those
    for i in (0, 2):
        (out / "chunks" / f"chunk_{i:06d}.npz").unlink()
    assert main(["basin", cfg, "--out", str(out)]) == 0
    got = _arrays(out)
    assert all(np.array_equal(ref[k], got[k]) for k in ref)


def test_a_run_split_into_parts_ends_with_the_same_arrays(cli_run, capsys):
    cfg, ref = str(cli_run / "basin.toml"), _arrays(cli_run / "full")
    out = cli_run / "parts"
    assert main(["basin", cfg, "--out", str(out), "--part", "1/2"]) == 0  # chunk 1 of 0, 1, 2
    assert sorted(f.name for f in (out / "chunks").glob("chunk_*.npz")) == ["chunk_000001.npz"]
    assert "chunks left" in capsys.readouterr().out
    assert main(["basin", cfg, "--out", str(out), "--part", "0/2"]) == 0  # the last part writes
    s = json.loads((out / "summary.json").read_text())
    assert s["chunks_run"] == 2
    got = _arrays(out)
    assert all(np.array_equal(ref[k], got[k]) for k in ref)
    assert main(["basin", cfg, "--out", str(out), "--part", "2/2"]) == 2
    assert "--part: expected K/P" in capsys.readouterr().err


@pytest.fixture(scope="module")
def caches(tmp_path_factory):
    """The compiled programs of each process of the two-process runs, kept between them."""
    return tmp_path_factory.mktemp("caches")


def _chunks(out) -> list[str]:
    return sorted(f.name for f in (out / "chunks").glob("chunk_*.npz"))


def test_two_processes_give_the_arrays_of_one(cli_run, caches, tmp_path):
    """Two processes of one jax.distributed job on localhost, the chunks cut to 4
    states (13 chunks: 7 to process 0, 6 to process 1; a chunk's size changes no
    bit): process 1 leaves its chunks, process 0 waits for them and writes basin.npz,
    bitwise that of the one-process run. Newton's gait is the reference run's, found
    in chunks/gait as a resumed run finds it (the processes compile only the batch
    program; a gait of their own would change the states' hash and be refused)."""
    cfg, ref, out = str(cli_run / "basin.toml"), _arrays(cli_run / "full"), tmp_path / "two"
    shutil.copytree(cli_run / "full" / "chunks" / "gait", out / "chunks" / "gait")
    procs = processes(["basin", cfg, "--out", out, "--set", "basin.chunk=4"], 2, tmp_path, caches)
    assert finish(procs, timeout=600) == [0, 0], [(tmp_path / f"p{k}.err").read_text()[-2000:] for k in (0, 1)]
    assert "process 1 of 2 is done; process 0 writes the outputs" in (tmp_path / "p1.out").read_text()
    assert _chunks(out) == [f"chunk_{i:06d}.npz" for i in range(13)]
    got = _arrays(out)
    assert all(np.array_equal(ref[k], got[k]) for k in ref)
    assert json.loads((out / "summary.json").read_text())["chunks_run"] == 7  # process 0's own


def test_a_process_killed_mid_run_loses_nothing(cli_run, caches, tmp_path):
    """235 states in 59 chunks of 4, two processes; process 0, which runs the
    coordinator, is killed once a first chunk is on disk. Process 1 is ended by
    JAX's runtime, by itself (non-zero exit, no outputs), and the chunks written stay:
    a rerun, here one process, runs only the missing ones and ends with the arrays
    of an uninterrupted run, bitwise."""
    cfg = str(cli_run / "basin.toml")
    sets = ["--set", "basin.chunk=4", "--set", "basin.survival.samples=100"]
    assert main(["basin", cfg, "--out", str(tmp_path / "ref"), *sets, "--quiet"]) == 0
    ref, out = _arrays(tmp_path / "ref"), tmp_path / "killed"
    shutil.copytree(tmp_path / "ref" / "chunks" / "gait", out / "chunks" / "gait")
    procs = processes(["basin", cfg, "--out", out, *sets], 2, tmp_path, caches)
    try:
        deadline = time.monotonic() + 600
        while not _chunks(out) and procs[0].poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        procs[0].kill()
        assert finish(procs[1:], timeout=120)[0] != 0  # ended by itself, well before the timeout
    finally:
        finish(procs, timeout=60)
    kept = _chunks(out)
    assert 0 < len(kept) < 59 and not (out / "basin.npz").exists(), kept  # mid-run: some done, some not
    assert main(["basin", cfg, "--out", str(out), *sets, "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["chunks_run"] == 59 - len(kept)
    got = _arrays(out)
    assert all(np.array_equal(ref[k], got[k]) for k in ref)


@pytest.mark.parametrize("flags, message", [
    (["--distributed", "--part", "0/2"], "--part: not with --distributed"),
    (["--coordinator", "127.0.0.1:1234", "--num-processes", "2", "--process-id", "2"],
     "--process-id: must be in [0, 1] for --num-processes 2, got 2"),
    (["--coordinator", "127.0.0.1:1234", "--num-processes", "2", "--process-id", "-1"], "--process-id: must be in"),
    (["--coordinator", "127.0.0.1:1234", "--num-processes", "0", "--process-id", "0"], "--num-processes: must be in"),
    (["--coordinator", "127.0.0.1:1234", "--num-processes", "2"], "missing --process-id"),
    (["--coordinator", "localhost", "--num-processes", "2", "--process-id", "1"], "--coordinator: expected HOST:PORT"),
    (["--distributed", "--process-id", "1"], "--process-id: not with --distributed"),
    (["--distributed", "--max-chunks", "2"], "--max-chunks: not with --distributed"),
    (["--connect-timeout", "5"], "--connect-timeout: only with --distributed or --coordinator"),
    (["--distributed", "--connect-timeout", "0"], "--connect-timeout: must be in (0.0"),
])
def test_process_flags_that_do_not_fit_exit_2_with_one_line_before_jax(cli_run, tmp_path, capsys, flags, message):
    assert main(["basin", str(cli_run / "basin.toml"), "--out", str(tmp_path / "o"), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("flags, code, message", [
    # a process > 0 whose coordinator never answers (nothing listens at the port)
    (["--num-processes", "2", "--process-id", "1", "--connect-timeout", "2"], 1, "nothing answered in 2 s"),
    # process 0 at an address that is not its machine's
    (["--num-processes", "2", "--process-id", "0", "--coordinator", "192.0.2.1:{port}"], 1,
     "process 0 cannot listen there"),
    # --distributed outside any cluster JAX detects
    (["--distributed", "--connect-timeout", "2"], 2, "--distributed: jax.distributed found no cluster"),
])
def test_an_unreachable_coordinator_is_one_line_and_a_bounded_wait(cli_run, tmp_path, flags, code, message):
    """One line and a non-zero exit after at most --connect-timeout seconds of trying
    (the subprocess's own timeout, 120 s, would fail a hang); 192.0.2.1 is an address
    reserved for documentation (RFC 5737), no machine's."""
    from conftest import free_port

    port = free_port()
    flags = [f.format(port=port) for f in flags]
    if "--coordinator" not in flags and "--distributed" not in flags:
        flags += ["--coordinator", f"127.0.0.1:{port}"]
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SLURM_", "OMPI_", "PMI_"))}
    r = subprocess.run([sys.executable, "-m", "jaxwalk.cli", "basin", str(cli_run / "basin.toml"), "--out",
                        str(tmp_path / "o"), "--quiet", *flags], capture_output=True, text=True, timeout=120,
                       env={**env, "JAX_PLATFORMS": "cpu"})
    lines = r.stderr.strip().splitlines()
    assert r.returncode == code and len(lines) == 1 and message in lines[0], r.stderr[-2000:]


def test_resuming_with_a_changed_config_is_refused(cli_run, capsys):
    out = cli_run / "changed"
    shutil.copytree(cli_run / "full" / "chunks", out / "chunks")
    assert main(["basin", str(cli_run / "basin.toml"), "--out", str(out), "--set", "basin.tol=1e-3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "another config" in err


@pytest.mark.parametrize("key, value, message", [
    ("basin.steps", "0", "basin.steps: must be in [1"),
    ("basin.tol", "'small'", "basin.tol: expected a number"),
    ("basin.batch", "1", "basin.batch: must be in [2"),
    ("basin.stop_near", "1", "basin.stop_near: expected true or false"),
    ("basin.center", "'z'", "basin.center: must be one of gait, initial"),
    ("basin.colour", "1", "basin.colour: unknown key"),
    ("basin.slices", '[{coords = ["th_st", "knee"], resolution = 5, half_widths = [0.1, 0.1]}]',
     "basin.slices[0].coords: expected 2 different section coordinates"),
    ("basin.slices", '[{coords = ["th_st", "thd_st"], resolution = 5, half_widths = [0.1, -1]}]',
     "basin.slices[0].half_widths[1]: must be in (0.0"),
    ("basin.slices", '[{coords = ["th_st", "thd_st"], resolution = [5, 4], half_widths = [0.1, 0.1]}]',
     "basin.slices[0].resolution: must be odd, so that the fixed point is a grid point"),
    ("basin.survival.distribution", "'normal'", "basin.survival.distribution: must be one of ball"),
    ("basin.survival.scale.knee", "1.0", "basin.survival.scale.knee: unknown key"),
    ("basin.survival.radii", "[]", "basin.survival.radii: expected a non-empty list"),
])
def test_a_bad_basin_field_exits_2_with_one_line_naming_it(tmp_path, capsys, key, value, message):
    (tmp_path / "b.toml").write_text(CONFIG)
    assert main(["basin", str(tmp_path / "b.toml"), "--out", str(tmp_path), "--set", f"{key}={value}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_base_config_is_read_first_and_overridden_key_by_key(tmp_path):
    (tmp_path / "top.toml").write_text(f'base = "{ROOT / "configs" / "compass.toml"}"\n[params]\nslope = 0.04\n')
    cfg = load(tmp_path / "top.toml")
    assert cfg.raw["params"]["slope"] == 0.04 and cfg.raw["params"]["hip_mass"] == 10.0
    assert cfg.settings["simulate"]["steps"] == 10
    (tmp_path / "bad.toml").write_text('base = "missing.toml"\n')
    with pytest.raises(ConfigError, match="base: 'missing.toml'"):
        load(tmp_path / "bad.toml")
    (tmp_path / "loop.toml").write_text('base = "loop.toml"\n')
    with pytest.raises(ConfigError, match="includes itself"):
        load(tmp_path / "loop.toml")


def test_shipped_basin_configs_are_valid():
    """Both at the sizes issue 5 asks for: a 100 x 100 slice, 10,000 samples."""
    from jaxwalk.studies.basin import spec

    assert spec(load(ROOT / "configs" / "basin_compass.toml")).slices[0].resolution == (101, 101)
    sp = spec(load(ROOT / "configs" / "basin_paper.toml"))
    assert sp.slices[0].resolution == (101, 101) and sp.survival.samples * len(sp.survival.radii) >= 10_000
    assert sp.stop_near and len(sp.survival.scale) == 7


@pytest.mark.parametrize("name", ["compass", "kneed", "simplest", "knees_feet"])
def test_every_model_keys_the_batch_runner_cache(name):
    """batch_runner is cached on (model, solver, devices): a model holding an
    unhashable field (the biped's measures once held a dict) could not be basined,
    and one hashed by identity would compile again for every equal copy. A copy of
    the model, another object equal field by field, and a new equal Solver find the
    program already built."""
    import copy

    from jaxwalk.batch import batch_runner
    from jaxwalk.models import get

    model = get(name).MODEL
    twin = copy.copy(model)
    assert twin is not model and twin == model and hash(twin) == hash(model)
    f, sharding = batch_runner(model, jw.Solver(), (jax.devices()[0],))
    again, _ = batch_runner(twin, jw.Solver(), (jax.devices()[0],))
    assert callable(f) and again is f
