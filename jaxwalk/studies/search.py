"""``jaxwalk search``: where, over a box of parameters, a gait exists and is stable.

A ``[search]`` table gives the *points* (a grid over 1-3 parameter fields, or a
random sample of a box) and the *guesses* (the config's ``[initial]``, the
``[initial]`` of other configs, seeded perturbations of them). Every (point,
guess) pair is one lane of :func:`jaxwalk.analysis.find_gaits`. Then *grid
continuation*: each point is retried from the fixed points of its neighbours
(grid neighbours, or the ``2 D`` nearest sampled points) that it has no gait
close to (within ``family_tol``): where no guess converged, and where the guesses
found only another gait (so every family spreads as far as it exists), pass
after pass, until a pass finds no new gait.

The converged lanes of a point, told apart at ``distinct_tol`` (max-norm), are its
*gaits*; gaits at neighbouring points closer than ``family_tol``, or joined by a
continuation lane (Newton from one converged to the other, each the other's clear
nearest), are joined, and the connected sets are *families* (largest first). Each gait gets its eigenvalues
and every gait quantity of :func:`jaxwalk.analysis.quantities`.

Chunks of ``chunk`` lanes are written as they finish (``DIR/chunks``), so a run
resumes where it stopped, and ``--part K/P`` runs the chunks ``i mod P = K`` of
each pass (a pass needs all chunks of the one before: rerun once the parts are
done; the processes of a ``jax.distributed`` job, :mod:`jaxwalk.distributed`, wait
for each other instead). Outputs: ``search.npz``, ``summary.json`` and the maps of
:func:`plots_of`.
"""

import itertools
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Config, ConfigError, choice, in_bounds, keys_of, load, number
from ..status import NEWTON
from ..store import Store, atomic, hash_of, write_json
from . import Chunked, chunked

OUTCOMES, OUTCOME = NEWTON.names, NEWTON.code
SAMPLERS = ("random", "sobol")  # [search.sample] method: uniform pseudo-random, or scrambled Sobol'
# the keys of each table this module checks (docs/configs.md documents them all)
TABLES = {"search": ("grid", "sample", "guesses", "tol", "max_iter", "batch", "chunk", "distinct_tol", "family_tol",
                     "continuation", "max_passes"),
          "search.sample": ("n", "seed", "box", "method"),
          "search.guesses": ("initial", "configs", "perturb"),
          "search.guesses.perturb": ("n", "scale", "seed")}


# JAX (jaxwalk.analysis) is imported where the work starts: spec() checks a
# [search] table without it.

LANE_ARRAYS = ("point", "pass_", "source", "z0", "z", "jacobian", "outcome", "residual", "iterations",
               "failed_domain", "durations")


@dataclass(frozen=True)
class Spec:
    fields: tuple[str, ...]
    grid: tuple[tuple[float, float, int], ...] | None  # (lo, hi, n) per field
    sample: tuple[int, int, tuple[tuple[float, float], ...], str] | None  # (n, seed, box, method)
    guesses: np.ndarray  # (G, s)
    guess_names: tuple[str, ...]
    tol: float
    max_iter: int
    batch: int
    chunk: int
    distinct_tol: float
    family_tol: float
    continuation: bool
    max_passes: int


def _fields(where, table, known, form, most: int) -> tuple:
    """1 to ``most`` parameter fields, each ``[lo, hi]`` or (grid) ``[lo, hi, n]``,
    inside the fields' bounds: ``((lo, hi[, n]), ...)``."""
    keys_of(where, table, tuple(known))
    if not 1 <= len(table) <= most:
        raise ConfigError(f"{where}: expected 1 to {most} parameter fields, got {len(table)}")
    size, out = form.count(",") + 1, []
    for name, v in table.items():
        w = f"{where}.{name}"
        if not isinstance(v, list) or len(v) != size:
            raise ConfigError(f"{w}: expected {form}, got {v!r}")
        lo, hi = (float(number(f"{w}[{i}]", v[i], lo=None)) for i in (0, 1))
        n = number(f"{w}[2]", v[2], "int", lo=1, hi=10_000, open_lo=False) if size == 3 else 2
        if n > 1 and not lo < hi:
            raise ConfigError(f"{w}: expected lo < hi, got {lo} and {hi}")
        for x in (lo, hi):
            in_bounds(w, x, known[name])
        out.append((lo, hi, n) if size == 3 else (lo, hi))
    return tuple(out)


