"""The model zoo: one module per walker, each with ``Params``, ``MODEL``, ``GUESS``
(and optionally ``build(**options)``).

:func:`schema` is what a config is checked against (parameter specs, section and
domain coordinates, options, gait quantities) as plain data, read from
``schema.json`` beside this file without importing JAX, so that a bad config is
refused in milliseconds. An entry whose model file (or ``params.py``,
``analysis/sensitivity.py``) changed since it was written is derived by importing
the model instead; ``python -m jaxwalk.models`` rewrites the file and
a test checks it is current.
"""

import functools
import hashlib
import importlib
import inspect
import json
from pathlib import Path

NAMES = ("compass", "kneed", "simplest", "knees_feet")
_HERE = Path(__file__).parent
_FILE = _HERE / "schema.json"


def get(name: str):
    """The zoo module called ``name`` (``ValueError`` if there is none)."""
    if name not in NAMES:
        raise ValueError(f"unknown model {name!r}; known models: {', '.join(NAMES)}")
    return importlib.import_module(f"{__name__}.{name}")


def _source_hash(name: str) -> str:
    h = hashlib.sha256()
    for f in (_HERE / f"{name}.py", _HERE.parent / "params.py", _HERE.parent / "analysis" / "sensitivity.py"):
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def derive(name: str) -> dict:
    """The schema of model ``name``, read off the imported model (imports JAX)."""
    import itertools

    from ..analysis.sensitivity import QUANTITIES
    from ..params import specs

    module = get(name)
    model = module.MODEL
    options = list(inspect.signature(module.build).parameters) if hasattr(module, "build") else []
    quantities = {}  # per set of options switched on ("" for none), e.g. "ground_checks"
    for on in itertools.product((False, True), repeat=len(options)):
        built = module.build(**dict(zip(options, on))) if options else model
        quantities[",".join(o for o, v in zip(options, on) if v)] = QUANTITIES(built)
    positions = {c for d in model.domains for c in d.coordinates}
    plain = lambda v: None if v is None else float(v)  # noqa: E731
    return {
        "source": _source_hash(name),
        "params": {n: {"default": float(s["default"]), "doc": s["doc"], "lo": plain(s["lo"]),
                       "hi": plain(s["hi"]), "open_lo": bool(s["open_lo"])}
                   for n, s in specs(module.Params).items()},
        "section": list(model.section.coordinates),
        "angles": [c for c in model.section.coordinates if c in positions],
        "guess": {n: float(module.GUESS[n]) for n in model.section.coordinates},
        "domains": [[d.name, list(d.coordinates)] for d in model.domains],
        "options": options,
        "quantities": quantities,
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
    "options": [...], "quantities": {"opt1,opt2": {quantity: doc}}}`` of model
    ``name`` (``ValueError`` if there is none); ``quantities`` is keyed by the
    options switched on, ``""`` for none."""
    if name not in NAMES:
        raise ValueError(f"unknown model {name!r}; known models: {', '.join(NAMES)}")
    entry = _committed().get(name)
    if entry is None or entry.get("source") != _source_hash(name):
        entry = derive(name)
    return entry


def write() -> Path:
    """Rewrite ``schema.json`` from the models."""
    text = json.dumps({n: derive(n) for n in NAMES}, indent=1)
    _FILE.write_text(text + "\n")
    return _FILE


