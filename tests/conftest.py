"""Shared, session-cached gaits (compiling a step map dominates test time)."""

import functools
import os
import tempfile

# The commands run in-process here turn on JAX's persistent compilation cache: give
# the session a cache of its own, so that it never reads entries another process
# (a second test run, a study) is writing at the same moment. (A test process that
# holds many hundreds of compiled programs has crashed inside XLA, compiling or
# loading one more: tests that run whole commands on new models do so in a
# subprocess, as tests/test_recipes.py does.)
os.environ.setdefault("JAXWALK_CACHE", tempfile.mkdtemp(prefix="jaxwalk-test-cache-"))

import jax.numpy as jnp  # noqa: E402

import jaxwalk as jw  # noqa: E402
from jaxwalk import models  # noqa: E402
from jaxwalk.analysis import find_gait  # noqa: E402

TIGHT = jw.Solver(rtol=1e-12, atol=1e-13)


@functools.cache
def gait(name: str, start: tuple | None = None, **overrides):
    """The fixed point of a zoo model from ``start`` (default its GUESS), with
    some parameters overridden."""
    m = models.get(name)
    p = m.Params(**overrides)
    z0 = jnp.array(start or [m.GUESS[c] for c in m.MODEL.section.coordinates])
    return m, p, find_gait(m.MODEL, z0, p, TIGHT)
