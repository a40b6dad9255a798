"""Compiled programs kept on disk with what their trace decided, so that a second
process loads an executable instead of tracing, lowering and compiling again.

JAX's persistent cache (:func:`jaxwalk.cli.compilation_cache`) saves XLA's
compile, but each process still traces and lowers every program (a second
``jaxwalk optimize configs/optimize_robust.toml``: 26.8 s of tracing and 6.0 s of
lowering on 2026-12-19). :func:`program` wraps a function as ``eqx.filter_jit``
does (array leaves traced, everything else static). Once :func:`enable` has named
a folder, a call looks its executable up there by a key of everything that decides
the program:

- jaxwalk's own source (every ``.py`` file of the package), the versions of jax,
  jaxlib, equinox, diffrax, optimistix and lineax, and ``XLA_FLAGS``;
- the function, and a fingerprint of its arguments: shapes, dtypes and weak types
  of the arrays, the values of everything else, walked through containers,
  dataclasses (``eqx.Module``), ``functools.partial`` and functions (their module,
  name, defaults and the contents of their closures).

An argument that cannot be fingerprinted that way (an object that is not data, a
function or class from outside jaxwalk and the libraries above, e.g. a model in a
user's own file) makes the call ``eqx.filter_jit``'s: never a program that might be
another one's. A file that cannot be read is compiled again and rewritten."""

import dataclasses
import enum
import functools
import hashlib
import importlib
import importlib.metadata
import os
import pickle
import platform
import re
import time
import types
import zlib
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

from .store import atomic

LOAD_EVENT = "/jaxwalk/executables/load_duration"  # jax.monitoring: seconds to load one
_DIR: list = [None]  # the folder, once enable() names one
_LIBRARIES = ("jax", "jaxlib", "equinox", "diffrax", "optimistix", "lineax")
_TRUSTED = ("jaxwalk",) + _LIBRARIES + ("numpy", "builtins", "math", "operator", "functools")
_LOADED: dict = {}  # key -> compiled, this process
MAX_BYTES = 2 * 2**30  # the folder's size past which its least recently used executables go


class _Unkeyable(Exception):
    pass


def enable(folder):
    """Keep executables in ``folder`` (``None``: stop)."""
    _DIR[0] = None if folder is None else Path(folder)


@functools.cache
def _environment() -> str:
    h = hashlib.sha256()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        h.update(path.relative_to(Path(__file__).parent).as_posix().encode())
        h.update(path.read_bytes())
    for lib in _LIBRARIES:
        h.update(f"{lib}={importlib.metadata.version(lib)}".encode())
    h.update(os.environ.get("XLA_FLAGS", "").encode())
    h.update(str(jax.config.jax_enable_x64).encode())
    # the machine: an executable is compiled for this CPU's instruction set
    h.update(f"{platform.machine()} {jax.devices()[0].device_kind} {_cpu_flags()}".encode())
    return h.hexdigest()


def _cpu_flags() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next((line for line in f if line.startswith(("flags", "Features"))), "")
    except OSError:
        return platform.processor()


def _trusted(module) -> bool:
    return isinstance(module, str) and module.split(".")[0] in _TRUSTED


