"""Shared, session-cached gaits (compiling a step map dominates test time)."""

import atexit
import collections
import contextlib
import functools
import logging
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile

# The commands run in-process here turn on JAX's persistent compilation cache: give
# every test process a cache of its own, so that it never reads entries another
# process (the other xdist worker, a second test run, a study) is writing at the
# same moment, and remove it at exit. xdist workers inherit the controller's
# environment, so a worker replaces the cache the controller made (it once shared
# it: a worker aborted inside JAX's cache write). A JAXWALK_CACHE of the user's own
# is kept (e.g. a warm cache for a quicker local run). (A test process that holds
# many hundreds of compiled programs has crashed inside XLA, compiling or loading
# one more: tests that run whole commands on new models do so in a subprocess, as
# tests/test_recipes.py does.)
# The executables kept with their traces (jaxwalk.executables) would be written for
# nothing: a test process's cache is removed at its exit (tests/test_executables.py
# turns them on where it checks them).
os.environ.setdefault("JAXWALK_PROGRAMS", "")
if "JAXWALK_CACHE" not in os.environ or os.environ.get("JAXWALK_TEST_CACHE_MADE"):
    _cache = tempfile.mkdtemp(prefix="jaxwalk-test-cache-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAXWALK_CACHE"], os.environ["JAXWALK_TEST_CACHE_MADE"] = _cache, "1"

# Each test worker has about one core (-n 2 on two): there XLA's elemental emitter
# compiles 1.6-2.5x faster than its fusion emitters (jaxwalk.cli.elemental_emitter;
# answers move by rounding only). Set before JAX starts its backend.
from jaxwalk.cli import elemental_emitter  # noqa: E402  (imports no JAX)

elemental_emitter()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

import jaxwalk as jw  # noqa: E402
from jaxwalk import models  # noqa: E402
from jaxwalk.analysis import find_gait  # noqa: E402

TIGHT = jw.Solver(rtol=1e-12, atol=1e-13)

# Which tests share a pytest-xdist worker (``--dist loadgroup``, pyproject.toml): each
# file is a group of its own (its module fixtures and compiled programs are shared by
# its tests), but the files on the biped's mode table are one group: they compile the
# same step map and the table's closed-loop programs (2-16 s each), once for all of
# them. xdist starts the group with the most tests (this one) first.
GROUPS = {"test_paper_gait.py": "biped", "test_knees_feet.py": "biped", "test_modes.py": "biped"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        item.add_marker(pytest.mark.xdist_group(GROUPS.get(item.path.name, item.path.name)))


@contextlib.contextmanager
def counting_compiles():
    """The programs compiled inside the block, as ``{function name: count}`` (from
    ``jax.log_compiles``'s messages)."""
    counts = collections.Counter()
    handler = logging.Handler()

    def emit(record):
        m = re.match(r"Compiling jit\((\w+)\)", record.getMessage())
        if m:
            counts[m.group(1)] += 1

    handler.emit = emit
    logging.getLogger("jax").addHandler(handler)
    try:
        with jax.log_compiles():
            yield counts
    finally:
        logging.getLogger("jax").removeHandler(handler)


@functools.cache
def gait(name: str, start: tuple | None = None, **overrides):
    """The fixed point of a zoo model from ``start`` (default its GUESS), with
    some parameters overridden."""
    m = models.get(name)
    p = m.Params(**overrides)
    z0 = jnp.array(start or [m.GUESS[c] for c in m.MODEL.section.coordinates])
    return m, p, find_gait(m.MODEL, z0, p, TIGHT)


def compass_field_hlo() -> str:
    """The compass's vector field lowered for one state, StableHLO in lower case."""
    module = models.get("compass")
    d, x, p = module.MODEL.domains[0], jnp.asarray([0.3, -0.3, -1.0, -1.5]), module.Params()
    entry = d.entry(jnp.asarray(0.0), x, p)
    return jax.jit(lambda x: d.vector_field(0.0, x, entry, p)).lower(x).as_text().lower()


def free_port() -> int:
    """A TCP port nothing listens at now (the OS's choice)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def processes(argv: list, n: int, logs, caches) -> list[subprocess.Popen]:
    """``jaxwalk *argv`` as processes ``0 .. n-1`` of one ``jax.distributed`` job on
    localhost (JAX's own coordinator, in process 0, at a free port). Process ``k``
    writes ``logs/p<k>.out`` and ``.err`` and keeps its compiled programs in
    ``caches/<k>`` (one process per cache: never two writing it at once; a later
    launch reuses it). This process's XLA settings are theirs; no cluster variable
    of an enclosing job (SLURM, Open MPI) reaches them."""
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SLURM_", "OMPI_", "PMI_"))}
    out = []
    for k in range(n):
        log = {f: open(os.path.join(logs, f"p{k}.{f}"), "w") for f in ("out", "err")}
        out.append(subprocess.Popen(
            [sys.executable, "-m", "jaxwalk.cli", *map(str, argv), "--quiet", "--coordinator", f"127.0.0.1:{port}",
             "--num-processes", str(n), "--process-id", str(k)],
            stdout=log["out"], stderr=log["err"], env={**env, "JAX_PLATFORMS": "cpu",
                                                       "JAXWALK_CACHE": os.path.join(caches, str(k))}))
        for f in log.values():
            f.close()
    return out


def finish(procs: list[subprocess.Popen], timeout: float) -> list[int]:
    """Their exit codes, each waited for at most ``timeout`` s (then all are killed:
    a hang fails the test, it never stalls the suite)."""
    try:
        return [p.wait(timeout=timeout) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def flow_of(domain, t0, x0, p, solver):
    """One domain's flow through the core (:func:`jaxwalk.flow` on a table of that domain alone)."""
    import jaxwalk as jw
    from jaxwalk.hybrid import DomainModes

    return jw.flow(DomainModes((domain,)), 0, t0, x0, p, solver)
