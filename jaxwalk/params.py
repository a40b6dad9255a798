"""Parameter fields with documented bounds, read by :mod:`jaxwalk.config`.

Each model's parameters are an ``equinox.Module`` of float64 scalar arrays; a gain
or a mass is data, not a constant of the compiled program.
"""

import dataclasses

import equinox as eqx
import jax.numpy as jnp


def _scalar(x):
    return jnp.asarray(x, dtype=float)


def param(default: float, doc: str, *, lo: float | None = None, hi: float | None = None,
          open_lo: bool = True, tunable: bool = True):
    """A scalar parameter with default and bounds ``lo < x <= hi`` (``lo <= x`` if
    ``open_lo`` is False); ``tunable=False``: a switch or a threshold, not a design
    variable (``jaxwalk optimize`` refuses to tune it)."""
    meta = {"doc": doc, "lo": lo, "hi": hi, "open_lo": open_lo, "tunable": tunable}
    return eqx.field(default=default, converter=_scalar, metadata=meta)


# Plausible ranges shared by every walker (a value outside is a typo, not a robot).
def mass(default: float, doc: str):
    """A mass [kg] in [1e-4, 1e4]."""
    return param(default, doc, lo=1e-4, hi=1e4, open_lo=False)


def length(default: float, doc: str):
    """A length [m] in [1e-3, 100]."""
    return param(default, doc, lo=1e-3, hi=100.0, open_lo=False)


def small_angle(default: float, doc: str):
    """A ground slope or a controlled-symmetries shift [rad] in [-0.5, 0.5]."""
    return param(default, doc, lo=-0.5, hi=0.5, open_lo=False)


def gravity(default: float = 9.81):
    """Gravity [m/s^2] in (0, 100]."""
    return param(default, "gravity [m/s^2]", lo=0.0, hi=100.0)


def fall_height(default: float = 0.5):
    """The fall threshold: the hip's height as a fraction of the leg, in (0, 1]."""
    return param(default, "fall when the hip is below this fraction of l", lo=0.0, hi=1.0, tunable=False)


def specs(params_cls) -> dict[str, dict]:
    """``{name: {"default", "doc", "lo", "hi", "open_lo"}}`` of a params class."""
    out = {}
    for f in dataclasses.fields(params_cls):
        out[f.name] = {"default": f.default, **f.metadata}
    return out


def replace(p, **values):
    """A copy of ``p`` with some fields replaced."""
    return dataclasses.replace(p, **values)
