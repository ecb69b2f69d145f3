"""What the evaluation programs of a `MeshSurface` read, in lengths that similar meshes share.

A compiled program is keyed by the shapes of its arguments and by their static fields. A
`MeshSurface` has the lengths `#V` and `#F` of its own mesh and a static repair report, so every
frame of a sequence meshed anew (each with a few vertices more or less) compiled its own point
evaluation, Jacobian and transfer programs: 13 XLA compilations a frame, most of a re-meshed
LV cycle's time. `mesh_arrays(mesh)` gives the vertices, faces, map and locator with their
lengths padded to `padded_length` (the added rows copy the first one: no face and no query
reaches them, so every result is the same) and no report, so meshes of similar size share
programs.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._surfaces._surface import wrap_parameters
from .._util.arrays import device_array, pad_rows, padded_length
from .._util.derived import derived


class MeshArrays(eqx.Module):
    """The arrays of a `MeshSurface` that locating and interpolating read (`mesh_arrays`): `V`
    (#V' by 3), `F` (#F' by 3), `uv` (#V' by 2, or 3 on the sphere) and the locator `grid`,
    `#V' >= #V` and `#F' >= #F` padded lengths."""

    V: Float[Array, "nv 3"]
    F: Int[Array, "nf 3"]
    uv: Float[Array, "nv d"]
    grid: eqx.Module
    periodic_s: bool = eqx.field(static=True)
    on_sphere: bool = eqx.field(static=True)

    def wrap(self, st: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """`st` in the parameter domain (`AbstractSurface.wrap`)."""
        return wrap_parameters(st, self.periodic_s, self.on_sphere)


def mesh_arrays(mesh) -> MeshArrays:
    """`mesh`'s `MeshArrays`, kept while the mesh lives (built anew when it is traced)."""
    leaves = (mesh.V, mesh.F, mesh.uv, *jax.tree.leaves(mesh.grid))
    return derived(mesh, "arrays", lambda: _build(mesh), *leaves)


def _build(mesh) -> MeshArrays:
    nv, nf = padded_length(mesh.V.shape[0]), padded_length(mesh.F.shape[0])
    grid = mesh.grid
    if mesh.on_sphere:  # the sphere's triangle data is (9, #F); the flat grid pads its own rows
        grid = eqx.tree_at(lambda g: g.data, grid, _pad(grid.data, nf, axis=1))
    return MeshArrays(V=_pad(mesh.V, nv), F=_pad(mesh.F, nf), uv=_pad(mesh.uv, nv), grid=grid,
                      periodic_s=mesh.periodic_s, on_sphere=mesh.on_sphere)


def _pad(x, n: int, axis: int = 0):
    """`x` with entries appended along `axis` up to `n`: copies of its first (on the host where
    concrete: an eager device op would compile once per length)."""
    if x.shape[axis] >= n:
        return x
    if isinstance(x, jax.core.Tracer):
        first = jax.lax.slice_in_dim(x, 0, 1, axis=axis)
        return jnp.concatenate([x, jnp.repeat(first, n - x.shape[axis], axis=axis)], axis=axis)
    host = np.moveaxis(np.asarray(x), axis, 0)
    return device_array(np.moveaxis(pad_rows(host, n), 0, axis), dtype=x.dtype)
