"""TOML experiment configs -> validated parameter pytrees, with one-line errors.

A config names a zoo model and gives (all optional but ``model``)::

    model = "compass"
    [options]     # structural options of the model's build(), e.g. ground_checks, contacts
    [laws]        # per mode, the control laws by name where they differ from the model's rule
    [params]      # fields of the model's Params (see `jaxwalk params MODEL`)
    [initial]     # the section coordinates, by name (default: the model's guess)
    [start]       # a full state inside a domain, `domain = "kl"`, `state = [q, qd]`:
                  # where `simulate` starts (then [initial] is only Newton's guess)
    [solver]      # method, rtol, atol, event_tol, max_steps, arm_time, failure_tol
    [simulate]    # steps
    [fixedpoint]  # tol, max_iter
    [optimize]    # read by `jaxwalk optimize` (jaxwalk.problem)
    [basin]       # read by `jaxwalk basin` (jaxwalk.studies.basin)
    [search]      # read by `jaxwalk search` (jaxwalk.studies.search)

``--set key.sub=value`` overrides (``value`` is read as TOML, else as a string).
Every problem raises :class:`ConfigError` naming the field. :func:`check` needs no
JAX (the model's :func:`jaxwalk.models.schema`); a :class:`Config` builds the
model, its parameter pytree and the solver when they are first used.
"""

import functools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from . import models
from .errors import ConfigError


