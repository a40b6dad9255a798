"""jaxwalk: differentiable simulation and gait search for hybrid bipedal walkers.

Importing the package imports no JAX: the command line answers ``--help``, lists
parameters and rejects a bad config before JAX loads. The public names below are
imported on first use (PEP 562); float64 is on whenever JAX loads.
"""

import importlib
import os
import sys

# float64 everywhere: read by JAX when it is first imported; set on the live config
# if it already was.
os.environ["JAX_ENABLE_X64"] = "1"
# Equinox's runtime checks (lineax's, diffrax's SaveAt validation) become NaNs, not
# host callbacks: a program holding a callback is never written to JAX's persistent
# compilation cache, and jaxwalk reports every failure as a status anyway. Read
# when equinox is first imported, so it is set before (an explicit value wins).
os.environ.setdefault("EQX_ON_ERROR", "nan")
if "jax" in sys.modules:
    sys.modules["jax"].config.update("jax_enable_x64", True)

_PUBLIC = {
    "models": None,
    **dict.fromkeys(("Domain", "HybridModel", "Mechanics", "Section", "mechanical"), "hybrid"),
    **dict.fromkeys(("Lagrangian", "PointMasses", "point_mass_energies"), "mechanics"),
    **dict.fromkeys(("Solver", "StepInfo", "approach", "flow", "step", "step_map", "trajectory", "walk"),
                    "simulate"),
    "STATUSES": "status",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'jaxwalk' has no attribute {name!r}")
    module = _PUBLIC[name]
    if module is None:
        return importlib.import_module(f"{__name__}.{name}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
