"""The paper's hybrid formalism (section II): constraints, impacts, domains, graph."""

from .constraints import Manipulator, Mechanics, multiplier
from .domain import Domain, DomainModes, Entry, closed_loop, mechanical, split
from .graph import HybridModel, Measures, Section, softmin
from .impact import ImpactReset, coordinate_map, impact_reset, plastic_impact
from .modes import Modes
