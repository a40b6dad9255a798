"""TOML experiment configs -> validated parameter pytrees, with one-line errors.

A config names a zoo model and gives (all optional but ``model``)::

    model = "compass"
    [options]     # structural switches of the model's build(), e.g. ground_checks
    [params]      # fields of the model's Params (see `jaxwalk params MODEL`)
    [initial]     # the section coordinates, by name (default: the model's guess)
    [start]       # a full state inside a domain, `domain = "kl"`, `state = [q, qd]`:
                  # where `simulate` starts (then [initial] is only Newton's guess)
    [solver]      # method, rtol, atol, event_tol, max_steps, arm_time, failure_tol
    [simulate]    # steps
    [fixedpoint]  # tol, max_iter
    [optimize]    # read by `jaxwalk optimize` (jaxwalk.optimize)
    [basin]       # read by `jaxwalk basin` (jaxwalk.basin)
    [search]      # read by `jaxwalk search` (jaxwalk.search)

``--set key.sub=value`` overrides (``value`` is read as TOML, else as a string).
Every problem raises :class:`ConfigError` naming the field.
"""

import functools
import inspect
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp

from . import models
from .params import specs
from .simulate import METHODS, Solver


class ConfigError(ValueError):
    """A bad config: the message is one line that names the field."""


SECTIONS = {
    "solver": {
        "method": ("choice", "tsit5", tuple(METHODS)),
        "rtol": ("float", 1e-10, (0.0, 1e-2)),
        "atol": ("float", 1e-12, (0.0, 1e-2)),
        "event_tol": ("float", 1e-13, (0.0, 1e-4)),
        "max_steps": ("int", 20_000, (1, 10_000_000)),
        "arm_time": ("float", 1e-6, (0.0, 1.0)),
        "failure_tol": ("float", 1e-9, (0.0, 1e-2)),
    },
    "simulate": {"steps": ("int", 10, (1, 100_000))},
    "fixedpoint": {
        "tol": ("float", 1e-10, (0.0, 1.0)),
        "max_iter": ("int", 40, (1, 10_000)),
    },
}
# Tables a command validates itself (jaxwalk.optimize, jaxwalk.basin, jaxwalk.search): kept as given.
COMMAND_TABLES = ("optimize", "basin", "search")
TOP = {"model", "description", "options", "params", "initial", "start", "base", *SECTIONS, *COMMAND_TABLES}


@functools.cache
def _built(name: str, options: tuple):
    """The model ``name`` built with structural ``options`` (cached: a rebuilt model
    has new functions, which would recompile every solve)."""
    module = models.get(name)
    return module.build(**dict(options)) if options else module.MODEL


@dataclass(frozen=True)
class Config:
    model_name: str
    params: object  # the model's Params pytree
    initial: jnp.ndarray  # (s,) section state
    solver: Solver
    start: tuple | None  # (domain index, (2n,) state) to approach the section from
    settings: dict  # {"simulate": {...}, "fixedpoint": {...}}
    raw: dict  # the validated config, as plain data (written into summaries)
    options: tuple = ()  # structural model options, ((name, value), ...)

    @property
    def module(self):
        return models.get(self.model_name)

    @property
    def model(self):
        return _built(self.model_name, self.options)


def _number(where: str, v, kind: str):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {type(v).__name__} {v!r}")
    if kind == "int" and not isinstance(v, int):
        raise ConfigError(f"{where}: expected an integer, got {v!r}")
    if not math.isfinite(v):
        raise ConfigError(f"{where}: must be finite, got {v!r}")
    return v


def _table(where: str, v) -> dict:
    if not isinstance(v, dict):
        raise ConfigError(f"{where}: expected a table, got {type(v).__name__} {v!r}")
    return v


def _unknown(where: str, keys, allowed):
    extra = sorted(set(keys) - set(allowed))
    if extra:
        raise ConfigError(f"{where}{extra[0]}: unknown key (allowed: {', '.join(sorted(allowed))})")


def in_bounds(where: str, v: float, s: dict) -> float:
    """``v`` if it lies inside the bounds of the parameter spec ``s`` (:func:`jaxwalk.params.specs`)."""
    lo, hi = s["lo"], s["hi"]
    if lo is not None and (v <= lo if s["open_lo"] else v < lo):
        raise ConfigError(f"{where}: must be {'>' if s['open_lo'] else '>='} {lo}, got {v} ({s['doc']}): outside the range of the parameter")
    if hi is not None and v > hi:
        raise ConfigError(f"{where}: must be <= {hi}, got {v} ({s['doc']}): outside the range of the parameter")
    return v


def _params(module, table: dict):
    spec = specs(module.Params)
    _unknown("params.", table, spec)
    values = {}
    for name, s in spec.items():
        values[name] = in_bounds(f"params.{name}", float(_number(f"params.{name}", table.get(name, s["default"]), "float")), s)
    return values


def _section(name: str, table: dict) -> dict:
    spec = SECTIONS[name]
    _unknown(f"{name}.", table, spec)
    out = {}
    for key, (kind, default, rng) in spec.items():
        v = table.get(key, default)
        where = f"{name}.{key}"
        if kind == "choice":
            if v not in rng:
                raise ConfigError(f"{where}: must be one of {', '.join(rng)}, got {v!r}")
        else:
            v = _number(where, v, kind)
            lo, hi = rng
            if not (lo < v <= hi if kind == "float" else lo <= v <= hi):
                raise ConfigError(f"{where}: must be in {'(' if kind == 'float' else '['}{lo}, {hi}], got {v}")
        out[key] = v
    return out


