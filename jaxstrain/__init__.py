"""jaxstrain: mechanical strain between surfaces in 3D, strain-relaxed correspondence, shape similarity."""

from importlib.metadata import PackageNotFoundError as _NotFound  # noqa: E402
from importlib.metadata import version as _version  # noqa: E402
from typing import TYPE_CHECKING as _TYPE_CHECKING  # noqa: E402

from . import shapes as shapes
from ._mesh import MeshCorrespondence as MeshCorrespondence
from ._mesh import MeshSurface as MeshSurface
from ._mesh import face_to_vertex as face_to_vertex
from ._mesh import read_mesh as read_mesh
from ._mesh import transfer_correspondence as transfer_correspondence
from ._mesh import tube_from_contours as tube_from_contours
from ._mesh import ventricle_tube as ventricle_tube
from ._mesh import write_mesh as write_mesh
from ._relax import RESULTS as RESULTS
from ._relax import RelaxHistory as RelaxHistory
from ._relax import RelaxResult as RelaxResult
from ._relax import relax as relax
from ._similarity import similarity as similarity
from ._similarity import similarity_matrix as similarity_matrix
from ._strain import StrainField as StrainField
from ._strain import mesh_principal_strains as mesh_principal_strains
from ._strain import mesh_strain as mesh_strain
from ._strain import mesh_strain_unchecked as mesh_strain_unchecked
from ._strain import sample_circle as sample_circle
from ._strain import strain as strain
from ._strain import strain_from_F as strain_from_F
from ._strain import strain_from_points as strain_from_points
from ._strain import write_strain as write_strain
from ._surfaces import AbstractSurface as AbstractSurface
from ._surfaces import GridSurface as GridSurface
from ._surfaces import ParametricSurface as ParametricSurface
from ._surfaces import TransformedSurface as TransformedSurface
from ._surfaces import parameter_grid as parameter_grid
from ._surfaces import reparameterize as reparameterize
from ._util.cache import enable_compilation_cache as enable_compilation_cache

try:
    __version__ = _version("jaxstrain")  # one source of truth: pyproject.toml
except _NotFound:  # pragma: no cover - running from a source tree that is not installed
    __version__ = "0+unknown"

# Imported on first use: optimistix/lineax (relaxed_energy), libigl/SciPy (parameterize) and
# matplotlib (the `plot` module) add tenths of a second to `import jaxstrain`; most programs
# need none of them.
_LAZY = {"relaxed_energy": "._similarity._implicit", "parameterize": "._mesh._param"}
_LAZY_MODULES = {"plot": ".plot"}

if _TYPE_CHECKING:  # imported on first use at run time (__getattr__); seen by type checkers and the docs
    from . import plot as plot
    from ._mesh._param import parameterize as parameterize
    from ._similarity._implicit import relaxed_energy as relaxed_energy


def __getattr__(name):
    import importlib

    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    if name in _LAZY_MODULES:
        return importlib.import_module(_LAZY_MODULES[name], __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_LAZY_MODULES))

from ._util import cache as _cache  # noqa: E402

_cache._enable_default()  # persistent XLA cache unless JAXSTRAIN_COMPILATION_CACHE=0
