"""jaxstrain: mechanical strain between surfaces in 3D, strain-relaxed correspondence, shape similarity."""

# Every public name is imported on first use (PEP 562 `__getattr__`), so that `import jaxstrain`
# and the command line start without importing JAX: the command line then handles Ctrl-C and
# errors from its first moment. The persistent XLA compilation cache is switched on with the
# first public name used (or now, if JAX is already imported).
from importlib.metadata import PackageNotFoundError as _NotFound
from importlib.metadata import version as _version
from typing import TYPE_CHECKING as _TYPE_CHECKING

try:
    __version__ = _version("jaxstrain")  # one source of truth: pyproject.toml
except _NotFound:  # pragma: no cover - running from a source tree that is not installed
    __version__ = "0+unknown"

_LAZY = {
    "enable_compilation_cache": "._util.cache",
    "Alignment": "._mesh",
    "align": "._mesh",
    "RepairReport": "._mesh",
    "repair_mesh": "._mesh",
    "MeshCorrespondence": "._mesh",
    "MeshSurface": "._mesh",
    "cap_holes": "._mesh",
    "face_to_vertex": "._mesh",
    "read_mesh": "._mesh",
    "transfer_correspondence": "._mesh",
    "tube_from_contours": "._mesh",
    "ventricle_tube": "._mesh",
    "write_mesh": "._mesh",
    "RESULTS": "._relax",
    "RelaxHistory": "._relax",
    "RelaxResult": "._relax",
    "relax": "._pairing",
    "Track": "._sequence",
    "track": "._sequence",
    "similarity": "._similarity",
    "similarity_matrix": "._similarity",
    "AxisStrain": "._strain",
    "StrainField": "._strain",
    "area_mean": "._strain",
    "correspondence_strain": "._strain",
    "mesh_principal_strains": "._strain",
    "mesh_strain": "._strain",
    "peak": "._strain",
    "region_means": "._strain",
    "sample_circle": "._strain",
    "strain": "._strain",
    "strain_from_F": "._strain",
    "strain_from_points": "._strain",
    "strain_rate": "._strain",
    "write_strain": "._strain",
    "AbstractSurface": "._surfaces",
    "GridSurface": "._surfaces",
    "ParametricSurface": "._surfaces",
    "TransformedSurface": "._surfaces",
    "parameter_grid": "._surfaces",
    "reparameterize": "._surfaces",
    "relaxed_energy": "._similarity._implicit",
    "parameterize": "._mesh._param",
}
_LAZY_MODULES = {"plot": ".plot", "shapes": ".shapes"}
__all__ = sorted(set(_LAZY) | set(_LAZY_MODULES))

if _TYPE_CHECKING:  # imported on first use at run time (__getattr__); seen by type checkers and the docs
    from . import plot as plot
    from . import shapes as shapes
    from ._mesh import Alignment as Alignment
    from ._mesh import MeshCorrespondence as MeshCorrespondence
    from ._mesh import MeshSurface as MeshSurface
    from ._mesh import RepairReport as RepairReport
    from ._mesh import align as align
    from ._mesh import cap_holes as cap_holes
    from ._mesh import face_to_vertex as face_to_vertex
    from ._mesh import read_mesh as read_mesh
    from ._mesh import repair_mesh as repair_mesh
    from ._mesh import transfer_correspondence as transfer_correspondence
    from ._mesh import tube_from_contours as tube_from_contours
    from ._mesh import ventricle_tube as ventricle_tube
    from ._mesh import write_mesh as write_mesh
    from ._mesh._param import parameterize as parameterize
    from ._pairing import relax as relax
    from ._relax import RESULTS as RESULTS
    from ._relax import RelaxHistory as RelaxHistory
    from ._relax import RelaxResult as RelaxResult
    from ._sequence import Track as Track
    from ._sequence import track as track
    from ._similarity import similarity as similarity
    from ._similarity import similarity_matrix as similarity_matrix
    from ._similarity._implicit import relaxed_energy as relaxed_energy
    from ._strain import AxisStrain as AxisStrain
    from ._strain import StrainField as StrainField
    from ._strain import area_mean as area_mean
    from ._strain import correspondence_strain as correspondence_strain
    from ._strain import mesh_principal_strains as mesh_principal_strains
    from ._strain import mesh_strain as mesh_strain
    from ._strain import peak as peak
    from ._strain import region_means as region_means
    from ._strain import sample_circle as sample_circle
    from ._strain import strain as strain
    from ._strain import strain_from_F as strain_from_F
    from ._strain import strain_from_points as strain_from_points
    from ._strain import strain_rate as strain_rate
    from ._strain import write_strain as write_strain
    from ._surfaces import AbstractSurface as AbstractSurface
    from ._surfaces import GridSurface as GridSurface
    from ._surfaces import ParametricSurface as ParametricSurface
    from ._surfaces import TransformedSurface as TransformedSurface
    from ._surfaces import parameter_grid as parameter_grid
    from ._surfaces import reparameterize as reparameterize
    from ._util.cache import enable_compilation_cache as enable_compilation_cache


def _enable_cache() -> None:
    global _cache_enabled
    if not _cache_enabled:
        _cache_enabled = True
        from ._util import cache

        cache._enable_default()  # persistent XLA cache unless JAXSTRAIN_COMPILATION_CACHE=0


_cache_enabled = False


def __getattr__(name):
    import importlib

    if name == "mesh_strain_unchecked":  # deprecated (warns when called): not in dir() or the docs
        from ._strain._mesh_strain import mesh_strain_unchecked

        return mesh_strain_unchecked
    if name == "SphereRelaxResult":  # deprecated alias of RelaxResult (warns): not in dir() or the docs
        _enable_cache()
        from . import _relax

        return _relax.__getattr__(name)
    if name in _LAZY:
        _enable_cache()
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    if name in _LAZY_MODULES:
        _enable_cache()
        return importlib.import_module(_LAZY_MODULES[name], __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_LAZY_MODULES))


def _jax_already_imported() -> bool:
    import sys

    return "jax" in sys.modules


if _jax_already_imported():
    _enable_cache()