def _walk(x, out: list, leaves: set):
    """Append a fingerprint of ``x`` to ``out`` (raises :class:`_Unkeyable`). An
    array whose id is in ``leaves`` (a leaf of the argument: traced) counts by its
    shape and dtype; any other (a closure's, a static field's: a constant of the
    program) by its values too."""
    if eqx.is_array(x):
        weak = bool(getattr(x, "weak_type", False))
        where = str(x.sharding) if getattr(x, "committed", False) else None  # placed by hand
        value = None if id(x) in leaves else hashlib.sha256(np.asarray(x).tobytes()).hexdigest()
        out.append(("array", tuple(np.shape(x)), str(x.dtype), weak, where, value))
    elif x is None or isinstance(x, (bool, int, float, complex, str, bytes, np.generic)):
        out.append((type(x).__name__, repr(x)))
    elif isinstance(x, (tuple, list)):
        out.append((type(x).__name__, len(x)))
        for v in x:
            _walk(v, out, leaves)
    elif isinstance(x, dict):
        out.append(("dict", len(x)))
        for k in sorted(x, key=repr):
            _walk(k, out, leaves)
            _walk(x[k], out, leaves)
    elif isinstance(x, enum.Enum) or isinstance(x, type):
        cls = x if isinstance(x, type) else type(x)
        if not _trusted(cls.__module__):
            raise _Unkeyable(cls)
        out.append(("type", cls.__module__, cls.__qualname__, getattr(x, "name", None)))
    elif isinstance(x, functools.partial):
        out.append(("partial",))
        _walk((x.func, x.args, x.keywords), out, leaves)
    elif isinstance(x, types.MethodType):
        out.append(("method",))
        _walk((x.__func__, x.__self__), out, leaves)
    elif isinstance(x, types.FunctionType):
        if not _trusted(x.__module__):
            raise _Unkeyable(x)
        out.append(("function", x.__module__, x.__qualname__))
        cells = tuple(c.cell_contents for c in x.__closure__ or ())
        _walk((cells, x.__defaults__, x.__kwdefaults__), out, leaves)
    elif isinstance(x, (types.BuiltinFunctionType, np.ufunc)):
        if not _trusted(getattr(x, "__module__", None) or "numpy"):
            raise _Unkeyable(x)
        out.append(("builtin", getattr(x, "__module__", None), x.__name__))
    elif isinstance(x, eqx.Module) and isinstance(getattr(type(x), "__wrapped__", None), property):
        # a wrapper (eqx.filter_jit's): the function it wraps, and its own options
        if not _trusted(type(x).__module__):
            raise _Unkeyable(type(x))
        out.append(("wrapper", type(x).__module__, type(x).__qualname__))
        _walk((x.__wrapped__, [(f.name, getattr(x, f.name)) for f in dataclasses.fields(x)
                               if not f.name.startswith("_")]), out, leaves)
    elif dataclasses.is_dataclass(x):
        cls = type(x)
        if not _trusted(cls.__module__):
            raise _Unkeyable(cls)
        out.append(("dataclass", cls.__module__, cls.__qualname__))
        for f in dataclasses.fields(x):
            out.append(f.name)
            _walk(getattr(x, f.name, None), out, leaves)
    else:
        raise _Unkeyable(type(x))


_MODULES: dict = {}  # id -> (module, fingerprint): held, so that its id stays its own


def _walked(x) -> str:
    """:func:`_walk` of one argument, as text; an ``eqx.Module`` (immutable: a model
    is walked once, not at every call) remembered."""
    if id(x) in _MODULES:
        return _MODULES[id(x)][1]
    out = []
    _walk(x, out, {id(v) for v in jax.tree.leaves(x)})
    text = repr(out)
    if isinstance(x, eqx.Module) and len(_MODULES) < 64 and not jax.tree.leaves(eqx.filter(x, eqx.is_array)):
        _MODULES[id(x)] = (x, text)  # no arrays: its fingerprint is all its own
    return text


def key(name: str, args: tuple) -> str | None:
    """The executable's key of ``name`` called on ``args``; ``None`` if ``args``
    cannot be fingerprinted."""
    try:
        text = repr([name] + [_walked(a) for a in args])
    except (_Unkeyable, RecursionError):
        return None
    return hashlib.sha256((_environment() + text).encode()).hexdigest()


def _skeleton(x, leaves: list):
    """``x`` with its arrays replaced by their index in ``leaves`` (which it fills),
    modules by ``(class, fields)``: plain data, to pickle. (Not a pickled
    ``PyTreeDef``: an equinox module's comes back holding a copy of equinox's
    sentinel, unequal to the original, so that trees rebuilt from it would not
    match trees built in the process.)"""
    if eqx.is_array(x):
        leaves.append(x)
        return ("A", len(leaves) - 1)
    if isinstance(x, (tuple, list)):
        return (type(x).__name__, [_skeleton(v, leaves) for v in x])
    if isinstance(x, dict):
        return ("dict", [(k, _skeleton(v, leaves)) for k, v in x.items()])
    if isinstance(x, eqx.Module):
        fields = [(f.name, _skeleton(getattr(x, f.name), leaves)) for f in dataclasses.fields(x)]
        return ("M", type(x).__module__, type(x).__qualname__, fields)
    if x is None or isinstance(x, (bool, int, float, str)):
        return ("V", x)
    raise _Unkeyable(type(x))


def _build(s, leaves):
    kind = s[0]
    if kind == "A":
        return leaves[s[1]]
    if kind in ("tuple", "list"):
        return {"tuple": tuple, "list": list}[kind](_build(v, leaves) for v in s[1])
    if kind == "dict":
        return {k: _build(v, leaves) for k, v in s[1]}
    if kind == "M":
        cls = functools.reduce(getattr, s[2].split("."), importlib.import_module(s[1]))
        obj = object.__new__(cls)  # as equinox's own unflatten does
        for name, v in s[3]:
            object.__setattr__(obj, name, _build(v, leaves))
        return obj
    return s[1]


