"""The model zoo: one module per walker, each with ``Params``, ``MODEL``, ``GUESS``
(and optionally ``build(**options)``).

:func:`schema` is what a config is checked against (parameter specs, section and
domain coordinates, options, gait quantities) as plain data, read from
``schema.json`` beside this file without importing JAX, so that a bad config is
refused in milliseconds. An entry whose model file (or ``params.py``,
``quantity_names.py``) changed since it was written is derived by importing
the model instead; ``python -m jaxwalk.models`` rewrites the file and
a test checks it is current.
"""

import contextlib
import functools
import hashlib
import importlib
import inspect
import json
import sys
from pathlib import Path

NAMES = ("compass", "kneed", "simplest", "knees_feet")
_HERE = Path(__file__).parent
_FILE = _HERE / "schema.json"


def _unknown(name: str) -> ValueError:
    return ValueError(f"unknown model {name!r}; known models: {', '.join(NAMES)}, or a model file (*.py)")


def get(name: str):
    """The zoo module called ``name``, or the model file at the path ``name``
    (``*.py``: a module of its own with ``Params``, ``MODEL`` and ``GUESS``, as the
    zoo's; see docs/architecture.md). ``ValueError`` if there is none."""
    if name.endswith(".py"):
        return _from_file(str(Path(name).resolve()))
    if name not in NAMES:
        raise _unknown(name)
    with eagerly():
        return importlib.import_module(f"{__name__}.{name}")


def eagerly():
    """A model module computes constants with JAX when it is imported (its mode
    table, its guess). A model first asked for inside a trace (e.g. ``cfg.model``
    inside a user's ``jax.jit``) would stage them into that trace and leak them:
    compute them eagerly. Without JAX loaded no trace can be running."""
    jax = sys.modules.get("jax")
    return contextlib.nullcontext() if jax is None else jax.ensure_compile_time_eval()


@functools.cache
def _from_file(path: str):
    import importlib.util

    f = Path(path)
    if not f.is_file():
        raise ValueError(f"no model file {path!r}")
    name = f"jaxwalk_model_{f.stem}_{hashlib.sha256(path.encode()).hexdigest()[:8]}"
    spec = importlib.util.spec_from_file_location(name, f)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        with eagerly():
            spec.loader.exec_module(module)
    except Exception as e:  # the user's model: one line, where and what
        del sys.modules[name]
        raise ValueError(f"model file {path!r} fails to import: {type(e).__name__}: {e}") from None
    missing = [a for a in ("Params", "MODEL", "GUESS") if getattr(module, a, None) is None]
    if missing:
        raise ValueError(f"model file {path!r} defines no {missing[0]} (a model defines Params, MODEL, GUESS)")
    return module


def _source_hash(name: str) -> str:
    model = Path(name) if name.endswith(".py") else _HERE / f"{name}.py"
    h = hashlib.sha256()
    for f in (model, _HERE.parent / "params.py", _HERE.parent / "quantity_names.py"):
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def options_key(options: dict, spec: dict) -> str:
    """The key of a set of structural options into a schema's per-options entries:
    the options that differ from their default (the first of their choices in
    ``spec``), sorted, a switch by its name (``ground_checks``), a choice as
    ``name=value`` (``contacts=unilateral``); ``""`` for the defaults."""
    out = []
    for k in sorted(options):
        v, default = options[k], spec[k][0]
        if v != default:
            out.append(k if v is True else f"{k}={v}")
    return ",".join(out)


def _option_spec(module) -> dict:
    """``{option: (default, choices...)}`` of a model's ``build``: its ``OPTIONS``, else
    every argument of ``build`` but ``laws`` a switch (``False, True``)."""
    declared = getattr(module, "OPTIONS", None)
    if declared is not None:
        return {k: tuple(v) for k, v in declared.items()}
    build = getattr(module, "build", None)
    names = [n for n in inspect.signature(build).parameters if n != "laws"] if build is not None else []
    return {n: (False, True) for n in names}


def derive(name: str) -> dict:
    """The schema of model ``name``, read off the imported model (imports JAX)."""
    import itertools

    from ..params import specs
    from ..quantity_names import known_quantities

    module = get(name)
    model = module.MODEL
    spec = _option_spec(module)
    quantities, tables = {}, {}  # per set of options (options_key), e.g. "ground_checks"
    for values in itertools.product(*spec.values()):
        options = dict(zip(spec, values))
        built = module.build(**options) if spec else model
        key = options_key(options, spec)
        quantities[key] = known_quantities(built)
        tables[key] = [[n, list(cs)] for n, cs in zip(built.table.names, built.table.coordinates)]
    table = model.table
    positions = {c for cs in table.coordinates for c in cs}
    plain = lambda v: None if v is None else float(v)  # noqa: E731
    laws = module.law_choices() if hasattr(module, "law_choices") else {}
    return {
        "source": _source_hash(name),
        "params": {n: {"default": float(s["default"]), "doc": s["doc"], "lo": plain(s["lo"]),
                       "hi": plain(s["hi"]), "open_lo": bool(s["open_lo"]),
                       "tunable": bool(s.get("tunable", True))}
                   for n, s in specs(module.Params).items()},
        "section": list(model.section.coordinates),
        "angles": [c for c in model.section.coordinates if c in positions],
        "guess": {n: float(module.GUESS[n]) for n in model.section.coordinates},
        "domains": [[n, list(cs)] for n, cs in zip(table.names, table.coordinates)],
        "options": {k: list(v) for k, v in spec.items()},
        "tables": tables,
        "quantities": quantities,
        "laws": laws,
    }


@functools.cache
def _committed() -> dict:
    try:
        return json.loads(_FILE.read_text())
    except (OSError, ValueError):
        return {}


@functools.cache
def schema(name: str) -> dict:
    """``{"params": {field: {default, doc, lo, hi, open_lo}}, "section": [...],
    "angles": [...], "guess": {...}, "domains": [[name, [coordinates]], ...],
    "options": {option: [default, choices...]}, "tables": {key: [[mode, [coordinates]],
    ...]}, "quantities": {key: {quantity: doc}}, "laws": {contacts: {mode: {"default":
    [...], "allowed": [...]}}}}`` of model ``name`` (``ValueError`` if there is none);
    ``tables`` and ``quantities`` are keyed by :func:`options_key`, ``""`` for the
    defaults."""
    if name.endswith(".py"):  # a model of one's own: read off the model (imports JAX)
        return derive(name)
    if name not in NAMES:
        raise _unknown(name)
    entry = _committed().get(name)
    if entry is None or entry.get("source") != _source_hash(name):
        entry = derive(name)
    return entry


def write() -> Path:
    """Rewrite ``schema.json`` from the models."""
    text = json.dumps({n: derive(n) for n in NAMES}, indent=1)
    _FILE.write_text(text + "\n")
    return _FILE


