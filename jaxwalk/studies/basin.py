"""Basins of attraction of a gait: 2-D slices and a sampled survival curve.

The ``[basin]`` table of a config (validated by :func:`spec`)::

    [basin]
    steps = 60          # K: steps walked from each state
    tol = 1e-6          # converged: |z_K - z*|_inf < tol (see jaxwalk.batch)
    stop_near = false   # true: a lane within tol of z* after a step is converged and stops
    center = "gait"     # z*: the gait Newton finds from [initial]; "initial": [initial] itself
                        # (the same states under another model option, whose own step may not
                        # return to it: then no lane converges, and the outcomes say how each ends)
    chunk = 1024        # states per chunk: the unit of work saved (and resumed)
    batch = 128         # lanes per batched call (a multiple of the device count)
    [[basin.slices]]    # any number: a grid over two section coordinates,
    coords = ["th_st", "thd_st"]   # the others held at the fixed point
    resolution = 101    # or [nx, ny]; odd: z* is the centre point
    half_widths = [0.1, 1.0]       # the grid spans z* +- half_widths
    [basin.survival]    # perturbations in all coordinates, by radius
    radii = [0.01, 0.03, 0.1]
    samples = 2000      # per radius
    distribution = "ball"          # ball | sphere | cube (uniform in / on it)
    scale = { th_st = 0.1 }        # per coordinate (default 1): z = z* + r scale u
    seed = 0

All states (every slice's grid, then every radius's samples, in that order) are
one array ``states (N, s)``, run in chunks by :func:`jaxwalk.batch.run_chunks`.
Each chunk's results go to ``DIR/chunks/chunk_NNNNNN.npz`` (written to a
temporary file, then ``os.replace``d) as soon as it is done, so a run killed at
any moment and restarted resumes; a chunk is a function of its own states
alone, so the final arrays are bitwise those of an uninterrupted run.
``DIR/chunks/manifest.json`` holds a hash of the config and the states: a
changed config is refused. With several processes (``jax.distributed``,
:mod:`jaxwalk.distributed`), process ``k`` of ``P`` runs chunks ``i = k mod P`` on
its local devices and process 0 writes the outputs once every chunk is on disk.
Without it, ``part=(k, P)`` does the same split between independent jobs (cores of
one machine, a job array); a chunk some other job has written meanwhile is
skipped, and the job that finds none missing writes them.
"""

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..config import Config, ConfigError, keys_of, number
from ..store import Store, atomic, hash_of, write_json
from . import Chunked, chunked

# JAX (jaxwalk.batch, jaxwalk.analysis) is imported where the work starts: spec()
# checks a [basin] table without it.

DISTRIBUTIONS = ("ball", "sphere", "cube")
# the keys of each table this module checks (docs/configs.md documents them all)
CENTERS = ("gait", "initial")
TABLES = {"basin": ("steps", "tol", "stop_near", "center", "chunk", "batch", "slices", "survival"),
          "basin.slices": ("coords", "resolution", "half_widths"),
          "basin.survival": ("radii", "samples", "distribution", "scale", "seed")}
ARRAYS = ("outcome", "survived", "failed_step", "z")  # fields of a chunk file


@dataclass(frozen=True)
class Slice:
    coords: tuple[int, int]  # indices into the section coordinates
    resolution: tuple[int, int]
    half_widths: tuple[float, float]


@dataclass(frozen=True)
class Survival:
    radii: tuple[float, ...]
    samples: int
    distribution: str
    scale: tuple[float, ...]  # (s,)
    seed: int


@dataclass(frozen=True)
class Spec:
    steps: int
    tol: float
    stop_near: bool
    center: str  # one of CENTERS
    chunk: int
    batch: int
    slices: tuple[Slice, ...]
    survival: Survival | None


# ---- validation ---------------------------------------------------------------------------

def _pair(where, v, kind, **rng):
    if kind == "int" and isinstance(v, int) and not isinstance(v, bool):
        v = [v, v]
    if not isinstance(v, list) or len(v) != 2:
        raise ConfigError(f"{where}: expected a list of 2 {'integers' if kind == 'int' else 'numbers'}, got {v!r}")
    return tuple(number(f"{where}[{i}]", x, kind, **rng) for i, x in enumerate(v))