def _options(module, table: dict) -> tuple:
    """Structural switches of the model (keyword arguments of its ``build``), e.g.
    ``[options] ground_checks = true`` for the biped."""
    if not table:
        return ()
    allowed = inspect.signature(module.build).parameters if hasattr(module, "build") else {}
    _unknown("options.", table, allowed)
    for k, v in table.items():
        if not isinstance(v, bool):
            raise ConfigError(f"options.{k}: expected true or false, got {v!r}")
    return tuple(sorted(table.items()))


def _start(model, raw: dict):
    if "start" not in raw:
        return None
    table = _table("start", raw["start"])
    _unknown("start.", table, ("domain", "state"))
    names = model.domain_names
    if table.get("domain") not in names:
        raise ConfigError(f"start.domain: must be one of {', '.join(names)}, got {table.get('domain')!r}")
    i = names.index(table["domain"])
    n = len(model.domains[i].coordinates)
    state = table.get("state")
    if not isinstance(state, list) or len(state) != 2 * n:
        raise ConfigError(f"start.state: expected a list of {2 * n} numbers (q then qd of {', '.join(model.domains[i].coordinates)})")
    return i, jnp.array([float(_number(f"start.state[{k}]", v, "float")) for k, v in enumerate(state)])


def from_dict(raw: dict) -> Config:
    """Validate a config given as a dict (as read from TOML)."""
    _table("config", raw)
    _unknown("", raw, TOP)
    if "model" not in raw:
        raise ConfigError(f"model: missing (one of {', '.join(models.NAMES)})")
    if not isinstance(raw["model"], str):
        raise ConfigError(f"model: expected a string, got {raw['model']!r}")
    try:
        module = models.get(raw["model"])
    except ValueError as e:
        raise ConfigError(f"model: {e}") from None
    params = _params(module, _table("params", raw.get("params", {})))
    options = _options(module, _table("options", raw.get("options", {})))
    names = module.MODEL.section.coordinates
    init = _table("initial", raw.get("initial", {}))
    if init:
        _unknown("initial.", init, names)
        missing = [n for n in names if n not in init]
        if missing:
            raise ConfigError(f"initial.{missing[0]}: missing (the section needs {', '.join(names)})")
    init = {n: float(_number(f"initial.{n}", init.get(n, module.GUESS[n]), "float")) for n in names}
    start = _start(module.MODEL, raw)
    settings = {s: _section(s, _table(s, raw.get(s, {}))) for s in SECTIONS}
    if "description" in raw and not isinstance(raw["description"], str):
        raise ConfigError("description: expected a string")
    clean = {"model": raw["model"], "options": dict(options), "params": params, "initial": init, **settings}
    for t in COMMAND_TABLES:
        if t in raw:
            clean[t] = _table(t, raw[t])
    if start is not None:
        clean["start"] = {"domain": module.MODEL.domains[start[0]].name, "state": [float(v) for v in start[1]]}
    return Config(
        model_name=raw["model"],
        params=module.Params(**params),
        initial=jnp.array([init[n] for n in names]),
        solver=Solver(**settings["solver"]),
        start=start,
        settings=settings,
        raw=clean,
        options=options,
    )


def apply_set(raw: dict, assignment: str) -> dict:
    """``raw`` with one ``--set a.b=value`` applied (a new dict)."""
    if "=" not in assignment:
        raise ConfigError(f"--set {assignment!r}: expected KEY=VALUE, e.g. params.slope=0.05")
    key, text = (s.strip() for s in assignment.split("=", 1))
    path = key.split(".")
    if not key or any(not part for part in path):
        raise ConfigError(f"--set {assignment!r}: bad key {key!r}")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    out = dict(raw)
    node = out
    for i, part in enumerate(path[:-1]):
        child = node.get(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"--set {key}: {'.'.join(path[:i + 1])} is not a table")
        node[part] = dict(child)
        node = node[part]
    node[path[-1]] = value
    return out


def _read(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError(f"config {str(path)!r}: no such file")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config {str(path)!r}: not valid TOML ({e})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config {str(path)!r}: not a text file") from None


def _merged(base: dict, top: dict) -> dict:
    """``base`` overridden by ``top``, key by key inside tables (recursively)."""
    out = dict(base)
    for k, v in top.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _with_base(path: Path, seen: tuple = ()) -> dict:
    """The config at ``path`` on top of its ``base = "other.toml"`` (a path relative
    to it; bases may have bases)."""
    raw = _read(path)
    if "base" not in raw:
        return raw
    base = raw.pop("base")
    if not isinstance(base, str) or not base:
        raise ConfigError(f"base: expected a path to a TOML config, got {base!r} (in {str(path)!r})")
    target = (path.parent / base).resolve()
    if target in seen or target == path.resolve():
        raise ConfigError(f"base: {base!r} (in {str(path)!r}) includes itself")
    if not target.is_file():
        raise ConfigError(f"base: {base!r} (relative to {str(path)!r}): no such file")
    return _merged(_with_base(target, seen + (path.resolve(),)), raw)


def load(path, sets: tuple[str, ...] = ()) -> Config:
    """Read, override and validate a TOML config. A top-level ``base = "other.toml"``
    (relative to the config) is read first; the config's own keys override it, key
    by key inside tables; then ``sets`` apply."""
    raw = _with_base(Path(path))
    for s in sets:
        raw = apply_set(raw, s)
    return from_dict(raw)
