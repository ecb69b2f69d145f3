"""jaxstrain: mechanical strain between surfaces in 3D, strain-relaxed correspondence, shape similarity."""

from . import shapes as shapes
from ._cache import enable_compilation_cache as enable_compilation_cache
from ._contours import tube_from_contours as tube_from_contours
from ._field import StrainField as StrainField
from ._field import strain_from_F as strain_from_F
from ._grid import parameter_grid as parameter_grid
from ._gridsurface import GridSurface as GridSurface
from ._io import read_mesh as read_mesh
from ._io import write_mesh as write_mesh
from ._io import write_strain as write_strain
from ._mesh import MeshSurface as MeshSurface
from ._mesh_strain import face_to_vertex as face_to_vertex
from ._mesh_strain import mesh_principal_strains as mesh_principal_strains
from ._mesh_strain import mesh_strain as mesh_strain
from ._mesh_strain import mesh_strain_unchecked as mesh_strain_unchecked
from ._relax import RelaxHistory as RelaxHistory
from ._relax import RelaxResult as RelaxResult
from ._relax import relax as relax
from ._similarity import similarity as similarity
from ._similarity import similarity_matrix as similarity_matrix
from ._strain import sample_circle as sample_circle
from ._strain import strain as strain
from ._strain import strain_from_points as strain_from_points
from ._surface import AbstractSurface as AbstractSurface
from ._surface import ParametricSurface as ParametricSurface
from ._surface import TransformedSurface as TransformedSurface
from ._surface import reparameterize as reparameterize
from ._transfer import MeshCorrespondence as MeshCorrespondence
from ._transfer import transfer_correspondence as transfer_correspondence
from ._ventricle import ventricle_tube as ventricle_tube

__version__ = "0.1.0"

# Imported on first use: optimistix/lineax (relaxed_energy) and libigl/SciPy (parameterize)
# add about 0.35 s to `import jaxstrain` and most programs need neither.
_LAZY = {"relaxed_energy": "._implicit", "parameterize": "._param"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))

from . import _cache  # noqa: E402

_cache._enable_default()  # persistent XLA cache unless JAXSTRAIN_COMPILATION_CACHE=0
