"""Similarity of closed surfaces (the sphere domain): one pair, and the pairs of `similarity_matrix`.

On the sphere every pair is its own `relax` (aligned over the sphere's rotations and a reflection,
relaxed on a cubed sphere): the shapes are not resampled onto one grid, so pairs are not batched
into one program; they run one after another here, or as Dask tasks (a chunk of pairs per task).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._mesh._align import ALIGN_MODES
from .._pairing._api import relax
from .._pairing._sphere_api import check_sphere_grid
from .._relax._types import RelaxResult
from .._surfaces._surface import AbstractSurface
from ._matrix import assemble_matrix, pair_indices, relaxation_results
from ._plan import DEFAULT_GRID, _weighted_energy


def sphere_area_weights(reference: AbstractSurface, res: RelaxResult) -> Float[Array, " n"]:
    """Reference area of each cubed-sphere grid point: the area density `|J_1 x J_2|` (per unit
    solid angle, in any orthonormal tangent frame) times the point's cell solid angle."""
    J = reference.jacobian(res.st)
    density = jnp.linalg.norm(jnp.cross(J[..., 0], J[..., 1]), axis=-1)
    return density * res.grid.quadrature(density.dtype)


def sphere_grid_n(grid, surfaces) -> int:
    """The cubed sphere's `n` for the pairs of `surfaces`: `grid` itself (an integer >= 4), or for
    the similarity default (16 x 11) or `None` the meshes' default (from the smallest vertex
    count of all of them, `relax`'s rule), so that every pair shares one grid."""
    return check_sphere_grid(None if grid == DEFAULT_GRID else grid, *surfaces)


# On the sphere every pair is its own relaxation from an aligned start that is not the identity
# of one grid: similarity's (1e-5, 1e-12) and 100 iterations (then) stopped some starts early,
# so one pair gave 0.01487 or 0.02336 by vertex numbering and pose, both "converged" (issue 30,
# item 7). relax's defaults: 0.0238 for both.
SPHERE_TOL = (1e-6, 1e-12)
SPHERE_MAX_ITERATIONS = 500


def sphere_one_way(a, b, grid, relax_kwargs) -> tuple[Float[Array, ""], RelaxResult]:
    """`(distance, relax result)` of `a -> b` on the sphere (`relax`'s defaults for `tol` and
    `max_iterations`, `SPHERE_TOL`, `SPHERE_MAX_ITERATIONS`, unless given; `grid` the cubed
    sphere's `n`, `None` or 16 x 11 for the default)."""
    kwargs = {"tol": SPHERE_TOL, "max_iterations": SPHERE_MAX_ITERATIONS, **relax_kwargs}
    res = relax(a, b, grid=None if grid == DEFAULT_GRID else grid, **kwargs)
    return _weighted_energy(res.strain_after, sphere_area_weights(a, res)), res


def run_sphere_chunk(pool, ref_idx, def_idx, n: int, relax_kwargs: dict):
    """The pairs `pool[ref_idx[k]] -> pool[def_idx[k]]` of closed surfaces, one `relax` each
    (`throw=False`).

    **Returns:** `(distance, result, iterations, alignment)` NumPy arrays, one entry per pair
    (iterations summed over the levels; `alignment` an object array of `SphereAlignment` or
    `None`).
    """
    k = len(ref_idx)
    dist, code, its = np.zeros(k), np.zeros(k, np.int64), np.zeros(k, np.int64)
    alignment = np.empty(k, dtype=object)
    for e, (i, j) in enumerate(zip(ref_idx, def_idx, strict=True)):
        d, res = sphere_one_way(pool[i], pool[j], n, dict(relax_kwargs, throw=False))
        dist[e], code[e], its[e] = float(d), int(res.result), int(sum(res.iterations))
        alignment[e] = res.alignment
    return dist, code, its, alignment


def _dask_sphere_chunk(pool, ref_idx, def_idx, n, relax_kwargs, x64: bool):
    """A Dask task: a chunk of sphere pairs on the worker, in the client's precision."""
    with jax.enable_x64(x64):
        return run_sphere_chunk(pool, ref_idx, def_idx, n, relax_kwargs)


def run_sphere_pairs(
    pool, ref_idx, def_idx, n: int, relax_kwargs: dict, *, chunk_size, progress, client
):
    """All pairs `pool[ref_idx[k]] -> pool[def_idx[k]]` of closed surfaces: one after another
    here, or with `client=` one Dask task per `chunk_size` pairs (default 1).

    **Returns:** `(distance, result, iterations, alignment)` as `run_sphere_chunk`, length k.
    """
    from ._distributed import _check_chunk_size, run_chunked

    ref_idx, def_idx = np.asarray(ref_idx, np.int64), np.asarray(def_idx, np.int64)
    if not len(ref_idx):
        return np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64), np.empty(0, object)
    size = 1 if chunk_size is None else _check_chunk_size(chunk_size, [None])
    x64 = bool(jax.config.jax_enable_x64)
    pool = list(pool)
    return run_chunked(
        ref_idx,
        def_idx,
        size,
        lambda r, d: run_sphere_chunk(pool, r, d, n, relax_kwargs),
        progress=progress,
        client=client,
        pool=pool,
        task=(_dask_sphere_chunk, (n, relax_kwargs, x64)),
        pad=False,
    )


def sphere_matrix(
    shapes, targets, grid, symmetric, align, run, relax_kwargs, *, samples, devices, throw, return_info
):
    """`similarity_matrix` of closed surfaces: every entry one `similarity(a, b, grid=n)` (see its
    docstring; `run` holds `chunk_size`, `progress`, `client`)."""
    if align not in ALIGN_MODES:
        raise ValueError(f"align must be 'auto' or None, got {align!r}")
    for key, value in (("samples", samples), ("devices", devices)):
        if value is not None:
            raise ValueError(
                f"similarity_matrix: {key}= does not apply to closed surfaces (the sphere domain)"
            )
    pool = list(shapes) + ([] if targets is None else list(targets))
    n_grid = sphere_grid_n(grid, pool)
    n, m = len(shapes), len(shapes) if targets is None else len(targets)
    ii, jj, ref_idx, def_idx = pair_indices(n, None if targets is None else m, symmetric)
    kwargs = {"align": align, **relax_kwargs}
    dist, code, its, al = run_sphere_pairs(pool, ref_idx, def_idx, n_grid, kwargs, **run)
    D, R, IT = assemble_matrix(n, m, ii, jj, (dist, code, its), symmetric, targets is None, throw)
    if not return_info:
        return D
    k = len(ii)

    def objects(values):
        out = np.full((n, m), None, dtype=object)
        out[ii, jj] = values
        return out

    info = {"result": R, "iterations": IT, "alignment": objects(al[:k]), "grid": n_grid}
    info.update(relaxation_results(n, m, ii, jj, code))
    if targets is not None and symmetric:
        info["alignment_reverse"] = objects(al[k:])
    return D, info
