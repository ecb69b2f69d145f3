"""Strain relaxation (paper Sec. 5): the grid, local step, filter, global step, solvers, `relax`."""

from ._api import relax as relax
from ._results import RESULTS as RESULTS
from ._sphere_api import SphereRelaxResult as SphereRelaxResult
from ._types import RelaxHistory as RelaxHistory
from ._types import RelaxResult as RelaxResult