def _guesses(cfg: Config, t: dict, base_dir: Path) -> tuple[np.ndarray, tuple[str, ...]]:
    keys_of("search.guesses", t, TABLES["search.guesses"])
    names = cfg.schema["section"]
    use_initial = t.get("initial", True)
    if not isinstance(use_initial, bool):
        raise ConfigError(f"search.guesses.initial: expected true or false, got {use_initial!r}")
    base, labels = ([np.array([cfg.raw['initial'][n] for n in names])], ["initial"]) if use_initial else ([], [])
    configs = t.get("configs", [])
    if not isinstance(configs, list) or not all(isinstance(c, str) for c in configs):
        raise ConfigError(f"search.guesses.configs: expected a list of config paths, got {configs!r}")
    for c in configs:
        path = next((q for q in (base_dir / c, Path(c)) if q.exists()), None)
        if path is None:
            raise ConfigError(f"search.guesses.configs: {c!r} not found in {base_dir} nor in the working folder")
        other = load(path)
        if other.model_name != cfg.model_name:
            raise ConfigError(f"search.guesses.configs: {c!r} is a {other.model_name} config, not {cfg.model_name}")
        base.append(np.array([other.raw['initial'][n] for n in names]))
        labels.append(Path(c).stem)
    if not base:
        raise ConfigError("search.guesses: no guess (set initial = true or give configs)")
    pert = t.get("perturb", {})
    keys_of("search.guesses.perturb", pert, TABLES["search.guesses.perturb"])
    n = number("search.guesses.perturb.n", pert.get("n", 0), "int", lo=0, hi=1000, open_lo=False)
    scale = float(number("search.guesses.perturb.scale", pert.get("scale", 0.05), lo=0.0))
    seed = number("search.guesses.perturb.seed", pert.get("seed", 0), "int", lo=0, hi=2**63 - 1, open_lo=False)
    rng = np.random.default_rng(seed)
    out, out_labels = list(base), list(labels)
    for z, label in zip(base, labels):
        for j in range(n):
            out.append(z + scale * rng.standard_normal(len(names)))
            out_labels.append(f"{label}+noise{j}")
    return np.stack(out), tuple(out_labels)


def spec(cfg: Config, base_dir=".") -> Spec:
    """The validated ``[search]`` table (one-line ``ConfigError``s, before any compile).
    ``base_dir``: where ``guesses.configs`` paths are read from (else the working folder)."""
    if "search" not in cfg.raw:
        raise ConfigError("search: the config has no [search] table")
    t = cfg.raw["search"]
    keys_of("search", t, TABLES["search"])
    known = cfg.schema["params"]
    if ("grid" in t) == ("sample" in t):
        raise ConfigError("search: give exactly one of [search.grid] and [search.sample]")
    grid = sample = None
    if "grid" in t:
        axes = _fields("search.grid", t["grid"], known, "[lo, hi, n]", 3)  # a grid's maps are 1-3-D
        fields, grid = tuple(t["grid"]), axes
        if math.prod(a[2] for a in axes) > 1_000_000:
            raise ConfigError("search.grid: more than 1,000,000 points")
    else:
        s = t["sample"]
        keys_of("search.sample", s, TABLES["search.sample"])
        n = number("search.sample.n", s.get("n", 100), "int", lo=1, hi=1_000_000, open_lo=False)
        seed = number("search.sample.seed", s.get("seed", 0), "int", lo=0, hi=2**63 - 1, open_lo=False)
        method = choice("search.sample.method", s.get("method", "random"), SAMPLERS)
        if method == "sobol" and n & (n - 1):
            raise ConfigError(f"search.sample.n: Sobol points keep their balance only in powers of 2 "
                              f"(e.g. {1 << n.bit_length()}), got {n}")
        box = s.get("box", {})
        ranges = _fields("search.sample.box", box, known, "[lo, hi]", 16)
        fields, sample = tuple(box), (n, seed, tuple(ranges), method)
    guesses, labels = _guesses(cfg, t.get("guesses", {}), Path(base_dir))
    fp = cfg.settings["fixedpoint"]
    cont = t.get("continuation", True)
    if not isinstance(cont, bool):
        raise ConfigError(f"search.continuation: expected true or false, got {cont!r}")
    return Spec(
        fields, grid, sample, guesses, labels,
        tol=float(number("search.tol", t.get("tol", fp["tol"]), lo=0.0, hi=1.0)),
        max_iter=number("search.max_iter", t.get("max_iter", fp["max_iter"]), "int", lo=1, hi=10_000, open_lo=False),
        batch=number("search.batch", t.get("batch", 64), "int", lo=1, hi=100_000, open_lo=False),
        chunk=number("search.chunk", t.get("chunk", 256), "int", lo=1, hi=10_000_000, open_lo=False),
        distinct_tol=float(number("search.distinct_tol", t.get("distinct_tol", 1e-6), lo=0.0)),
        family_tol=float(number("search.family_tol", t.get("family_tol", 0.1), lo=0.0)),
        continuation=cont,
        max_passes=number("search.max_passes", t.get("max_passes", 100), "int", lo=1, hi=100_000, open_lo=False),
    )


