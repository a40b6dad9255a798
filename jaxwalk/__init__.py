"""jaxwalk: differentiable simulation and gait search for hybrid bipedal walkers."""

import os

# Equinox's runtime checks (lineax's, diffrax's SaveAt validation) become NaNs, not
# host callbacks: a program holding a callback is never written to JAX's persistent
# compilation cache, and jaxwalk reports every failure as a status anyway. Read
# when equinox is first imported, so it is set before (an explicit value wins).
os.environ.setdefault("EQX_ON_ERROR", "nan")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from . import models  # noqa: E402
from .hybrid import Domain, HybridModel, Mechanics, Section, mechanical  # noqa: E402
from .mechanics import Lagrangian, PointMasses, point_mass_energies  # noqa: E402
from .simulate import Solver, StepInfo, approach, flow, step, step_map, trajectory, walk  # noqa: E402
from .status import STATUSES  # noqa: E402
