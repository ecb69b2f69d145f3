"""Strain-based shape similarity: the strain left after relaxation, one pair or many (paper §6)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from jaxtyping import Array, Float

from .._mesh._align import align_pair, check_align
from .._mesh._landmarks import reverse_landmarks
from .._mesh._surface import MeshSurface
from .._pairing._api import relax
from .._relax._setup import (
    check_grid,
)
from .._surfaces._gridsurface import GridSurface
from .._surfaces._surface import AbstractSurface
from ._matrix import matrix_result, pair_indices
from ._plan import (
    DEFAULT_GRID,
    DEFAULT_MAX_ITERATIONS,
    DEFAULT_TOL,
    _weighted_energy,
    area_weights,
    make_plan,
)
from ._sphere import sphere_matrix, sphere_one_way


def similarity(
    a: AbstractSurface,
    b: AbstractSurface,
    grid: tuple[int, int] | int = DEFAULT_GRID,
    symmetric: bool = False,
    *,
    align: str | None = "auto",
    landmarks=None,
    **relax_kwargs,
) -> Float[Array, ""]:
    """Strain-based distance between two shapes: the area-weighted mean strain energy after relaxation.

    `relax(a, b, grid=grid, ...)` refines the correspondence from `a` (the
    reference) to `b` (the deformed shape) so that strain varies smoothly; the
    distance is the mean over `a`'s area of the strain energy
    `W = E1^2 + E2^2 = ||E||_F^2` left on the grid,
    `sum_u A_u W_u / sum_u A_u` (`A_u` the reference area of grid point `u`).
    With `symmetric=True` it is the mean of the directions `a -> b` and `b -> a`.

    **Units:** dimensionless (Green–Lagrange strain squared). A uniform scale by
    `k` gives `2 ((k^2 - 1) / 2)^2`; 0.01 is roughly 7% uniform stretch.

    **What it measures, and its limits:**

    - about 0 for a reparameterised copy of the same shape (the relaxation
      removes strain that only the parameterisation caused), increasing with
      the deformation; not a metric (no triangle inequality; not symmetric
      unless `symmetric=True`); invariant to rigid motions, not to scale.
    - the relaxation minimises the *change* in strain, not the strain: a
      uniform strain is a fixed point and counts in full, and so does a twist
      between free ends (it relaxes to a uniform twist, not to zero).
    - correspondence goes through the parameter domain: both shapes must
      share its topology (both tubes `periodic_s=True`, or both disks, or both
      closed: on the sphere `relax` aligns them first over its rotations and a
      reflection, and `grid` is the cubed sphere's `n`, default from the meshes)
      and roughly its layout (which boundary is `t = 0`, where `s = 0` starts);
      two `MeshSurface`s are aligned first (`align="auto"`), other shapes
      parameterised the other way round look far away.
    - the value depends on the grid (strain from 8 grid neighbours) and on
      how far the relaxation converged (`tol`, `max_iterations`).

    **Arguments:**

    - `a`, `b`: surfaces on the same parameter domain (`ParametricSurface`,
      `MeshSurface`, `GridSurface`, ...).
    - `grid`: relaxation grid `(ns, nt)` (default 16 x 11); on the sphere an integer `n` (6 n^2
      points; the default picks `n` from the meshes).
    - `symmetric`: average both directions.
    - `align`, `landmarks`: as for `relax` (`"auto"`: two `MeshSurface`s are aligned first;
      landmarks fix the alignment and attract; with `symmetric` they are reversed for `b -> a`).
    - `relax_kwargs`: passed to `relax` (`levels`, `boundary`, `pins`, `tol`
      (default here `(1e-5, 1e-12)`), `max_iterations` (default here 500), `memory`,
      `tikhonov`, `throw`, `progress`, ...).

    **Returns:** a scalar array (dimensionless, >= 0).

    Works under `jax.jit` and `jax.vmap` as `relax` does (what is checked when
    traced: see `relax`). For gradients use `relaxed_energy`: reverse mode cannot
    go through the relaxation's while loop.
    """
    kwargs = {"align": align, **relax_kwargs}
    d = _one_way(a, b, grid, dict(kwargs, landmarks=landmarks))
    if symmetric:
        d = 0.5 * (d + _one_way(b, a, grid, dict(kwargs, landmarks=reverse_landmarks(landmarks))))
    return d


def _one_way(a, b, grid, relax_kwargs):
    if a.domain == "sphere" or b.domain == "sphere":  # closed surfaces: cubed-sphere grid
        return sphere_one_way(a, b, grid, relax_kwargs)[0]
    kwargs = {"tol": DEFAULT_TOL, "max_iterations": DEFAULT_MAX_ITERATIONS, **relax_kwargs}
    a, b, kwargs = _sampled_as_the_matrix(a, b, grid, kwargs)
    res = relax(a, b, grid=grid, **kwargs)
    return _weighted_energy(res.strain_after, area_weights(a, res.st))


def _sampled_as_the_matrix(a, b, grid, kwargs):
    """Two meshes (strip or square) aligned as `relax` would align them, then sampled on the grid
    `similarity_matrix` samples them on (`as_grid_surfaces`: twice as fine as `grid`), so that a
    pair's distance is the matrix entry (measured on three LV tube frames: up to 7.3% apart when the
    pair relaxed each mesh's own smooth surface, `MeshSurface.to_grid_surface()`). With landmarks,
    or under a trace, the meshes go to `relax` as they are."""
    from .._util.mode import in_trace

    meshes = isinstance(a, MeshSurface) and isinstance(b, MeshSurface)
    if not meshes or kwargs.get("landmarks") is not None or in_trace():
        return a, b, kwargs
    b, _ = align_pair(a, b, kwargs.get("align", "auto"))
    samples = _default_samples(grid, bool(a.periodic_s))
    ga, gb = GridSurface.from_surface(a, samples), GridSurface.from_surface(b, samples)
    kwargs = {k: v for k, v in kwargs.items() if k not in ("align", "landmarks")}
    return ga, gb, {**kwargs, "align": None}


# ---------------------------------------------------------------------------------------------
# many pairs: one jittable, vmappable function of a (reference, deformed) pair of GridSurfaces


# ---------------------------------------------------------------------------------------------
# similarity_matrix


def as_grid_surfaces(shapes, grid=DEFAULT_GRID, samples=None, name: str = "shapes") -> GridSurface:
    """Stack shapes into one batched `GridSurface` (points (n, ms, mt, 3)) on a common grid.

    A batched `GridSurface` is returned as it is; `GridSurface`s that share a
    grid shape are stacked as they are (unless `samples` asks for another);
    other surfaces are sampled with `GridSurface.from_surface(surface, samples)`,
    `samples` defaulting to twice as fine as `grid` (its points included).
    """
    if isinstance(shapes, GridSurface):
        if shapes.points.ndim != 4:
            raise ValueError(
                f"{name}: a GridSurface passed alone must be a batch, points (n, ms, mt, 3); "
                f"got {shapes.points.shape} (pass a list for one shape)"
            )
        return shapes
    _check_surfaces(shapes, name)
    if any(s.domain == "sphere" for s in shapes):
        raise ValueError(
            f"{name}: closed surfaces (the sphere domain) have no (ms, mt) grid of samples; "
            "similarity_matrix sets them up pair by pair"
        )
    kinds = {bool(s.periodic_s) for s in shapes}
    if len(kinds) > 1:
        tubes = [k for k, s in enumerate(shapes) if s.periodic_s]
        raise ValueError(
            f"{name} must all share the parameter domain: periodic_s is True only for {name}{tubes}"
        )
    periodic = kinds.pop()
    shapes_ = {s.shape for s in shapes if isinstance(s, GridSurface)}
    ready = all(isinstance(s, GridSurface) for s in shapes) and len(shapes_) == 1
    if ready and (samples is None or tuple(samples) == shapes_.pop()):
        return GridSurface.stack(shapes)
    samples = _default_samples(grid, periodic) if samples is None else samples
    return GridSurface.stack([GridSurface.from_surface(s, samples) for s in shapes])


def _check_surfaces(shapes, name: str) -> None:
    if isinstance(shapes, AbstractSurface) or not isinstance(shapes, Sequence) or not len(shapes):
        raise ValueError(
            f"{name} must be a non-empty sequence of surfaces or a stacked GridSurface, got {type(shapes).__name__}"
        )
    for k, s in enumerate(shapes):
        if not isinstance(s, AbstractSurface):
            raise ValueError(
                f"{name}[{k}] must be a surface (AbstractSurface), got {type(s).__name__}"
            )


def _closed(shapes, targets) -> bool:
    """Whether `shapes` (and `targets`) are closed surfaces (the sphere domain): all of them, or
    none (a `ValueError` naming the closed ones otherwise)."""
    groups = [("shapes", shapes)] + ([] if targets is None else [("targets", targets)])
    def sphere(s):
        return isinstance(s, AbstractSurface) and s.domain == "sphere"

    if not any(isinstance(g, Sequence) and any(map(sphere, g)) for _, g in groups):
        return False
    for name, g in groups:
        if isinstance(g, GridSurface):
            raise ValueError(
                f"{name}: a stacked GridSurface cannot be compared with closed surfaces"
            )
        _check_surfaces(g, name)
    closed = [f"{name}[{k}]" for name, g in groups for k, s in enumerate(g) if s.domain == "sphere"]
    other = [f"{name}[{k}]" for name, g in groups for k, s in enumerate(g) if s.domain != "sphere"]
    if other:
        raise ValueError(
            f"similarity_matrix: closed (the sphere domain): {', '.join(closed)}; not closed: "
            f"{', '.join(other)}; all shapes and targets must share the parameter domain"
        )
    return True


def _default_samples(grid, periodic_s: bool):
    ns, nt = check_grid(grid)
    return (2 * ns if periodic_s else 2 * ns - 1, 2 * nt - 1)


def similarity_matrix(
    shapes: Sequence[AbstractSurface] | GridSurface,
    targets: Sequence[AbstractSurface] | GridSurface | None = None,
    grid: tuple[int, int] | int = DEFAULT_GRID,
    symmetric: bool = False,
    *,
    samples: tuple[int, int] | None = None,
    chunk_size: int | None = None,
    progress: bool = False,
    client=None,
    devices=None,
    throw: bool = True,
    return_info: bool = False,
    align: str | None = "auto",
    **relax_kwargs,
):
    """Distances `similarity(shapes[i], shapes[j])` for all pairs (or against `targets`), batched.

    All shapes are put on one grid of samples as `GridSurface`s, so every pair
    has the same structure: the relaxation of a chunk of pairs is one jitted,
    `jax.vmap`ped computation. Chunks run one after another on this machine
    (sharded over its JAX devices when there are several) or, with `client=`,
    spread over a Dask cluster (one task per chunk; results identical to the
    local path, bit for bit, on workers with the same hardware and JAX).

    **Arguments:**

    - `shapes`: n surfaces on one parameter domain, or a stacked `GridSurface`
      (points (n, ms, mt, 3)).
    - `targets`: m surfaces (or a stacked `GridSurface`). Then `D[i, j]` compares
      `shapes[i]` (reference) with `targets[j]`; otherwise all ordered pairs
      `i != j` of `shapes` (the diagonal is 0, not computed).
    - `grid`: relaxation grid (default 16 x 11); closed surfaces: the cubed sphere's `n` (below).
    - `symmetric`: average both directions (the matrix of all pairs is then symmetric).
    - `samples`: grid `(ms, mt)` the shapes are sampled on when they are not already
      `GridSurface`s of one shape (default: twice as fine as `grid`, containing its points).
    - `chunk_size`: pairs per jitted batch (default 16 on CPU, 256 on accelerators);
      the last chunk is padded, so every chunk compiles to the same program.
    - `progress`: tqdm progress bar over pairs.
    - `client`: a `dask.distributed.Client`: chunks become tasks on its workers
      (`jaxstrain` must be importable there).
    - `devices`: JAX devices to shard each chunk over (default: all local devices
      of the default backend).
    - `throw`: raise `RuntimeError` when a relaxation did not converge (after all
      pairs are computed); otherwise return the values anyway.
    - `return_info`: also return a dict with per-entry `result` codes and `iterations`
      (-1 on the diagonal), and `alignment` (each shape's and target's `Alignment` to the
      first shape, `None` where nothing was aligned); `result_directed` (and with targets and
      `symmetric` `result_reverse`): each relaxation's own code (`relaxation_results`).
    - `align`: `"auto"` (default): when the first shape is a `MeshSurface`, every other
      `MeshSurface` (shapes and targets) is aligned to it once (`jaxstrain.align`), so that all
      pairs start from aligned parameterisations; `None`: as given.
    - `relax_kwargs`: `levels`, `boundary`, `pins`, `tol` (default `(1e-5, 1e-12)`),
      `max_iterations` (default 500), `memory`, `tikhonov`, as for `relax`.

    **Closed surfaces** (all shapes and targets on the sphere domain: closed genus-0
    `MeshSurface`s, `ParametricSurface(..., domain="sphere")`): every entry is the pair distance
    `similarity(shapes[i], shapes[j], grid=n, align=align, **relax_kwargs)` (up to rounding:
    measured within 3e-7 relative at XLA's default level, 2e-4 at level 0, where a pair that
    stops by stagnation in one rounding and converges in the other can differ by 1e-3). The
    shapes are not resampled onto one grid: each pair is set up as its own `relax` on the cubed
    sphere, one after another (its alignment, its start), then the relaxations of a chunk's pairs
    whose set-ups share one structure (surface types and array shapes, e.g. meshes of one vertex
    count, which smooth to one sample grid) run as one program, `lax.map` on CPU and `jax.vmap`
    on accelerators as above (each such group size compiles once). Each pair is aligned on its
    own, over the sphere's rotations and a reflection (`align="auto"`; `None`: the
    parameterisations as given), unless the two share a parameterisation (the same mesh with
    moved vertices). `grid` is the cubed sphere's `n`
    (6 n^2 points); the default takes `n` from the smallest vertex count of all the meshes
    (`relax`'s rule, 8 to 32; 16 without meshes), one `n` for the whole matrix, so an entry
    equals the pair's `similarity` at that `n`. Cost per pair: its alignment and relaxation;
    measured on 2 CPU cores with 162-vertex icosphere meshes at `n = 4`: about 2.3 s for a pair
    that needs aligning (mostly the alignment's search), 0.06 s for a pair of one
    parameterisation once compiled (the first pair compiled for about 9 s; a new surface
    structure, e.g. each distinct `ParametricSurface`, compiles again); batched on 2 CPU cores,
    12 pairs of one parameterisation warm, 1.0 s (n = 4) and 8.0 s (n = 8) against 0.5 s and
    8.8 s pair by pair. Chunks of `chunk_size` pairs (default 16 on CPU, 256 on an accelerator)
    run here, or with `client=` one Dask task per chunk (default 1 pair: the searches spread
    over the workers), with the same values as the local path. `samples` and `devices` do not apply; `info["alignment"]` is an
    (n, m) object array: `[i, j]` the `SphereAlignment` of the direction `i -> j` (`None` where
    nothing was aligned; with `targets` and `symmetric`, `info["alignment_reverse"]` has the
    directions `targets[j] -> shapes[i]`), and `info["grid"]` is `n`. A mix of closed and other
    shapes is refused (`ValueError` naming the closed ones).

    **Returns:** `D` (n, n) or (n, m) NumPy array, dimensionless (see `similarity`);
    `(D, info)` with `return_info=True`.
    """
    from ._distributed import run_pairs

    for key in ("features", "solver", "progress", "landmarks"):
        if key in relax_kwargs:
            raise ValueError(f"similarity_matrix does not take {key}=")
    run = dict(chunk_size=chunk_size, progress=progress, client=client)
    if _closed(shapes, targets):
        checks = dict(samples=samples, devices=devices, throw=throw, return_info=return_info)
        return sphere_matrix(shapes, targets, grid, symmetric, align, run, relax_kwargs, **checks)
    shapes, targets, alignments = align_to_first(shapes, targets, align)
    A = as_grid_surfaces(shapes, grid, samples, "shapes")
    B = A if targets is None else as_grid_surfaces(targets, grid, samples, "targets")
    if A.periodic_s != B.periodic_s:
        raise ValueError("shapes and targets must share the parameter domain (periodic_s differs)")
    if A.points.shape[1:] != B.points.shape[1:]:
        raise ValueError(
            f"shapes and targets must be on one sample grid, got {A.points.shape[1:3]} and {B.points.shape[1:3]}"
        )
    n, m = A.points.shape[0], B.points.shape[0]
    plan, cons = make_plan(grid, A.periodic_s, **relax_kwargs)
    pool = np.asarray(A.points)
    if targets is not None:
        pool = np.concatenate([pool, np.asarray(B.points)])
    ii, jj, ref_idx, def_idx = pair_indices(n, None if targets is None else m, symmetric)
    values = run_pairs(pool, ref_idx, def_idx, cons, plan, devices=devices, **run)
    return matrix_result(n, m, ii, jj, values, symmetric, targets is None, throw, return_info, alignment=alignments)


def align_to_first(shapes, targets, align):
    """`shapes` and `targets` with every `MeshSurface` aligned to `shapes[0]` (`align="auto"` and
    `shapes[0]` a `MeshSurface`), and the alignments (one per shape, then per target; `None`
    where nothing was aligned)."""
    check_align(align)

    def listed(g):
        return isinstance(g, Sequence) and not isinstance(g, AbstractSurface)

    first = shapes[0] if listed(shapes) and len(shapes) else None
    if align is None or not isinstance(first, MeshSurface):
        return shapes, targets, None
    out, alignments = [], []
    for group in (shapes, targets):
        if not listed(group):
            out.append(group)
            continue
        aligned = []
        for k, s in enumerate(group):
            al = None
            if not (group is shapes and k == 0) and isinstance(s, MeshSurface) and s.periodic_s == first.periodic_s:
                s, al = align_pair(first, s, align)
            aligned.append(s)
            alignments.append(al)
        out.append(aligned)
    return out[0], out[1], alignments