# ---- points and their neighbours ------------------------------------------------------------

def axes(sp: Spec) -> list[np.ndarray]:
    """The grid's values per field."""
    return [np.linspace(lo, hi, n) if n > 1 else np.array([lo]) for lo, hi, n in sp.grid]


def points(sp: Spec) -> np.ndarray:
    """``(P, D)`` parameter values, a grid in ``ij`` order (the last field fastest)."""
    if sp.grid is not None:
        return np.array(list(itertools.product(*axes(sp))), float).reshape(-1, len(sp.fields))
    n, seed, box, method = sp.sample
    lo, hi = np.array([b[0] for b in box]), np.array([b[1] for b in box])
    if method == "sobol":  # scrambled Sobol' points (scipy.stats.qmc), n a power of 2
        from scipy.stats import qmc

        u = qmc.Sobol(len(box), scramble=True, seed=seed).random_base2(n.bit_length() - 1)
    else:
        u = np.random.default_rng(seed).random((n, len(box)))
    return lo + (hi - lo) * u


def neighbours(sp: Spec, pts: np.ndarray) -> list[np.ndarray]:
    """Per point, its neighbours: grid points one cell away (diagonals included),
    or the ``2 D`` nearest sampled points in box-scaled coordinates."""
    if sp.grid is not None:
        shape = tuple(a[2] for a in sp.grid)
        idx = np.arange(len(pts)).reshape(shape)
        out = []
        for c in itertools.product(*(range(n) for n in shape)):
            nb = []
            for dlt in itertools.product((-1, 0, 1), repeat=len(shape)):
                q = tuple(a + b for a, b in zip(c, dlt))
                if any(dlt) and all(0 <= x < n for x, n in zip(q, shape)):
                    nb.append(idx[q])
            out.append(np.array(sorted(nb), int))
        return out
    lo, hi = np.array([b[0] for b in sp.sample[2]]), np.array([b[1] for b in sp.sample[2]])
    u = (pts - lo) / (hi - lo)
    k = min(2 * len(sp.fields), len(pts) - 1)
    d = np.max(np.abs(u[:, None] - u[None]), axis=2)
    np.fill_diagonal(d, np.inf)
    return [np.sort(np.argsort(row, kind="stable")[:k]) for row in d]


def params_at(cfg: Config, sp: Spec, pts: np.ndarray, rows) -> object:
    """The parameter pytree with ``(len(rows),)`` leaves at ``pts[rows]``."""
    import jax.numpy as jnp

    from ..analysis.batched import stack
    from ..params import replace

    return stack([replace(cfg.params, **{f: jnp.asarray(v) for f, v in zip(sp.fields, pts[r])}) for r in rows])


