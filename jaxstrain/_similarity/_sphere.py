"""Similarity of closed surfaces (the sphere domain): one pair, and the pairs of `similarity_matrix`.

On the sphere every pair is set up as its own `relax` (aligned over the sphere's rotations and a
reflection, its start chosen, relaxed on a cubed sphere): the searches run one pair after another.
The relaxations of the pairs of one chunk whose set-ups have one structure (the same surface
types and array shapes: e.g. meshes smoothed at one sample count) then run as one batched program
(`relax_batch`, `jax.vmap` on accelerators, `lax.map` on CPU, as the square's matrix), the others
alone. Chunks run here, or as Dask tasks (a chunk of pairs per task).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._mesh._align import check_align
from .._pairing._api import relax, setup_with_defaults
from .._pairing._sphere_api import check_sphere_grid
from .._relax._levels import relax_levels
from .._relax._run import run_relax
from .._relax._steps import geometry, grid_strain_field, local_step
from .._relax._types import RelaxResult
from .._surfaces._surface import AbstractSurface
from .._util.compile import fast_jit
from ._matrix import matrix_result, pair_indices
from ._plan import DEFAULT_GRID, _weighted_energy, jacobian_area_weights, map_pairs


def sphere_area_weights(reference: AbstractSurface, grid) -> Float[Array, " n"]:
    """Reference area of each point of the cubed-sphere `grid` (a `SphereGrid`, e.g. a result's
    `grid`): the area density `|J_1 x J_2|` (per unit solid angle, in any orthonormal tangent
    frame) times the point's cell solid angle."""
    return jacobian_area_weights(reference.jacobian(grid.x), grid)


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
    res = relax(a, b, **_pair_kwargs(grid, relax_kwargs))
    return _weighted_energy(res.strain_after, sphere_area_weights(a, res.grid)), res


def _pair_kwargs(grid, relax_kwargs) -> dict:
    """`relax`'s arguments for a pair on the sphere: `SPHERE_TOL`, `SPHERE_MAX_ITERATIONS` unless
    given, `grid` the cubed sphere's `n` (`None` for the similarity default)."""
    grid = None if grid == DEFAULT_GRID else grid
    return {"tol": SPHERE_TOL, "max_iterations": SPHERE_MAX_ITERATIONS, **relax_kwargs, "grid": grid}


def run_sphere_chunk(pool, ref_idx, def_idx, n: int, relax_kwargs: dict):
    """The pairs `pool[ref_idx[k]] -> pool[def_idx[k]]` of closed surfaces, each what
    `similarity(a, b, grid=n, **relax_kwargs)` computes with `throw=False`: set up one by one
    (the alignment searches), the relaxations of one structure batched (`relax_batch`).

    **Returns:** `(distance, result, iterations, alignment)` NumPy arrays, one entry per pair
    (iterations summed over the levels; `alignment` an object array of `SphereAlignment` or
    `None`).
    """
    kwargs = {key: v for key, v in _pair_kwargs(n, relax_kwargs).items() if key != "throw"}
    setups = [setup_with_defaults(pool[i], pool[j], **kwargs)[0] for i, j in zip(ref_idx, def_idx, strict=True)]
    fields = [None] * len(setups)
    for members, args in _batches(setups):
        if args is None:  # leaves that cannot be batched: alone, as `similarity` runs it
            (m,) = members
            res = run_relax(setups[m], throw=False)
            fields[m] = (res.strain_after, res.result, sum(res.iterations))
            continue
        out = relax_batch(args, setups[members[0]].grids, setups[members[0]].config, _sequential())
        for slot, m in enumerate(members):
            fields[m] = jax.tree.map(lambda x, slot=slot: x[slot], out)
    dist = [float(_weighted_energy(f[0], sphere_area_weights(pool[i], s.grids[-1])))
            for f, i, s in zip(fields, ref_idx, setups, strict=True)]
    alignment = np.empty(len(setups), dtype=object)
    alignment[:] = [s.alignment for s in setups]
    code = np.array([int(f[1]) for f in fields], np.int64)
    return np.asarray(dist), code, np.array([int(f[2]) for f in fields], np.int64), alignment