# Integration methods (the keys of jaxwalk.simulate.METHODS; a test keeps them equal).
METHOD_NAMES = ("tsit5", "dopri5", "dopri8", "kvaerno5", "adams", "bdf")
SECTIONS = {
    "solver": {
        "method": ("choice", "tsit5", METHOD_NAMES),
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
MAX_RATE = 100.0  # |angular rate| bound of [initial] and [start], rad/s
START = ("domain", "state")  # the keys of [start]
# Tables a command validates itself (jaxwalk.problem, jaxwalk.studies.basin, jaxwalk.studies.search): kept as given.
COMMAND_TABLES = ("optimize", "basin", "search")
TOP = {"model", "description", "options", "laws", "params", "initial", "start", *SECTIONS, *COMMAND_TABLES}


@functools.cache
def _built(name: str, options: tuple, laws: tuple = ()):
    """The model ``name`` built with structural ``options`` and per-mode ``laws``
    (cached: a rebuilt model has new functions, which would recompile every solve)."""
    module = models.get(name)
    with models.eagerly():  # built eagerly even when first asked for inside a trace
        if laws:
            return module.build(**dict(options), laws=laws)
        return module.build(**dict(options)) if options else module.MODEL


@dataclass(frozen=True)
class Config:
    """A validated config. ``raw`` is the checked config as plain data (written into
    summaries, no JAX); the model, its parameters and the solver are built from it
    on first use."""

    raw: dict

    @property
    def model_name(self) -> str:
        return self.raw["model"]

    @property
    def options(self) -> tuple:  # structural model options, ((name, value), ...)
        return tuple(sorted(self.raw["options"].items()))

    @property
    def settings(self) -> dict:  # {"solver": {...}, "simulate": {...}, "fixedpoint": {...}}
        return {s: self.raw[s] for s in SECTIONS}

    @property
    def schema(self) -> dict:
        return models.schema(self.model_name)

    @property
    def module(self):
        return models.get(self.model_name)

    @property
    def laws(self) -> tuple:  # ((mode, (law names, ...)), ...) where they differ from the rule
        return tuple((m, tuple(v)) for m, v in sorted(self.raw.get("laws", {}).items()))

    @property
    def model(self):
        return _built(self.model_name, self.options, self.laws)

    # Cached, so built eagerly (models.eagerly): first asked for inside a trace (e.g.
    # cfg.params inside a user's jax.jit or vmap) they would hold that trace's tracers,
    # leaked into every later use.
    @functools.cached_property
    def params(self):  # the model's Params pytree
        with models.eagerly():
            return self.module.Params(**self.raw["params"])

    @functools.cached_property
    def initial(self):  # (s,) section state
        import jax.numpy as jnp

        with models.eagerly():
            return jnp.array([self.raw["initial"][n] for n in self.schema["section"]])

    @functools.cached_property
    def solver(self):
        from .simulate import Solver

        return Solver(**self.raw["solver"])

    @functools.cached_property
    def start(self):  # (domain index, (2n,) state) to approach the section from, or None
        import jax.numpy as jnp

        s = self.raw.get("start")
        if s is None:
            return None
        with models.eagerly():
            return list(self.model.domain_names).index(s["domain"]), jnp.array(s["state"])


# The validation kit: every check of a config, a table or an argument goes through
# these, so every bad input reads ``field: problem, got value``.


def number(where: str, v, kind: str = "float", lo=None, hi=None, open_lo: bool = True):
    """``v`` if it is a finite number (``kind="int"``: an integer) in the range ``(lo, hi]``
    (``[lo, hi]`` if not ``open_lo``; ``None``: unbounded); else :class:`ConfigError`."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {type(v).__name__} {v!r}")
    if kind == "int" and not isinstance(v, int):
        raise ConfigError(f"{where}: expected an integer, got {v!r}")
    if not math.isfinite(v):
        raise ConfigError(f"{where}: must be finite, got {v!r}")
    if lo is not None and (v <= lo if open_lo else v < lo) or hi is not None and v > hi:
        lo_s = "-inf" if lo is None else lo
        raise ConfigError(f"{where}: must be in {'(' if open_lo else '['}{lo_s}, {hi if hi is not None else 'inf'}], got {v}")
    return v


def choice(where: str, v, options):
    """``v`` if it is one of ``options``."""
    if v not in options:
        raise ConfigError(f"{where}: must be one of {', '.join(options)}, got {v!r}")
    return v


def table(where: str, v) -> dict:
    """``v`` if it is a table."""
    if not isinstance(v, dict):
        raise ConfigError(f"{where}: expected a table, got {type(v).__name__} {v!r}")
    return v


def keys_of(where: str, t, allowed) -> dict:
    """``t`` if it is a table whose keys are all ``allowed`` (``where = ""``: the
    config's top level)."""
    table(where or "config", t)
    extra = sorted(set(t) - set(allowed))
    if extra:
        names = sorted(allowed) if isinstance(allowed, (set, frozenset)) else list(allowed)  # else as given
        raise ConfigError(f"{where}{'.' if where else ''}{extra[0]}: unknown key (allowed: {', '.join(names)})")
    return t


def in_bounds(where: str, v: float, s: dict) -> float:
    """``v`` if it lies inside the bounds of the parameter spec ``s`` (:func:`jaxwalk.params.specs`)."""
    lo, hi = s["lo"], s["hi"]
    if lo is not None and (v <= lo if s["open_lo"] else v < lo):
        raise ConfigError(f"{where}: must be {'>' if s['open_lo'] else '>='} {lo}, got {v} ({s['doc']}): outside the range of the parameter")
    if hi is not None and v > hi:
        raise ConfigError(f"{where}: must be <= {hi}, got {v} ({s['doc']}): outside the range of the parameter")
    return v


def _params(spec: dict, table: dict) -> dict:
    keys_of("params", table, spec)
    values = {}
    for name, s in spec.items():
        values[name] = in_bounds(f"params.{name}", float(number(f"params.{name}", table.get(name, s["default"]))), s)
    return values


def _section(name: str, table: dict) -> dict:
    spec = SECTIONS[name]
    keys_of(name, table, spec)
    out = {}
    for key, (kind, default, rng) in spec.items():
        v, where = table.get(key, default), f"{name}.{key}"
        out[key] = (choice(where, v, rng) if kind == "choice"
                    else number(where, v, kind, *rng, open_lo=kind == "float"))
    return out


def _options(spec: dict, table: dict) -> dict:
    """Structural options of the model (keyword arguments of its ``build``), e.g.
    ``[options] ground_checks = true`` or ``contacts = "unilateral"`` for the biped:
    each one of its choices (``spec``: ``{option: [default, ...]}``)."""
    keys_of("options", table, spec)
    for k, v in table.items():
        choices = spec[k]
        if all(isinstance(c, bool) for c in choices):
            if not isinstance(v, bool):
                raise ConfigError(f"options.{k}: expected true or false, got {v!r}")
        else:
            choice(f"options.{k}", v, tuple(choices))
    return dict(sorted(table.items()))


def _laws(schema: dict, options: dict, table: dict) -> dict:
    """``[laws]``: the modes whose control laws differ from the model's rule, each a
    non-empty list of law names the mode can take (``jaxwalk params MODEL``)."""
    if not table:
        return {}
    choices = schema.get("laws", {})
    contacts = options.get("contacts", schema["options"].get("contacts", ["paper"])[0])
    modes = choices.get(contacts)
    if not modes:
        raise ConfigError(f"laws: model {schema.get('name', '')!s}takes no [laws] table".replace("  ", " "))
    keys_of("laws", table, tuple(modes))
    out = {}
    for mode, names in table.items():
        allowed = modes[mode]["allowed"]
        if not isinstance(names, list) or not names:
            raise ConfigError(f"laws.{mode}: expected a non-empty list of law names (some of {', '.join(allowed)}), "
                              f"got {names!r}")
        for n in names:
            if n not in allowed:
                raise ConfigError(f"laws.{mode}: {n!r} is not a law mode {mode} can take "
                                  f"(it takes {', '.join(allowed)})")
        if len(set(names)) != len(names):
            raise ConfigError(f"laws.{mode}: a law named twice in {names!r}")
        out[mode] = list(names)
    return dict(sorted(out.items()))


def _coordinate(where: str, v, angle: bool) -> float:
    """A state entry: an angle in (-pi, pi] or a rate within +-MAX_RATE rad/s."""
    v = float(number(where, v))
    if angle and not -math.pi < v <= math.pi:
        raise ConfigError(f"{where}: an angle must lie in (-pi, pi], got {v} rad")
    if not angle and abs(v) > MAX_RATE:
        raise ConfigError(f"{where}: an angular rate must lie within +-{MAX_RATE:g} rad/s, got {v}")
    return v


def _start(schema: dict, raw: dict, options: dict):
    if "start" not in raw:
        return None
    t = keys_of("start", raw["start"], START)
    from .models import options_key

    domains = dict(schema.get("tables", {}).get(options_key(options, schema["options"]), schema["domains"]))
    choice("start.domain", t.get("domain"), tuple(domains))
    coords = domains[t["domain"]]
    n = len(coords)
    state = t.get("state")
    if not isinstance(state, list) or len(state) != 2 * n:
        raise ConfigError(f"start.state: expected a list of {2 * n} numbers (q then qd of {', '.join(coords)})")
    return {"domain": t["domain"],
            "state": [_coordinate(f"start.state[{k}]", v, k < n) for k, v in enumerate(state)]}


def check(raw: dict) -> dict:
    """A config given as a dict (as read from TOML), checked against its model's
    :func:`jaxwalk.models.schema` without importing JAX: the clean config as plain
    data (defaults filled in). Raises :class:`ConfigError`."""
    keys_of("", raw, TOP)
    if "model" not in raw:
        raise ConfigError(f"model: missing (one of {', '.join(models.NAMES)})")
    if not isinstance(raw["model"], str):
        raise ConfigError(f"model: expected a string, got {raw['model']!r}")
    try:
        schema = models.schema(raw["model"])
    except ValueError as e:
        raise ConfigError(f"model: {e}") from None
    params = _params(schema["params"], table("params", raw.get("params", {})))
    options = _options(schema["options"], table("options", raw.get("options", {})))
    names = schema["section"]
    init = table("initial", raw.get("initial", {}))
    if init:
        keys_of("initial", init, names)
        missing = [n for n in names if n not in init]
        if missing:
            raise ConfigError(f"initial.{missing[0]}: missing (the section needs {', '.join(names)})")
    init = {n: _coordinate(f"initial.{n}", init.get(n, schema["guess"][n]), n in schema["angles"]) for n in names}
    start = _start(schema, raw, options)
    laws = _laws(schema, options, table("laws", raw.get("laws", {})))
    settings = {s: _section(s, table(s, raw.get(s, {}))) for s in SECTIONS}
    if "description" in raw and not isinstance(raw["description"], str):
        raise ConfigError("description: expected a string")
    clean = {"model": raw["model"], "options": options, "params": params, "initial": init, **settings}
    if laws:
        clean["laws"] = laws
    for t in COMMAND_TABLES:
        if t in raw:
            clean[t] = table(t, raw[t])
    if start is not None:
        clean["start"] = start
    return clean


def from_dict(raw: dict) -> Config:
    """Validate a config given as a dict (as read from TOML)."""
    return Config(check(raw))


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
    if path.is_dir():
        raise ConfigError(f"config {str(path)!r}: is a folder, not a TOML config")
    if not path.is_file():
        raise ConfigError(f"config {str(path)!r}: no such file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8-sig"))  # a byte-order mark is no error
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


def _with_base(path: Path, seen: tuple = (), raw: dict | None = None) -> dict:
    """The config at ``path`` (or ``raw``, read from there) on top of its
    ``base = "other.toml"`` (a path relative to it; bases may have bases). A
    ``model = "walker.py"`` (a model file) is relative to the config too."""
    raw = dict(_read(path) if raw is None else raw)
    model = raw.get("model")
    if isinstance(model, str) and model.endswith(".py"):  # a model file, relative to this config
        raw["model"] = str((path.parent / model).resolve())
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


def read(path, sets: tuple[str, ...] = ()) -> dict:
    """Read and override a TOML config, as checked plain data (:func:`check`; no
    JAX). A top-level ``base = "other.toml"`` (relative to the config) is read
    first; the config's own keys override it, key by key inside tables; then
    ``sets`` apply (``--set base=...`` replaces the file's base before it is read)."""
    path = Path(path)
    raw = _read(path)
    for s in sets:
        if s.partition("=")[0].strip() == "base":
            raw = apply_set(raw, s)
    raw = _with_base(path, raw=raw)
    for s in sets:
        if s.partition("=")[0].strip() != "base":
            raw = apply_set(raw, s)
    return check(raw)


def load(path, sets: tuple[str, ...] = ()) -> Config:
    """:func:`read`, as a :class:`Config`."""
    return Config(read(path, sets))
