"""A new user's bad inputs, run through the real command line, one process each:
exit code, what stderr says (its lines), seconds. Writes ``bad_inputs.md`` beside
this file (the committed table of inputs and outcomes). Each runs in a scratch
folder holding the repository's ``configs`` (a link), with relative paths, so that
what the table quotes holds no path of the machine it was made on.

    python experiments/first_hour/bad_inputs.py [--quick]

``--quick`` leaves out the cases that compile a step map (no gait, warnings).
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).parent
C = "configs/compass.toml"  # relative to the scratch folder, which links the repository's configs
BASIN = "configs/basin_compass.toml"
SEARCH = "configs/search_compass.toml"
OPT = "configs/optimize_stable.toml"
GOOD = (ROOT / "configs" / "compass.toml").read_text()


def _edit(text, old, new):
    assert old in text, old
    return text.replace(old, new)


# (label, argv with CFG for the written config, config text or None, compiles?)
FILES = [
    ("empty file", "", False), ("binary garbage", "\x00\x01\x02\xff", False), ("TOML syntax error", "model = ", False),
    ("BOM before a valid config (read, not refused)", "\ufeff" + GOOD, False),
    ("duplicate key", 'model = "compass"\nmodel = "kneed"\n', False), ("BOM before a bad config", "\ufeffmodel = \"hexapod\"\n", False),
    ("unknown model", 'model = "hexapod"\n', False), ("model not a string", "model = 3\n", False),
    ("no model", "[params]\nslope = 0.05\n", False), ("unknown top key", "colour = 1\n" + GOOD, False),
    ("unknown params key", _edit(GOOD, "g = 9.81", "g = 9.81\nknee = 1"), False),
    ("string for a number", _edit(GOOD, "hip_mass = 10.0", 'hip_mass = "ten"'), False),
    ("bool for a number", _edit(GOOD, "hip_mass = 10.0", "hip_mass = true"), False),
    ("negative mass", _edit(GOOD, "leg_mass = 5.0", "leg_mass = -5.0"), False),
    ("zero length", _edit(GOOD, "a = 0.5", "a = 0.0"), False),
    ("nan parameter", _edit(GOOD, "g = 9.81", "g = nan"), False),
    ("inf parameter", _edit(GOOD, "g = 9.81", "g = inf"), False),
    ("slope out of range", _edit(GOOD, "slope = 0.05235987755982988", "slope = 2.0"), False),
    ("hip_mass = 1e308", _edit(GOOD, "hip_mass = 10.0", "hip_mass = 1e308"), False),
    ("leg_mass = 1e-300", _edit(GOOD, "leg_mass = 5.0", "leg_mass = 1e-300"), False),
    ("a = b = 1e-9", _edit(_edit(GOOD, "a = 0.5", "a = 1e-9"), "b = 0.5", "b = 1e-9"), False),
    ("g = 1e6", _edit(GOOD, "g = 9.81", "g = 1e6"), False),
    ("initial angle 100 rad", _edit(GOOD, "th_st = 0.32", "th_st = 100.0"), False),
    ("initial rate 1e6 rad/s", _edit(GOOD, "thd_st = 1.5", "thd_st = 1e6"), False),
    ("initial missing a coordinate", _edit(GOOD, "thd_sw = 1.8", ""), False),
    ("initial unknown coordinate", _edit(GOOD, "thd_sw = 1.8", "thd_sw = 1.8\nknee = 0"), False),
    ("params not a table", 'model = "compass"\nparams = 3\n', False),
    ("solver method unknown", GOOD + "[solver]\nmethod = 'rk4'\n", False),
    ("solver rtol 0", GOOD + "[solver]\nrtol = 0.0\n", False),
    ("solver rtol 1", GOOD + "[solver]\nrtol = 1.0\n", False),
    ("solver max_steps 0", GOOD + "[solver]\nmax_steps = 0\n", False),
    ("solver max_steps float", GOOD + "[solver]\nmax_steps = 1.5\n", False),
    ("simulate steps 0", _edit(GOOD, "steps = 10", "steps = 0"), False),
    ("simulate steps 1e9", _edit(GOOD, "steps = 10", "steps = 1000000000"), False),
    ("fixedpoint tol -1", GOOD + "[fixedpoint]\ntol = -1.0\n", False),
    ("fixedpoint max_iter 0", GOOD + "[fixedpoint]\nmax_iter = 0\n", False),
    ("start unknown domain", GOOD + "[start]\ndomain = 'air'\nstate = [0, 0, 0, 0]\n", False),
    ("start wrong length", GOOD + "[start]\ndomain = 'ss'\nstate = [0, 0]\n", False),
    ("start not numbers", GOOD + "[start]\ndomain = 'ss'\nstate = [0, 0, 'x', 0]\n", False),
    ("start angle 10 rad", GOOD + "[start]\ndomain = 'ss'\nstate = [10.0, 0, 0, 0]\n", False),
    ("options unknown", GOOD + "[options]\nturbo = true\n", False),
    ("base missing file", 'base = "nope.toml"\n', False), ("base not a string", "base = 3\n", False),
    ("base includes itself", 'base = "case.toml"\n', False),
    ("description not a string", 'model = "compass"\ndescription = 1\n', False),
]
ARGS = [
    ("--set without =", ["simulate", C, "--set", "params.slope"]),
    ("--set empty key", ["simulate", C, "--set", "=1"]),
    ("--set bad key", ["simulate", C, "--set", "params..slope=1"]),
    ("--set below a number", ["simulate", C, "--set", "params.slope.x=1"]),
    ("--set string for a number", ["simulate", C, "--set", "params.slope=abc"]),
    ("--set unknown field", ["simulate", C, "--set", "params.nope=1"]),
    ("--set out of range", ["simulate", C, "--set", "params.hip_mass=-1"]),
    ("--set base=nope.toml", ["simulate", C, "--set", "base=nope.toml"]),
    ("--set initial angle", ["simulate", C, "--set", "initial.th_st=100"]),
    ("--steps 0", ["simulate", C, "--steps", "0"]),
    ("--steps 100000000", ["simulate", C, "--steps", "100000000"]),
    ("--steps not a number", ["simulate", C, "--steps", "many"]),
    ("unknown flag", ["fixedpoint", C, "--nope"]),
    ("unknown command", ["walk", C]),
    ("no command", []),
    ("missing config", ["simulate"]),
    ("config not found", ["simulate", "nope.toml"]),
    ("config is a folder", ["simulate", "configs"]),
    ("--out an existing file", ["simulate", C, "--out", "FILE"]),
    ("--out below a file", ["simulate", C, "--out", "FILE/x"]),
    ("--out /dev/null/x", ["simulate", C, "--out", "/dev/null/x"]),
    ("--out /proc/x", ["simulate", C, "--out", "/proc/jaxwalk-x"]),
    ("params unknown model", ["params", "hexapod"]),
    ("continue unknown param", ["continue", C, "--param", "knee", "--from", "0", "--to", "1"]),
    ("continue from = to", ["continue", C, "--param", "slope", "--from", "0.05", "--to", "0.05"]),
    ("continue out of range", ["continue", C, "--param", "slope", "--from", "0.05", "--to", "3"]),
    ("continue --points 1", ["continue", C, "--param", "slope", "--from", "0.05", "--to", "0.06", "--points", "1"]),
    ("continue without --param", ["continue", C, "--from", "0", "--to", "1"]),
    ("reproduce a compass config", ["reproduce", C]),
    ("reproduce --points 0", ["reproduce", "--points", "0"]),
    ("basin without [basin]", ["basin", C]),
    ("basin steps 0", ["basin", BASIN, "--set", "basin.steps=0"]),
    ("basin tol 'small'", ["basin", BASIN, "--set", "basin.tol='small'"]),
    ("basin batch 1", ["basin", BASIN, "--set", "basin.batch=1"]),
    ("basin unknown key", ["basin", BASIN, "--set", "basin.colour=1"]),
    ("basin even resolution", ["basin", BASIN, "--set",
                               "basin.slices=[{coords=['th_st','thd_st'],resolution=100,half_widths=[0.1,0.1]}]"]),
    ("basin slice unknown coordinate", ["basin", BASIN, "--set",
                                        "basin.slices=[{coords=['th_st','knee'],resolution=5,half_widths=[0.1,0.1]}]"]),
    ("basin survival empty radii", ["basin", BASIN, "--set", "basin.survival.radii=[]"]),
    ("basin --part 2/2", ["basin", BASIN, "--part", "2/2"]),
    ("basin --part x", ["basin", BASIN, "--part", "x"]),
    ("basin --max-chunks 0", ["basin", BASIN, "--max-chunks", "0"]),
    ("search without [search]", ["search", C]),
    ("search two grids", ["search", SEARCH, "--set", "search.sample={n=3}"]),
    ("search tol -1", ["search", SEARCH, "--set", "search.tol=-1"]),
    ("search grid unknown field", ["search", SEARCH, "--set", "search.grid.knee=[0,1,3]"]),
    ("search grid out of range", ["search", SEARCH, "--set", "search.grid.slope=[0,3,5]"]),
    ("search --part 5/2", ["search", SEARCH, "--part", "5/2"]),
    ("optimize without [optimize]", ["optimize", C]),
    ("optimize tune unknown", ["optimize", OPT, "--set", "optimize.tune.knee=[0,1]"]),
    ("optimize unknown optimiser", ["optimize", OPT, "--set", "optimize.optimizer='sgdx'"]),
    ("optimize --verify-steps -1", ["optimize", OPT, "--verify-steps", "-1"]),
]
# The slow ones: they compile a step map (no gait; a warning).
SLOW = [
    ("fixedpoint with no gait (flat ground)", ["fixedpoint", C, "--set", "params.slope=0"]),
    ("continue uphill (no gait anywhere)", ["continue", C, "--param", "slope", "--from", "-0.05", "--to", "-0.04",
                                            "--points", "3"]),
    ("basin steps too few for tol", ["basin", BASIN, "--set", "basin.steps=20", "--set", "basin.slices=[]",
                                     "--set", "basin.survival.radii=[0.1]", "--set", "basin.survival.samples=16",
                                     "--set", "basin.chunk=16", "--set", "basin.batch=16"]),
    ("basin with no gait", ["basin", BASIN, "--set", "params.slope=0"]),
]


def run(argv, d: Path) -> dict:
    argv = [a.replace("FILE", "file") for a in argv]
    if "--out" not in argv and argv and argv[0] != "params" and len(argv) > 1:
        argv += ["--out", "out"]
    t = time.time()
    r = subprocess.run([sys.executable, "-m", "jaxwalk.cli", *argv], capture_output=True, text=True, cwd=d,
                       timeout=900, env={**os.environ, "JAXWALK_CACHE": str(d / "cache")})
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    lines = [ln for ln in err if ln.startswith("jaxwalk: ")]
    return {"code": r.returncode, "seconds": time.time() - t, "lines": len(lines), "other": len(err) - len(lines),
            "text": lines[0] if lines else (r.stdout.strip().splitlines() or [""])[-1],
            "traceback": "Traceback" in r.stderr}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "file").write_text("")
        (d / "configs").symlink_to(ROOT / "configs")
        for label, text, _ in FILES:
            (d / "case.toml").write_bytes(text.encode("utf-8", "surrogateescape") if "\xff" not in text else
                                          b"\x00\x01\x02\xff")
            rows.append((label, "simulate case.toml", run(["simulate", "case.toml"], d)))
        for label, argv in ARGS + ([] if a.quick else SLOW):
            rows.append((label, " ".join(argv), run(argv, d)))
            shutil.rmtree(d / "out", ignore_errors=True)
    lines = ["# Bad inputs: what the command line answers", "",
             f"{len(rows)} cases, one process each (`python experiments/first_hour/bad_inputs.py`); "
             "`lines`: lines on stderr starting `jaxwalk:`, `other`: any other stderr lines.", "",
             "| case | input | exit | lines | other | s | what it says |", "|---|---|---|---|---|---|---|"]
    for label, shown, r in rows:
        text = r["text"].replace("|", "\\|")
        lines.append(f"| {label} | `{shown}` | {r['code']} | {r['lines']} | {r['other']} | {r['seconds']:.2f} | {text} |")
    codes = {}
    for _, _, r in rows:
        codes[r["code"]] = codes.get(r["code"], 0) + 1
    lines += ["", f"Exit codes: {dict(sorted(codes.items()))}; tracebacks: {sum(r['traceback'] for _, _, r in rows)}; "
              f"slowest error (exit 2): {max(r['seconds'] for _, _, r in rows if r['code'] == 2):.2f} s."]
    (HERE / "bad_inputs.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[-1:]))


if __name__ == "__main__":
    main()