def _slice(where, t, names) -> Slice:
    keys_of(where, t, TABLES["basin.slices"])
    for k in TABLES["basin.slices"]:
        if k not in t:
            raise ConfigError(f"{where}.{k}: missing")
    c = t["coords"]
    if not isinstance(c, list) or len(c) != 2 or c[0] == c[1] or any(x not in names for x in c):
        raise ConfigError(f"{where}.coords: expected 2 different section coordinates of {', '.join(names)}, got {c!r}")
    res = _pair(f"{where}.resolution", t["resolution"], "int", lo=3, hi=4001, open_lo=False)
    if any(n % 2 == 0 for n in res):
        raise ConfigError(f"{where}.resolution: must be odd, so that the fixed point is a grid point, got {list(res)}")
    hw = _pair(f"{where}.half_widths", t["half_widths"], "float", lo=0.0)
    return Slice((names.index(c[0]), names.index(c[1])), res, hw)


def _survival(t, names) -> Survival:
    keys_of("basin.survival", t, TABLES["basin.survival"])
    radii = t.get("radii")
    if not isinstance(radii, list) or not radii:
        raise ConfigError(f"basin.survival.radii: expected a non-empty list of positive numbers, got {radii!r}")
    radii = tuple(float(number(f"basin.survival.radii[{i}]", r, lo=0.0)) for i, r in enumerate(radii))
    samples = number("basin.survival.samples", t.get("samples", 1000), "int", lo=1, hi=10_000_000, open_lo=False)
    dist = t.get("distribution", "ball")
    if dist not in DISTRIBUTIONS:
        raise ConfigError(f"basin.survival.distribution: must be one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
    scale = t.get("scale", {})
    keys_of("basin.survival.scale", scale, names)
    scale = tuple(float(number(f"basin.survival.scale.{n}", scale.get(n, 1.0), lo=0.0)) for n in names)
    seed = number("basin.survival.seed", t.get("seed", 0), "int", lo=0, hi=2**63 - 1, open_lo=False)
    return Survival(radii, samples, dist, scale, seed)


def spec(cfg: Config) -> Spec:
    """The validated ``[basin]`` table of ``cfg`` (one-line ``ConfigError``s)."""
    if "basin" not in cfg.raw:
        raise ConfigError("basin: the config has no [basin] table")
    t = cfg.raw["basin"]
    keys_of("basin", t, TABLES["basin"])
    names = cfg.schema["section"]
    steps = number("basin.steps", t.get("steps", 50), "int", lo=1, hi=100_000, open_lo=False)
    tol = float(number("basin.tol", t.get("tol", 1e-6), lo=0.0, hi=1.0))
    stop_near = t.get("stop_near", False)
    if not isinstance(stop_near, bool):
        raise ConfigError(f"basin.stop_near: expected true or false, got {stop_near!r}")
    center = t.get("center", "gait")
    if center not in CENTERS:
        raise ConfigError(f"basin.center: must be one of {', '.join(CENTERS)}, got {center!r}")
    chunk = number("basin.chunk", t.get("chunk", 1024), "int", lo=1, hi=10_000_000, open_lo=False)
    batch = number("basin.batch", t.get("batch", 128), "int", lo=2, hi=100_000, open_lo=False)
    slices = t.get("slices", [])
    if not isinstance(slices, list):
        raise ConfigError(f"basin.slices: expected a list of tables ([[basin.slices]]), got {slices!r}")
    slices = tuple(_slice(f"basin.slices[{i}]", s, names) for i, s in enumerate(slices))
    survival = _survival(t["survival"], names) if "survival" in t else None
    if not slices and survival is None:
        raise ConfigError("basin: nothing to do (give [[basin.slices]] and/or [basin.survival])")
    return Spec(steps, tol, stop_near, center, chunk, batch, slices, survival)


# ---- the states ---------------------------------------------------------------------------

def slice_grid(sl: Slice, z_star) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(xs (nx,), ys (ny,), states (nx * ny, s))``, ``states`` in ``ij`` order
    (``states.reshape(nx, ny, s)[a, b]`` is at ``xs[a], ys[b]``)."""
    z_star = np.asarray(z_star, float)
    (i, j), (nx, ny), (hx, hy) = sl.coords, sl.resolution, sl.half_widths
    xs = z_star[i] + np.linspace(-hx, hx, nx)
    ys = z_star[j] + np.linspace(-hy, hy, ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    states = np.tile(z_star, (nx * ny, 1))
    states[:, i], states[:, j] = X.ravel(), Y.ravel()
    return xs, ys, states


def unit_samples(sv: Survival, s: int) -> np.ndarray:
    """``(samples, s)`` points uniform in the unit ball, on the unit sphere or in
    the cube ``[-1, 1]^s``; the same points serve every radius (common random
    numbers: the curve's shape is not sampling noise)."""
    rng = np.random.default_rng(sv.seed)
    if sv.distribution == "cube":
        return rng.uniform(-1.0, 1.0, (sv.samples, s))
    g = rng.standard_normal((sv.samples, s))
    u = g / np.linalg.norm(g, axis=1, keepdims=True)
    return u if sv.distribution == "sphere" else u * rng.random((sv.samples, 1)) ** (1.0 / s)


def states(sp: Spec, z_star) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """All states ``(N, s)``, their group ``(N,)`` and the group names
    (``slice_<k>`` per slice, then ``radius_<k>`` per radius)."""
    z_star = np.asarray(z_star, float)
    parts, names = [], []
    for k, sl in enumerate(sp.slices):
        parts.append(slice_grid(sl, z_star)[2])
        names.append(f"slice_{k}")
    if sp.survival is not None:
        u = unit_samples(sp.survival, z_star.shape[0]) * np.asarray(sp.survival.scale)
        for k, r in enumerate(sp.survival.radii):
            parts.append(z_star + r * u)
            names.append(f"radius_{k}")
    group = np.concatenate([np.full(len(a), g, np.int32) for g, a in enumerate(parts)])
    return np.concatenate(parts), group, names


def wilson(k: int, n: int) -> tuple[float, float]:
    """Wilson score 95 % interval of a binomial proportion ``k / n`` (scipy.stats;
    ``(0, 1)`` when ``n = 0``)."""
    if n == 0:
        return 0.0, 1.0
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
    return float(ci.low), float(ci.high)


# ---- chunk store ----------------------------------------------------------------------------

def _chunk(i: int) -> str:
    return f"chunk_{i:06d}"


def _load(store: Store, i: int):
    """Chunk ``i`` as a :class:`jaxwalk.batch.Result` (``None`` if absent or unreadable)."""
    from ..batch import Result

    d = store.load(_chunk(i))
    return None if d is None or any(k not in d for k in ARRAYS) else Result(*(d[k] for k in ARRAYS))


def _missing(store: Store, n_chunks: int) -> list[int]:
    return [i for i in range(n_chunks) if not store.has(_chunk(i))]


def _config_hash(cfg: Config, *arrays) -> str:
    """Hash of the validated config but ``basin.batch`` (which changes no result, so
    that a run may resume on another number of devices), then of ``arrays``."""
    return hash_of({**cfg.raw, "basin": {k: v for k, v in cfg.raw["basin"].items() if k != "batch"}}, *arrays)


def digest(cfg: Config, zs: np.ndarray, z_star) -> str:
    """Hash of the config (:func:`_config_hash`), the fixed point and every state."""
    return _config_hash(cfg, z_star, zs)


# ---- the run --------------------------------------------------------------------------------

class Gait(NamedTuple):
    z: np.ndarray  # (s,) the fixed point
    residual: float
    jacobian: np.ndarray | None  # (s, s) dP/dz there (None: center = "initial")
    status: str  # converged, not_converged or the failure of the step; "initial": not solved
    failure: dict | None  # where the step failed (records.failure_of)


def gait_of(cfg: Config, out: Path | None = None) -> Gait:
    """Newton from ``cfg.initial``; kept in ``out/chunks/gait`` (one chunk per hash of
    the config's other tables), so that a resumed run does not solve it again."""
    store = None if out is None else Store(Path(out) / "chunks" / "gait", "gaits by config", "basin")
    key = hash_of({k: v for k, v in cfg.raw.items() if k != "basin"})[:32]
    kept = None if store is None else store.load(key)
    if kept is not None:
        return Gait(kept["z"], float(kept["residual"]), kept["jacobian"], "converged", None)
    from ..analysis.fixedpoint import find_gait, gait_status
    from .records import failure_of

    fp = cfg.settings["fixedpoint"]
    g = find_gait(cfg.model, cfg.initial, cfg.params, cfg.solver, fp["tol"], fp["max_iter"])
    status = gait_status(g, fp["tol"])
    gait = Gait(np.asarray(g.z), float(g.residual), np.asarray(g.jacobian), status, failure_of(cfg.model, g.info))
    if store is not None and status == "converged":
        store.save(key, {"z": gait.z, "residual": np.array(gait.residual), "jacobian": gait.jacobian})
    return gait


def reach(sp: Spec, z_star) -> float:
    """The largest ``|z - z*|_inf`` of the states (slices and survival)."""
    r = [max(s.half_widths) for s in sp.slices]
    if sp.survival is not None:
        r.append(max(sp.survival.radii) * max(sp.survival.scale))
    return max(r)


def warnings_of(sp: Spec, rho: float, z_star, names=(), angles=()) -> list[str]:
    """What a scientist should know before trusting the fractions: a state that
    contracts at the gait's rate ``rho`` from the farthest perturbation is still
    outside ``tol`` after ``steps`` steps (so 'converged' is out of its reach); a
    slice wider than any walker's state (angles beyond pi/2 rad, rates beyond
    20 rad/s of the gait). ``names``/``angles``: the section's coordinates and which
    of them are angles."""
    r = reach(sp, z_star)
    out = []
    if r * rho ** sp.steps > sp.tol:
        need = math.ceil(math.log(sp.tol / r) / math.log(rho)) if 0 < rho < 1 else None
        out.append(f"basin: rho^steps * r_max = {rho:.3g}^{sp.steps} * {r:.3g} = {r * rho ** sp.steps:.2g} > tol = "
                   f"{sp.tol:g}: even states that return to the gait may count as not_converged"
                   + (f" (steps >= {need} would do)" if need else " (the gait is not stable)"))
    for k, sl in enumerate(sp.slices):
        for i, h in zip(sl.coords, sl.half_widths):
            angle = names and names[i] in angles
            if h > (math.pi / 2 if angle else 20.0):
                out.append(f"basin.slices[{k}].half_widths: {h:g} {'rad' if angle else 'rad/s'} on {names[i]} "
                           f"reaches states no walker has; most of the slice will fall at once")
    return out


@dataclass(frozen=True)
class Basin:
    summary: dict  # summary.json but its files
    arrays: dict | None  # basin.npz (None: no gait)


def job(args) -> Chunked:
    return chunked(args, spec)


def run(job: Chunked, out, devices=None, stream=None) -> Basin | None:
    """Run (or resume) the basin study into ``out/chunks``: the missing chunks ``i``
    with ``i mod P = k``, ``(k, P)`` of :func:`jaxwalk.studies.share` (``--part``, or
    this process of a ``jax.distributed`` job, which waits for the others' chunks).
    **Returns:** the states' outcomes and the summary once every chunk is done,
    ``None`` if chunks remain (``max_chunks`` reached, or other parts') or on a
    process other than 0; without a gait, its status and why."""
    from . import STARTED, share

    k, n_parts = share(job)  # first: a process of several joins before JAX starts its backend
    import jax

    from ..batch import OUTCOMES, Result, check_batch, run_chunks
    from ..distributed import joined, wait
    from ..progress import Progress, note

    cfg, sp = job.cfg, job.spec
    devices = tuple(devices if devices is not None else jax.local_devices())
    try:
        check_batch(sp.batch, len(devices))
    except ValueError as e:
        raise ConfigError(f"basin.batch: {e}") from None
    out = Path(out)
    config_hash = _config_hash(cfg)
    Store.refuse_other(out / "chunks", "config", config_hash, "basin")  # before Newton
    gait = gait_of(cfg, out) if sp.center == "gait" else Gait(np.asarray(cfg.initial), float("nan"), None, "initial", None)
    if gait.status not in ("converged", "initial"):
        s = {"command": "basin", "model": cfg.model.name, "status": gait.status,
             "reason": f"Newton from [initial] found no gait ({gait.status}"
                       + (f" in domain {gait.failure['domain']} at t = {gait.failure['time']:.3g} s)" if gait.failure
                          else f", residual {gait.residual:.3g})"),
             "failure": gait.failure, "hint": "give an [initial] near a gait (jaxwalk fixedpoint finds one)",
             "config": cfg.raw}
        return Basin(s, None)
    z_star = np.asarray(gait.z)
    rho = float(np.max(np.abs(np.linalg.eigvals(gait.jacobian)))) if gait.jacobian is not None else 0.0
    warnings = warnings_of(sp, rho, z_star, cfg.schema["section"], cfg.schema["angles"])
    if gait.jacobian is None:
        warnings.append("basin.center = initial: z* is [initial], not solved for; a lane converges only "
                        "if the step returns to it")
    for w in warnings:
        print(f"jaxwalk: warning: {w}", file=stream or sys.stderr)
    zs, group, group_names = states(sp, z_star)
    n_chunks = -(-len(zs) // sp.chunk)
    store = Store(out / "chunks", digest(cfg, zs, z_star), "basin", {"n_chunks": n_chunks, "config": config_hash})
    todo = [i for i in _missing(store, n_chunks) if i % n_parts == k]
    n_mine, n_left = len(range(k, n_chunks, n_parts)), len(todo)
    if job.max_chunks is not None:
        todo = todo[:job.max_chunks]
    ran = []  # chunks run here: those written meanwhile by another job are skipped

    def which():
        for i in todo:
            if not store.has(_chunk(i)):
                ran.append(i)
                yield i

    label = "basin" if n_parts == 1 else f"basin part {k}/{n_parts}"  # counts its own chunks
    t_run, first, ics = time.time(), None, 0
    if todo:
        note(f"basin: {len(todo)} of {n_mine} chunks to run ({sp.chunk} states each; the first compiles)", stream)
        bar = Progress(n_mine, unit="chunk", label=label, done=n_mine - n_left,
                       scale=sp.chunk, rate_unit="IC/s", stream=stream)
        for i, r in run_chunks(cfg.model, zs, cfg.params, cfg.solver, sp.steps, z_star, sp.tol,
                               sp.chunk, sp.batch, devices=devices, which=which(), stop_near=sp.stop_near):
            store.save(_chunk(i), {k: getattr(r, k) for k in ARRAYS})
            first, ics = first or time.time() - t_run, ics + len(r.outcome)
            bar.update(1)
        bar.close()
    else:
        note(f"basin: all {n_mine} chunks of {label} are done; loading them", stream)
    run_s = time.time() - t_run
    if job.part is None and joined():  # processes of one job meet when every chunk is on disk
        wait(lambda: _missing(store, n_chunks), label, stream)
        if k != 0:
            return None
    if _missing(store, n_chunks):
        return None
    parts = [_load(store, i) for i in range(n_chunks)]
    res = Result(*(np.concatenate([getattr(r, k) for r in parts]) for k in ARRAYS))
    timing = {"wall_time_s": time.time() - STARTED, "chunks_run": len(ran), "run_s": run_s,
              "first_chunk_s": first, "ics_per_s": ics / run_s if ran else None}
    summary = {**summarize(cfg, sp, gait, zs, group, group_names, res, timing, len(devices)), "warnings": warnings}
    arrays = {"states": zs, "outcome": res.outcome, "survived": res.survived,
              "failed_step": res.failed_step, "final_state": res.z, "group": group,
              "group_names": np.array(group_names), "outcome_names": np.array(OUTCOMES),
              "coordinates": np.array(cfg.model.section.coordinates), "z_star": z_star}
    return Basin(summary, arrays)


def report(job: Chunked, b: Basin | None, out) -> str:
    """``basin.npz``, the slice maps, the survival curve, ``summary.json``."""
    from . import finished, stopped

    cfg = job.cfg
    if b is None:
        return stopped("basin", job, out)
    s = b.summary
    if b.arrays is None:
        write_json(out / "summary.json", finished(s))
        return f"{cfg.model.name}: no gait to map the basin of: {s['reason']} -> {out}/summary.json"
    atomic(out / "basin.npz", lambda f: np.savez(f, **b.arrays))
    s = {**s, "files": ["basin.npz", "summary.json"] + plots_of(cfg, job.spec, b.arrays, out)}
    write_json(out / "summary.json", s)
    radii = s.get("survival", {}).get("radii", [])
    curve = ", ".join(f"{r['radius']:g}: {r['fraction_converged']:.3f}" for r in radii)
    groups = "; ".join(f"slice {i}: {sl['fraction_converged']:.3f}" for i, sl in enumerate(s["slices"]))
    return (f"{cfg.model.name}: {s['n']} states in {s['wall_time_s']:.0f} s; converged: "
            f"{groups}{'; ' if groups and curve else ''}{f'by radius {curve}' if curve else ''} -> {out}/summary.json")


def _outcome_counts(outcome) -> dict:
    from ..batch import OUTCOMES

    c = np.bincount(np.asarray(outcome, int), minlength=len(OUTCOMES))
    return {n: int(k) for n, k in zip(OUTCOMES, c)}


def _share(outcome) -> dict:
    n, k = len(outcome), int(np.sum(np.asarray(outcome) == 0))
    lo, hi = wilson(k, n)
    return {"n": n, "outcomes": _outcome_counts(outcome), "converged": k,
            "fraction_converged": k / n if n else None, "ci95": [lo, hi]}


def summarize(cfg, sp, gait, zs, group, group_names, res, timing, n_devices) -> dict:
    """``summary.json`` content: totals, per slice, per radius (Wilson 95 % CIs)."""
    names = list(cfg.model.section.coordinates)
    ev = np.linalg.eigvals(gait.jacobian) if gait.jacobian is not None else np.zeros(0)
    ev = ev[np.argsort(-np.abs(ev))]
    fail = res.outcome >= 2
    s = {
        "command": "basin", "model": cfg.model.name, "status": gait.status, **_share(res.outcome),
        "steps": sp.steps, "tol": sp.tol, "stop_near": sp.stop_near, "center": sp.center, "chunk": sp.chunk, "batch": sp.batch, "devices": n_devices,
        "coordinates": names,
        "fixed_point": {"state": [float(v) for v in gait.z],
                        "residual": None if gait.jacobian is None else float(gait.residual),
                        "eigenvalue_magnitudes": [float(abs(e)) for e in ev],
                        "spectral_radius": float(np.max(np.abs(ev))) if len(ev) else None},
        "failed_step": {"median": float(np.median(res.failed_step[fail])) if fail.any() else None,
                        "max": int(res.failed_step[fail].max()) if fail.any() else None},
        "slices": [], **timing, "config": cfg.raw,
    }
    for k, sl in enumerate(sp.slices):
        sel = group == group_names.index(f"slice_{k}")
        s["slices"].append({"coords": [names[i] for i in sl.coords], "resolution": list(sl.resolution),
                            "half_widths": list(sl.half_widths), **_share(res.outcome[sel])})
    if sp.survival is not None:
        sv = sp.survival
        s["survival"] = {"distribution": sv.distribution, "samples": sv.samples, "seed": sv.seed,
                         "scale": dict(zip(names, sv.scale)), "radii": []}
        for k, r in enumerate(sv.radii):
            sel = group == group_names.index(f"radius_{k}")
            s["survival"]["radii"].append({"radius": r, **_share(res.outcome[sel])})
    return s


def plots_of(cfg, sp, arrays: dict, out: Path) -> list[str]:
    """Slice maps and the survival curve of ``basin.npz``'s ``arrays``; returns the file names."""
    from .. import plots
    from ..batch import OUTCOMES

    names, files, z_star = cfg.model.section.coordinates, [], arrays["z_star"]
    outcome, survived = arrays["outcome"], arrays["survived"]
    offset = 0
    for k, sl in enumerate(sp.slices):
        xs, ys, _ = slice_grid(sl, z_star)
        n = len(xs) * len(ys)
        sel = slice(offset, offset + n)
        offset += n
        f = f"slice_{k}_{names[sl.coords[0]]}_{names[sl.coords[1]]}.png"
        plots.basin_slice(xs, ys, outcome[sel].reshape(len(xs), len(ys)),
                          survived[sel].reshape(len(xs), len(ys)), OUTCOMES,
                          [f"{names[i]} [{'rad' if names[i] in cfg.schema['angles'] else 'rad/s'}]" for i in sl.coords],
                          z_star[list(sl.coords)], sp.steps, out / f,
                          title=f"{cfg.model.name}: basin slice, {sp.steps} steps, tol {sp.tol:g}")
        files.append(f)
    if sp.survival is not None:
        rows = []
        for r in sp.survival.radii:
            sel = outcome[offset: offset + sp.survival.samples]
            offset += sp.survival.samples
            rows.append(np.bincount(sel.astype(int), minlength=len(OUTCOMES)))
        ci = [wilson(int(r[0]), int(r.sum())) for r in rows]
        plots.survival_curve(np.array(sp.survival.radii), np.array(rows), np.array(ci), OUTCOMES, out / "survival.png",
                             title=f"{cfg.model.name}: {sp.survival.samples} samples per radius "
                                   f"({sp.survival.distribution}), {sp.steps} steps")
        files.append("survival.png")
    return files