def _compile(fn, static, treedef, leaves):
    """``(executable, output skeleton, whether it may be saved)``."""
    skeleton = []

    def flat(*xs):
        out = fn(*eqx.combine(jax.tree.unflatten(treedef, xs), static))
        out_leaves = []
        skeleton.append(_skeleton(out, out_leaves))
        return out_leaves

    lowered = jax.jit(flat).lower(*leaves)
    # an executable calls its custom-call targets by address: LAPACK's are registered
    # by a lowering (or _load's initialize_lapack), any other one is not known here
    savable = _DIR[0] is not None and all(
        t.startswith("lapack_") for t in re.findall(r"custom_call @([\w.]+)", lowered.as_text()))
    return lowered.compile(), skeleton[0], savable


def _load(path: Path):
    from jax._src.lax.linalg import initialize_lapack
    from jax.experimental import serialize_executable

    initialize_lapack()  # a process that loads instead of lowering has not registered LAPACK
    t = time.perf_counter()
    with open(path, "rb") as f:
        blob, in_tree, out_tree, skeleton = pickle.loads(zlib.decompress(f.read()))
    compiled = serialize_executable.deserialize_and_load(blob, in_tree, out_tree)
    jax.monitoring.record_event_duration_secs(LOAD_EVENT, time.perf_counter() - t)
    try:
        os.utime(path)  # used now: the last to go (_evict)
    except OSError:
        pass
    return compiled, skeleton


def _save(path: Path, compiled, skeleton):
    from jax.experimental import serialize_executable

    data = zlib.compress(pickle.dumps((*serialize_executable.serialize(compiled), skeleton)), 1)  # 66 -> 9 MB
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic(path, lambda f: f.write(data))


def _evict(folder: Path, keep: Path, limit: int | None = None):
    """Remove the least recently used executables of ``folder`` (by modification
    time: a load touches its file) until it holds at most ``limit`` bytes
    (:data:`MAX_BYTES`), ``keep`` spared. Every change to jaxwalk's source or to a
    library's version makes new keys, so without this the folder only grows."""
    limit = MAX_BYTES if limit is None else limit
    files = []
    for p in folder.glob("*.exe"):
        try:
            st = p.stat()
        except OSError:  # removed meanwhile by another process
            continue
        files.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in files)
    for _, size, p in sorted(files):
        if total <= limit:
            break
        if p != keep:
            p.unlink(missing_ok=True)
            total -= size


def _obtain(fn, k, static, treedef, leaves):
    """``(executable, output skeleton)`` of key ``k``: loaded from the folder, else
    compiled (and saved there). Not in a process of several (``jax.distributed``):
    an executable is bound to its devices, and one saved by a process alone fails
    there (``execute_sharded_on_local_devices``: 1 shard expected)."""
    folder = None if jax.process_count() > 1 else _DIR[0]
    path = None if folder is None else folder / f"{fn.__name__}-{k}.exe"
    if path is not None and path.exists():
        try:
            return _load(path)
        except Exception:  # written by another version, unreadable: compiled again
            pass
    compiled, skeleton, savable = _compile(fn, static, treedef, leaves)
    if savable and path is not None:
        try:
            _save(path, compiled, skeleton)
            _evict(path.parent, path)
        except Exception:  # a full disk, an executable XLA cannot serialize: not kept
            pass
    return compiled, skeleton


def program(fn):
    """``fn`` as ``eqx.filter_jit(fn)`` (array leaves traced, the rest static), its
    executables kept by key in this process and, once :func:`enable` has named a
    folder, on disk (the module docstring). Called inside another trace, or on
    arguments that cannot be fingerprinted, it is ``eqx.filter_jit(fn)``."""
    jitted = eqx.filter_jit(fn)
    name = f"{fn.__module__}.{fn.__qualname__}"

    @functools.wraps(fn)
    def call(*args):
        dynamic, static = eqx.partition(args, eqx.is_array)
        leaves, treedef = jax.tree.flatten(dynamic)
        if any(isinstance(v, jax.core.Tracer) for v in leaves) or (k := key(name, args)) is None:
            return jitted(*args)
        if k not in _LOADED:
            try:
                _LOADED[k] = _obtain(fn, k, static, treedef, leaves)
            except _Unkeyable:  # an output that is not arrays, containers and modules
                return jitted(*args)
        compiled, skeleton = _LOADED[k]
        return _build(skeleton, compiled(*leaves))

    call.lower = jitted.lower  # the same program, for the benchmarks' line counts
    return call
