"""The result types of `relax`, one for every domain: `RelaxResult` (with its correspondence map
`GridMap`) and `RelaxHistory`."""

from __future__ import annotations

import equinox as eqx
import jax
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._strain._field import StrainField
from .._util.arrays import device_array
from ._results import RESULT_MESSAGES


class RelaxHistory(eqx.Module):
    """Per-iteration record over all levels, coarse to fine.

    - `energy`: mean strain energy `E1^2 + E2^2` over the grid points of that level.
    - `variation`: mean over grid points of `(E1 - <E1>)^2 + (E2 - <E2>)^2`, `<.>`
      the mean over the 8 neighbours: what the relaxation removes.
    - `level`: the level index (0 = coarsest) of each entry.
    """

    energy: Float[Array, " k"]
    variation: Float[Array, " k"]
    level: Int[Array, " k"]


class RelaxResult(eqx.Module):
    """Outcome of `relax`, on the finest grid, on every domain (`domain`: `"square"`, `"strip"`
    or `"sphere"`). Shapes: `(ns, nt, ...)` on the square and the strip, `(N, ...)` on the cubed
    sphere (N = 6 n^2 points).

    - `st`: reference grid parameters ((ns, nt, 2) points of D; on the sphere unit vectors (N, 3)).
    - `phi`: refined parameters on the deformed surface, the same shape (`s` wrapped into
      [0, 1) on the strip; on the sphere in the deformed surface's own parameterisation, the
      alignment `rotation` applied): `reference(st[i])` corresponds to `deformed(phi[i])`.
    - `ref_points`, `def_points` (..., 3): `reference(st)` and `deformed(phi)` (plus `origin`).
    - `strain_before`, `strain_after`: `StrainField` on the grid (8-neighbour
      least-squares deformation gradient, the measure the relaxation uses) for the
      initial correspondence (the identity, aligned) and the refined one.
    - `history`: a `RelaxHistory` (energy and variation per iteration).
    - `iterations`: iterations per level, coarse to fine (Python ints; under
      `jax.jit`/`jax.vmap` arrays, as are `converged` and `result`).
    - `converged`: every level converged (result 0) or stagnated (result 4).
    - `result`: the first failing level's code (1 maximum iterations, 2 stalled on
      fold-over, 3 non-finite, 5 diverged: the variation grew to 3x its start without
      improving on it, the start map is returned); else 4 if a level stagnated (the strain
      variation stopped improving, or grew back to 3x its best: the least-variation map is
      kept, or the last one where the energy had settled to 100 rtol), else 0; `message` explains it.
    - `grid`: the finest level's grid (`domain`, `shape`; on the sphere `n`, also `grid_n`).
    - `rotation`: on the sphere the alignment of the two spherical maps (3, 3) (`det = -1` for a
      reflection); `None` elsewhere.
    - `alignment`: the `Alignment` (or `SphereAlignment`) `relax` applied before relaxing (two
      `MeshSurface`s with `align="auto"`), else `None`.
    - `deformed`: the deformed surface `phi` is a map onto: the aligned mesh where an alignment
      gave the deformed mesh new uv (`deformed(phi)` is then `def_points`, not the input mesh at
      `phi`), else the deformed surface passed in (or `None`). `transfer_correspondence(reference,
      deformed, result)` uses it in place of the input mesh (same vertices and faces).

    `map(st)` carries reference parameters through the correspondence; `map_only()` is that
    map without the rest of the result (a `GridMap`: pass `result.map_only().map` into your own
    jitted functions so that they are keyed by the grid, not by the run's iteration counts).
    """

    st: Float[Array, "..."]
    phi: Float[Array, "..."]
    ref_points: Float[Array, "... 3"]
    def_points: Float[Array, "... 3"]
    strain_before: StrainField
    strain_after: StrainField
    history: RelaxHistory
    iterations: tuple[int | Int[Array, ""], ...]
    converged: bool | Bool[Array, ""]
    result: int | Int[Array, ""]
    grid: object
    rotation: Float[Array, "3 3"] | None = None
    alignment: object = None
    deformed: object = None

    @property
    def domain(self) -> str:
        """`"square"`, `"strip"` or `"sphere"`: the parameter domain the relaxation ran on."""
        return self.grid.domain

    @property
    def periodic_s(self) -> bool:
        return self.grid.domain == "strip"

    @property
    def grid_n(self) -> int:
        """The cubed sphere's cells per face side (the sphere only)."""
        if self.domain != "sphere":
            raise AttributeError(f"grid_n is the cubed sphere's; this result is on the {self.domain}")
        return self.grid.n

    @property
    def message(self) -> str:
        if isinstance(self.result, jax.core.Tracer):
            return "result code known only when the traced computation runs"
        return RESULT_MESSAGES[int(self.result)]

    def map(self, st: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """Carry reference parameters through the refined correspondence.

        On the square and the strip: bilinear interpolation of the displacement `phi - st` on the
        grid (periodic in `s` on the strip) at points (..., 2) of D; returns deformed-surface
        parameters (..., 2) (`s` wrapped into [0, 1) on the strip). On the sphere: unit vectors
        (..., 3), the aligned `phi` interpolated piecewise-linearly on the grid's triangulation,
        normalised, the alignment `rotation` applied.
        """
        return self.map_only().map(st)

    def map_only(self) -> GridMap:
        """The correspondence map alone (`GridMap`: `phi`, the grid, `rotation`)."""
        return GridMap(self.phi, self.grid, self.rotation)


class GridMap(eqx.Module):
    """`RelaxResult.map` without the rest of the result. A compiled program that takes the map
    (e.g. `transfer_correspondence`'s) is then keyed by the grid alone: a whole result would
    key it by its iteration counts, outcome and alignment too, a new program for every run."""

    phi: Float[Array, "..."]
    grid: object
    rotation: Float[Array, "3 3"] | None = None

    def map(self, st: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """As `RelaxResult.map`."""
        if self.grid.domain == "sphere":
            from .._surfaces._sphere import check_sphere_points

            st = check_sphere_points(st, "st")
        return _map_points(self.phi, self.grid, self.rotation, device_array(st).astype(self.phi.dtype))


@eqx.filter_jit
def _map_points(phi, grid, rotation, st):
    """`RelaxResult.map` as one program (eagerly, the interpolation was ~40 dispatches)."""
    return grid.map_points(phi, st, rotation)
