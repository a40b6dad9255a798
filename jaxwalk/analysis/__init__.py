"""Analyses on top of the step map; they never know which robot they are given."""

from .fixedpoint import Gait, eigenvalues, find_gait, gait_status, linearise
from .continuation import Branch, bifurcations_between, continue_gait
from .sensitivity import known_quantities, fixed_point, quantities
from .batched import Lanes, find_gaits
from .lyapunov import invariant_radius, lyapunov_matrix