def _batch_args(setup):
    """`(key, args)` of one set-up: `args = (reference, deformed, start, constraints)` (the start
    the identity where none was chosen), `key` their structure (types, static fields, shapes) with
    the grids' sizes and the config; `(None, None)` where a leaf is not an array (e.g. a Python
    number in a surface of the user's: a jitted pair holds it static, a batch would trace it)."""
    start = setup.grids[0].identity() if setup.start is None else setup.start
    args = (setup.reference, setup.deformed, start, setup.constraints)
    leaves, treedef = jax.tree.flatten(args)
    if not all(eqx.is_array(x) for x in leaves):
        return None, None
    key = (treedef, tuple((x.shape, x.dtype) for x in leaves), tuple(g.n for g in setup.grids), setup.config)
    return key, args


def _batches(setups):
    """`(members, stacked args)` per group of set-ups of one structure (`members` their
    positions, in order); `(members, None)` for each one that cannot be batched."""
    groups = {}
    for m, setup in enumerate(setups):
        key, args = _batch_args(setup)
        if key is None:
            yield [m], None
        else:
            groups.setdefault(key, []).append((m, args))
    for group in groups.values():
        members = [m for m, _ in group]
        yield members, jax.tree.map(lambda *x: jnp.stack(x), *[a for _, a in group])


def _sequential() -> bool:
    """`lax.map` (pairs one after another in the program) on CPU, `vmap` on accelerators."""
    return jax.default_backend() == "cpu"


@fast_jit
def relax_batch(args, grids, config, sequential: bool):
    """The relaxations of stacked pairs `args = (reference, deformed, start, constraints)` (a
    leading pair axis) on the levels `grids` with `config`: every level (`relax_levels`), then
    the strain on the finest grid, as `relax` measures it.

    **Returns:** `(strain_after, result, iterations)`, each with the pair axis: the
    `StrainField` at the relaxed map, the combined result code, the iterations over the levels.
    """

    def one(pair):
        reference, deformed, start, cons = pair
        phi, record = relax_levels(reference, deformed, grids, cons, config, start)
        geo = geometry(reference, grids[-1])
        return grid_strain_field(geo, local_step(geo, deformed, phi)), record.code(jnp), sum(record.iterations)

    return map_pairs(one, args, sequential)


def run_sphere_pairs(
    pool, ref_idx, def_idx, n: int, relax_kwargs: dict, *, chunk_size, progress, client
):
    """All pairs `pool[ref_idx[k]] -> pool[def_idx[k]]` of closed surfaces in chunks of
    `chunk_size` pairs (`run_sphere_chunk`: the relaxations of a chunk batched): here (default
    as the square's matrix, 16 pairs on CPU, 256 on an accelerator), or with `client=` one Dask
    task per chunk (default 1 pair: the alignment searches, most of a pair's time, spread over
    the workers).

    **Returns:** `(distance, result, iterations, alignment)` as `run_sphere_chunk`, length k.
    """
    from ._distributed import _check_chunk_size, default_chunk_size, run_chunked

    ref_idx, def_idx = np.asarray(ref_idx, np.int64), np.asarray(def_idx, np.int64)
    if not len(ref_idx):
        return np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64), np.empty(0, object)
    if chunk_size is not None:
        size = _check_chunk_size(chunk_size, [None])
    else:
        size = 1 if client is not None else default_chunk_size(jax.local_devices())
    pool = list(pool)
    return run_chunked(
        ref_idx,
        def_idx,
        size,
        lambda r, d: run_sphere_chunk(pool, r, d, n, relax_kwargs),
        progress=progress,
        client=client,
        pool=pool,
        task=(run_sphere_chunk, (n, relax_kwargs)),
        pad=False,
    )


def sphere_matrix(
    shapes, targets, grid, symmetric, align, run, relax_kwargs, *, samples, devices, throw, return_info
):
    """`similarity_matrix` of closed surfaces: every entry one `similarity(a, b, grid=n)` (see its
    docstring; `run` holds `chunk_size`, `progress`, `client`)."""
    check_align(align)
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
    k = len(ii)

    def objects(values):
        out = np.full((n, m), None, dtype=object)
        out[ii, jj] = values
        return out

    out = matrix_result(n, m, ii, jj, (dist, code, its), symmetric, targets is None, throw, return_info,
                        alignment=objects(al[:k]), grid=n_grid)
    if return_info and targets is not None and symmetric:
        out[1]["alignment_reverse"] = objects(al[k:])
    return out
