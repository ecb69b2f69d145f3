"""Strain relaxation (paper Sec. 5), the engine: the domain grids, local step, filter, global step,
solvers, level loop and result (`relax` itself, which pairs two surfaces, is `_pairing`'s)."""

from ._results import RESULTS as RESULTS
from ._types import RelaxHistory as RelaxHistory
from ._types import RelaxResult as RelaxResult


def __getattr__(name):
    if name == "SphereRelaxResult":  # one result type for every domain now
        import warnings

        warnings.warn(
            "SphereRelaxResult is deprecated: relax returns a RelaxResult on every domain "
            "(result.domain == 'sphere' on closed surfaces); the alias goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return RelaxResult
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
