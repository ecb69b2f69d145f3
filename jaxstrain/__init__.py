"""jaxstrain: mechanical strain between surfaces in 3D, strain-relaxed correspondence, shape similarity."""

from . import shapes as shapes
from ._field import StrainField as StrainField
from ._field import strain_from_F as strain_from_F
from ._gridsurface import GridSurface as GridSurface
from ._mesh_strain import face_to_vertex as face_to_vertex
from ._mesh_strain import mesh_strain as mesh_strain
from ._mesh_strain import mesh_strain_unchecked as mesh_strain_unchecked
from ._strain import strain as strain
from ._surface import AbstractSurface as AbstractSurface
from ._surface import ParametricSurface as ParametricSurface
from ._surface import reparameterize as reparameterize

__version__ = "0.1.0"
