"""Surfaces on the parameter domain: the abstract interface, parametric and grid surfaces."""

from ._domain import parameter_grid as parameter_grid
from ._gridsurface import GridSurface as GridSurface
from ._surface import AbstractSurface as AbstractSurface
from ._surface import ParametricSurface as ParametricSurface
from ._surface import TransformedSurface as TransformedSurface
from ._surface import reparameterize as reparameterize