def digest(cfg: Config, sp: Spec, pts: np.ndarray) -> str:
    """Hash of the config, the points and the guesses; but ``search.batch`` (it
    changes no result) and ``search.max_passes`` (it ends a run sooner: a run with
    more passes resumes from it)."""
    raw = {**cfg.raw, "search": {k: v for k, v in cfg.raw["search"].items() if k not in ("batch", "max_passes")}}
    return hash_of(raw, pts, sp.guesses)


# ---- gaits and families ------------------------------------------------------------------------

def gaits_of(lanes: dict, n_points: int, tol: float) -> list[list[int]]:
    """Per point, the lanes that found its distinct gaits (first finder kept)."""
    out = [[] for _ in range(n_points)]
    for i in np.flatnonzero(lanes["outcome"] == OUTCOME["converged"]):
        q = int(lanes["point"][i])
        if all(np.max(np.abs(lanes["z"][i] - lanes["z"][j])) > tol for j in out[q]):
            out[q].append(int(i))
    return out


def _tasks(sp: Spec, lanes: dict, nbrs, n_points: int, tried: set) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The next pass, ``(point, source point, z0)``: every gait of every point is
    tried at each neighbour that has no gait within ``family_tol`` of it (where no
    guess converged, or only to another gait), once."""
    found = gaits_of(lanes, n_points, sp.distinct_tol)
    z = lanes["z"]
    pt, src, z0 = [], [], []
    for q in range(n_points):
        for r in nbrs[q]:
            for i in found[r]:
                if (q, i) in tried or any(np.max(np.abs(z[j] - z[i])) < sp.family_tol for j in found[q]):
                    continue
                tried.add((q, i))
                pt.append(q), src.append(int(r)), z0.append(z[i])
    s = sp.guesses.shape[1]
    return np.array(pt, int), np.array(src, int), np.array(z0, float).reshape(-1, s)


def _by_point(gait_point: np.ndarray) -> dict:
    """``{point: [gait, ...]}``."""
    at = {}
    for g, q in enumerate(gait_point):
        at.setdefault(int(q), []).append(g)
    return at


def continuation_links(lanes: dict, gait_point: np.ndarray, states: np.ndarray, tol: float) -> list:
    """Pairs ``(g, h)`` of gaits joined by grid continuation: a lane at ``g``'s point,
    started from gait ``h`` at a neighbouring point, converged to ``g`` (each matched
    within ``tol``, the ``distinct_tol``), and the two are each other's unambiguous
    nearest: no other gait at ``g``'s point is within twice ``|g - h|`` of ``h``, nor
    one at ``h``'s point of ``g``. (Newton from a neighbour's gait that jumps to
    another branch lands on a gait that is not the nearest one.)"""
    at = _by_point(gait_point)

    def match(q, z):
        near = [(np.max(np.abs(states[g] - z)), g) for g in at.get(int(q), [])]
        near = [c for c in near if c[0] <= tol]
        return min(near)[1] if near else None

    def nearest(a, b):  # a is the nearest of b's point's gaits to b by a clear margin
        d = np.max(np.abs(states[a] - states[b]))
        return all(np.max(np.abs(states[k] - states[b])) >= 2 * d for k in at[int(gait_point[a])] if k != a)

    links = []
    for i in np.flatnonzero((lanes["outcome"] == OUTCOME["converged"]) & (lanes["source"] >= 0)):
        g, h = match(lanes["point"][i], lanes["z"][i]), match(lanes["source"][i], lanes["z0"][i])
        if g is not None and h is not None and g != h and nearest(g, h) and nearest(h, g):
            links.append((g, h))
    return links


def families(gait_point: np.ndarray, states: np.ndarray, nbrs, tol: float, links=()) -> np.ndarray:
    """Family index of each gait (largest family 0): connected through gaits at
    neighbouring points within ``tol`` (max-norm) of each other, or joined by a
    continuation lane (``links``, :func:`continuation_links`: on a coarse grid a
    family's states step by more than any fixed ``tol``)."""
    n = len(gait_point)
    parent = list(range(n))

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    at = _by_point(gait_point)
    for g, q in enumerate(gait_point):
        for r in nbrs[int(q)]:
            for h in at.get(int(r), []):
                if np.max(np.abs(states[g] - states[h])) < tol:
                    parent[root(g)] = root(h)
    for g, h in links:
        parent[root(g)] = root(h)
    roots = [root(g) for g in range(n)]
    order = sorted(set(roots), key=lambda r: (-roots.count(r), roots.index(r)))
    rank = {r: k for k, r in enumerate(order)}
    return np.array([rank[r] for r in roots], int)


# ---- the run -------------------------------------------------------------------------------

def _chunk_key(pass_: int, i: int) -> str:
    return f"pass_{pass_:03d}_chunk_{i:06d}"


def _concat(parts: list[dict]) -> dict:
    return {k: np.concatenate([p[k] for p in parts]) for k in LANE_ARRAYS}


@dataclass(frozen=True)
class Search:
    summary: dict  # summary.json but its files and wall time
    arrays: dict  # search.npz


def job(args) -> Chunked:
    return chunked(args, lambda cfg: spec(cfg, Path(args.config).parent))


def run(job: Chunked, out, stream=None) -> Search | None:
    """Run (or resume) the search into ``out/chunks``, this run's share of each pass
    (:func:`jaxwalk.studies.share`; the processes of a ``jax.distributed`` job wait
    for every chunk of a pass before the next). **Returns:** the lanes' gaits,
    families and the summary once every pass is done, or ``None`` if chunks remain
    (``max_chunks`` reached, or other parts') or on a process other than 0."""
    from . import STARTED, share

    k_part, n_parts = share(job)  # first: a process of several joins before JAX starts its backend
    from ..analysis.batched import find_gaits
    from ..distributed import joined, wait
    from ..progress import Progress

    cfg, sp, max_chunks = job.cfg, job.spec, job.max_chunks
    together = job.part is None and joined()  # processes of one job: each pass waits for all its chunks
    t_start = STARTED
    out = Path(out)
    pts = points(sp)
    nbrs = neighbours(sp, pts)
    store = Store(out / "chunks", digest(cfg, sp, pts), "search")
    model, solver = cfg.model, cfg.solver
    G = len(sp.guesses)
    task_pt = np.repeat(np.arange(len(pts)), G)
    task_src = np.full(len(task_pt), -1)
    task_z0 = np.tile(sp.guesses, (len(pts), 1))
    done, tried, budget = [], set(), max_chunks
    t_run, run_s, lanes_run, first_s, first_n = None, 0.0, 0, None, 0
    for pass_ in range(sp.max_passes):
        n_chunks = -(-len(task_pt) // sp.chunk)
        mine = [i for i in range(n_chunks) if i % n_parts == k_part]
        todo = [i for i in mine if not store.has(_chunk_key(pass_, i))]
        label = f"search pass {pass_}" + ("" if n_parts == 1 else f" part {k_part}/{n_parts}")
        bar = None if not todo else Progress(len(mine), unit="chunk", label=label, done=len(mine) - len(todo),
                                             scale=sp.chunk, rate_unit="lanes/s", stream=stream)
        for i in todo:
            if budget is not None and budget <= 0:
                break
            if store.has(_chunk_key(pass_, i)):  # written meanwhile by another part
                continue
            sel = np.arange(i * sp.chunk, min((i + 1) * sp.chunk, len(task_pt)))
            t0 = time.time()
            L = find_gaits(model, task_z0[sel], params_at(cfg, sp, pts, task_pt[sel]), solver, sp.tol,
                           sp.max_iter, sp.batch)
            if t_run is not None:  # the first chunk holds the compile: not in the rate
                run_s, lanes_run = run_s + time.time() - t0, lanes_run + len(sel)
            t_run = t_run or time.time()
            first_s, first_n = (time.time() - t0, len(sel)) if first_s is None else (first_s, first_n)
            store.save(_chunk_key(pass_, i), {
                "point": task_pt[sel], "pass_": np.full(len(sel), pass_), "source": task_src[sel],
                "z0": task_z0[sel], "z": L.z, "jacobian": L.jacobian, "outcome": L.outcome,
                "residual": L.residual, "iterations": L.iterations, "failed_domain": L.failed_domain,
                "durations": L.durations})
            bar.update(1)
            budget = None if budget is None else budget - 1
        if bar is not None:
            bar.close()
        if together:
            wait(lambda: [i for i in range(n_chunks) if not store.has(_chunk_key(pass_, i))], label, stream)
        parts = [store.load(_chunk_key(pass_, i)) for i in range(n_chunks)]
        if any(p is None for p in parts):
            return None
        done.append(_concat(parts))
        lanes = _concat(done)
        if not sp.continuation:
            end = "no continuation"
            break
        task_pt, task_src, task_z0 = _tasks(sp, lanes, nbrs, len(pts), tried)
        if len(task_pt) == 0:
            end = "no new gait"
            break
    else:
        end = f"max_passes ({sp.max_passes}) reached, {len(task_pt)} lanes of the next pass not run"
    if together and k_part != 0:
        return None  # process 0 writes the outputs
    lanes = _concat(done)
    timing = {"wall_time_s": time.time() - t_start, "passes": len(done), "continuation_end": end,
              "first_chunk_s": first_s,
              "lanes_per_s": lanes_run / run_s if run_s > 0 else None}  # after the first chunk (compile)
    summary, arrays = summarize(cfg, sp, pts, nbrs, lanes, timing, store)
    return Search(summary, arrays)


def report(job: Chunked, r: Search | None, out) -> str:
    """``search.npz``, the maps, ``summary.json``."""
    from . import finished, stopped

    if r is None:
        return stopped("search", job, out)
    cfg, s, pts = job.cfg, r.summary, points(job.spec)
    atomic(out / "search.npz", lambda f: np.savez(f, **r.arrays))
    s = {**s, "files": ["search.npz", "summary.json"] + plots_of(cfg, job.spec, pts, r.arrays, out)}
    s = finished(s)  # this process's: a resumed run counts only its own part
    s["points_per_s"] = len(pts) / s["wall_time_s"]
    write_json(out / "summary.json", s)
    best = s["best"]
    b = "no gait" if best is None else (f"most stable rho {best['spectral_radius']:.4g} at "
                                       + ", ".join(f"{k} = {v:.4g}" for k, v in best["params"].items()))
    return (f"{cfg.model.name}: {s['n_points']} points, {s['counts'].get('converged', 0)} with a gait, "
            f"{s['n_stable_points']} stable, {len(s['families'])} families; {b} "
            f"({s['wall_time_s']:.0f} s) -> {out}/summary.json")


def _quantities(cfg: Config, sp: Spec, pts, lanes: dict, rows: list[int], names: tuple,
                store: Store | None = None) -> np.ndarray:
    """``(len(rows), Q)`` gait quantities of the lanes ``rows`` (one vmapped program),
    kept in ``store`` so that a resumed run with every chunk done compiles nothing."""
    if not len(rows):
        return np.zeros((0, len(names)))
    kept = None if store is None else store.load("quantities")
    if kept is not None and np.array_equal(kept["rows"], rows) and list(kept["names"]) == list(names):
        return kept["q"]
    q = _evaluate_quantities(cfg, sp, pts, lanes, rows, names)
    if store is not None:
        store.save("quantities", {"rows": np.asarray(rows), "names": np.array(names), "q": q})
    return q


def _evaluate_quantities(cfg: Config, sp: Spec, pts, lanes: dict, rows, names: tuple) -> np.ndarray:
    import jax
    import jax.numpy as jnp

    from ..analysis.sensitivity import quantities

    f = jax.jit(jax.vmap(lambda z, p: quantities(cfg.model, z, p, cfg.solver, names)[0]))
    out = []
    for a in range(0, len(rows), sp.batch):
        r = list(rows[a:a + sp.batch])
        pad = sp.batch - len(r) if len(rows) > sp.batch else 0
        rr = list(r) + [r[0]] * pad
        q = f(jnp.asarray(lanes["z"][rr]), params_at(cfg, sp, pts, lanes["point"][rr]))
        out.append(np.stack([np.asarray(q[n]) for n in names], 1)[: len(r)])
    return np.concatenate(out)


def summarize(cfg: Config, sp: Spec, pts, nbrs, lanes: dict, timing: dict, store: Store | None = None
              ) -> tuple[dict, dict]:
    """``(summary.json content, search.npz arrays)``."""
    from ..analysis.fixedpoint import eigenvalues
    from ..analysis.sensitivity import SECOND_ORDER, known_quantities

    P = len(pts)
    found = gaits_of(lanes, P, sp.distinct_tol)
    rows = np.array([i for q in range(P) for i in found[q]], int)
    gait_point = lanes["point"][rows].astype(int)
    states = lanes["z"][rows]
    eigs = np.array([eigenvalues(lanes["jacobian"][i]) for i in rows], complex).reshape(len(rows), states.shape[1])
    rho = np.max(np.abs(eigs), axis=1) if len(rows) else np.zeros(0)
    fam = families(gait_point, states, nbrs, sp.family_tol,
                   continuation_links(lanes, gait_point, states, sp.distinct_tol))
    qnames = tuple(n for n in known_quantities(cfg.model) if n not in SECOND_ORDER)
    qv = _quantities(cfg, sp, pts, lanes, rows, qnames, store)
    # a point's status: converged if it has a gait, else its lanes' most common outcome
    status = np.empty(P, int)
    for q in range(P):
        if found[q]:
            status[q] = OUTCOME["converged"]
        else:
            oc = lanes["outcome"][lanes["point"] == q]
            status[q] = np.bincount(oc, minlength=len(OUTCOMES)).argmax()
    best_rho = np.full(P, np.inf)
    for g, q in enumerate(gait_point):
        best_rho[q] = min(best_rho[q], rho[g])
    stable = best_rho < 1.0
    names = list(cfg.model.section.coordinates)

    # feasible on its feet: every feasibility margin the model declares >= 0 (a NaN is not)
    margins = [] if cfg.model.measures is None else [qnames.index(k) for k in cfg.model.measures.feasibility]
    feasible = np.all(qv[:, margins] >= 0.0, axis=1) if margins else None

    def gait_record(g):
        q = int(gait_point[g])
        rec = {"params": dict(zip(sp.fields, map(float, pts[q]))), "state": dict(zip(names, map(float, states[g]))),
               "spectral_radius": float(rho[g]), "eigenvalue_magnitudes": [float(abs(e)) for e in eigs[g]],
               "residual": float(lanes["residual"][rows[g]]), "family": int(fam[g]),
               "quantities": dict(zip(qnames, map(float, qv[g])))}
        if feasible is not None:
            rec["feasible"] = bool(feasible[g])
        return rec

    fams = []
    for f in range(int(fam.max()) + 1 if len(fam) else 0):
        m = np.flatnonzero(fam == f)
        rep = int(m[np.argmin(rho[m])])
        fams.append({"family": f, "n": int(len(m)), "n_stable": int(np.sum(rho[m] < 1)),
                     "spectral_radius": [float(rho[m].min()), float(rho[m].max())],
                     "representative": gait_record(rep)})
    counts = {n: int(c) for n, c in zip(OUTCOMES, np.bincount(status, minlength=len(OUTCOMES))) if c}
    summary = {
        "command": "search", "model": cfg.model.name, "fields": list(sp.fields),
        "grid": None if sp.grid is None else [list(a) for a in sp.grid],
        "n_points": P, "n_lanes": int(len(lanes["outcome"])), "guesses": list(sp.guess_names),
        "counts": counts,
        "lane_counts": {n: int(c) for n, c in zip(OUTCOMES, np.bincount(lanes["outcome"], minlength=len(OUTCOMES))) if c},
        "n_gaits": len(rows), "points_with_several_gaits": int(sum(len(f) > 1 for f in found)),
        "stable_fraction": float(np.mean(stable)), "n_stable_points": int(np.sum(stable)),
        "families": fams,
        "best": gait_record(int(np.argmin(rho))) if len(rows) else None,
        "tol": sp.tol, "distinct_tol": sp.distinct_tol, "family_tol": sp.family_tol,
        **timing, "points_per_s": P / timing["wall_time_s"], "config": cfg.raw,
    }
    arrays = {
        "fields": np.array(sp.fields), "points": pts, "point_status": status, "best_spectral_radius": best_rho,
        "n_gaits": np.array([len(f) for f in found]), "outcome_names": np.array(OUTCOMES),
        "coordinates": np.array(names), "guesses": sp.guesses,
        "gait_point": gait_point, "gait_state": states, "gait_eigenvalues": eigs, "gait_spectral_radius": rho,
        "gait_family": fam, "gait_quantities": qv, "quantity_names": np.array(qnames),
        **{f"lane_{k.rstrip('_')}": v for k, v in lanes.items() if k != "jacobian"},
    }
    if sp.grid is not None:
        arrays["grid_shape"] = np.array([a[2] for a in sp.grid])
    if feasible is not None:  # a model with feasibility margins (the biped)
        both = feasible & (rho < 1.0)
        summary["n_feasible_gaits"], summary["n_feasible_stable_gaits"] = int(feasible.sum()), int(both.sum())
        summary["best_feasible"] = gait_record(int(np.flatnonzero(both)[np.argmin(rho[both])])) if both.any() else None
        arrays["gait_feasible"] = feasible
    return summary, arrays


MAP_QUANTITIES = ("period", "speed", "step_length")


def plots_of(cfg: Config, sp: Spec, pts, arrays: dict, out: Path) -> list[str]:
    """Maps (2-D grid), slices (3-D grid) or branches (1-D grid, or a sample):
    returns the file names."""
    from .. import plots

    title = f"{cfg.model.name}: gait search, {len(pts)} points"
    known = cfg.schema["params"]
    labels = [f + (" [" + known[f]["doc"].rsplit("[", 1)[1] if known[f]["doc"].endswith("]") else "")
              for f in sp.fields]
    if sp.grid is not None and len(sp.grid) >= 2:
        shape = tuple(a[2] for a in sp.grid)
        ax = axes(sp)
        rho = arrays["best_spectral_radius"].reshape(shape)
        st = arrays["point_status"].reshape(shape)
        qn = list(arrays["quantity_names"])
        best = _best_quantities(arrays, len(pts))
        feasibility = () if cfg.model.measures is None else cfg.model.measures.feasibility
        extra = list(dict.fromkeys([n for n in MAP_QUANTITIES if n in qn] + [n for n in qn if n.startswith("margin_")]
                                   + [n for n in feasibility if n in qn]))
        qmaps = {n: best[:, qn.index(n)].reshape(shape) for n in extra}
        if len(shape) == 2:
            plots.search_map(ax[0], ax[1], rho, st, OUTCOMES, labels, out / "search_map.png", title=title)
            plots.search_quantities(ax[0], ax[1], qmaps, labels, out / "search_quantities.png", title=title)
            return ["search_map.png", "search_quantities.png"]
        ks = sorted(set(np.linspace(0, shape[2] - 1, min(shape[2], 6)).round().astype(int).tolist()))
        plots.search_slices(ax[0], ax[1], ax[2][ks], rho[:, :, ks], st[:, :, ks], OUTCOMES, labels,
                            out / "search_slices.png", title=title)
        return ["search_slices.png"]
    files = []
    if sp.sample is not None and pts.shape[1] >= 2:
        plots.search_points(pts, arrays["best_spectral_radius"], arrays["point_status"], OUTCOMES, labels,
                            out / "search_points.png", title=title)
        files.append("search_points.png")
    x = pts[:, 0]
    plots.search_branches(x[arrays["gait_point"]], arrays["gait_spectral_radius"], arrays["gait_state"],
                          arrays["gait_family"], labels[0], list(arrays["coordinates"]),
                          out / "search_branches.png", title=title)
    return files + ["search_branches.png"]


def _best_quantities(arrays: dict, n_points: int) -> np.ndarray:
    """``(P, Q)`` quantities of each point's most stable gait (NaN without one)."""
    out = np.full((n_points, arrays["gait_quantities"].shape[1]), np.nan)
    best = np.full(n_points, np.inf)
    for g, q in enumerate(arrays["gait_point"]):
        if arrays["gait_spectral_radius"][g] < best[q]:
            best[q], out[q] = arrays["gait_spectral_radius"][g], arrays["gait_quantities"][g]
    return out
