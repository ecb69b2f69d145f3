"""The result types of `relax`: `RelaxResult` (with its correspondence map) and `RelaxHistory`."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._strain._field import StrainField
from .._util.arrays import device_array
from ._grid import bilinear, wrap_delta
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
    """Outcome of `relax`, on the finest grid (ns, nt).

    - `st` (ns, nt, 2): reference grid parameters.
    - `phi` (ns, nt, 2): refined parameters on the deformed surface (`s` wrapped into
      [0, 1) on a periodic surface): `reference(st[i, j])` corresponds to `deformed(phi[i, j])`.
    - `ref_points`, `def_points` (ns, nt, 3): `reference(st)` and `deformed(phi)` (plus `origin`).
    - `strain_before`, `strain_after`: `StrainField` on the grid (8-neighbour
      least-squares deformation gradient, the measure the relaxation uses) for the
      initial correspondence (`phi = st`) and the refined one.
    - `history`: a `RelaxHistory` (energy and variation per iteration).
    - `iterations`: iterations per level, coarse to fine (Python ints; under
      `jax.jit`/`jax.vmap` arrays, as are `converged` and `result`).
    - `converged`: every level converged (result 0) or stagnated (result 4).
    - `result`: the first failing level's code (1 maximum iterations, 2 stalled on
      fold-over, 3 non-finite, 5 diverged: the variation grew to 3x its start without
      improving on it, the start map is returned); else 4 if a level stagnated (the strain
      variation stopped improving, or grew back to 3x its best: the least-variation map is
      kept), else 0; `message` explains it.
    - `periodic_s`: whether `s` wraps.
    - `alignment`: the `Alignment` `relax` applied before relaxing (two `MeshSurface`s with
      `align="auto"`), else `None`.
    - `deformed`: the deformed surface `phi` is a map onto: the aligned mesh where an alignment
      gave the deformed mesh new uv (`deformed(phi)` is then `def_points`, not the input mesh at
      `phi`), else the deformed surface passed in. `transfer_correspondence(reference, deformed,
      result)` uses it in place of the input mesh (same vertices and faces).

    `map(st)` carries reference parameters through the correspondence; `map_only()` is that
    map without the rest of the result (a `GridMap`: pass `result.map_only().map` into your own
    jitted functions so that they are keyed by the grid, not by the run's iteration counts).
    """

    st: Float[Array, "ns nt 2"]
    phi: Float[Array, "ns nt 2"]
    ref_points: Float[Array, "ns nt 3"]
    def_points: Float[Array, "ns nt 3"]
    strain_before: StrainField
    strain_after: StrainField
    history: RelaxHistory
    iterations: tuple[int | Int[Array, ""], ...]
    converged: bool | Bool[Array, ""]
    result: int | Int[Array, ""]
    periodic_s: bool = eqx.field(static=True)
    alignment: object = eqx.field(static=True, default=None)
    deformed: object = None

    @property
    def message(self) -> str:
        if isinstance(self.result, jax.core.Tracer):
            return "result code known only when the traced computation runs"
        return RESULT_MESSAGES[int(self.result)]

    def map(self, st: Float[ArrayLike, "... 2"]) -> Float[Array, "... 2"]:
        """Carry reference parameters through the refined correspondence.

        Bilinear interpolation of the displacement `phi - st` on the grid (periodic
        in `s` where the surface is); returns deformed-surface parameters (..., 2)
        (`s` wrapped into [0, 1) on a periodic surface).
        """
        return self.map_only().map(st)

    def map_only(self) -> GridMap:
        """The correspondence map alone (`GridMap`: `phi`, `st`, `periodic_s`)."""
        return GridMap(self.phi, self.st, self.periodic_s)


class GridMap(eqx.Module):
    """`RelaxResult.map` without the rest of the result. A compiled program that takes the map
    (e.g. `transfer_correspondence`'s) is then keyed by the grid alone: a whole result would
    key it by its iteration counts, outcome and alignment too, a new program for every run."""

    phi: Float[Array, "ns nt 2"]
    st: Float[Array, "ns nt 2"]
    periodic_s: bool = eqx.field(static=True)

    def map(self, st: Float[ArrayLike, "... 2"]) -> Float[Array, "... 2"]:
        """As `RelaxResult.map`."""
        return _map_points(self.phi, self.st, st, self.periodic_s)


@functools.partial(jax.jit, static_argnames="periodic_s")
def _map_points(phi, grid_st, st, periodic_s: bool):
    """`RelaxResult.map` as one program (eagerly, the interpolation was ~40 dispatches)."""
    st = device_array(st).astype(phi.dtype)
    disp = wrap_delta(phi - grid_st, periodic_s)
    out = st + bilinear(disp, st, periodic_s)
    if periodic_s:
        out = out.at[..., 0].set(jnp.mod(out[..., 0], 1.0))
    return out
