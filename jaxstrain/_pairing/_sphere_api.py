"""`relax` on the sphere: two closed genus-0 surfaces, a cubed-sphere grid (issue 17, item 2).

`relax(reference, deformed)` comes here when both surfaces are on the sphere domain. Steps:

1. **align** (`align_sphere`, default on): the rotation or reflection `R` of the sphere for which
   `deformed(R p)` best matches `reference(p)`; the relaxation runs on `p -> deformed(R p)`, so its
   identity is the aligned start. Surfaces of one parameterisation (the same mesh with moved
   vertices, or the same parametric domain) need none: `align=False`.
2. **relax** on cubed spheres `n/2^(levels-1), ..., n` (`_sphere_grid.SphereGrid`), by the
   relaxation every domain shares (`_run.run_relax`): local step, filter, global step,
   Anderson acceleration, fold check on the dual cells, the coarse map prolongated through the
   grid's triangulation.
3. **result**: a `RelaxResult` on the sphere: `st` the grid points (N, 3), `phi` their
   corresponding points in the deformed surface's own parameters (`R` applied), `map(p)` for any
   unit vectors.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .._relax._run import Setup
from .._relax._setup import RelaxOptions, check_features, check_levels, sphere_points
from .._relax._sphere_grid import level_sizes_sphere, sphere_grid, to_sphere
from .._surfaces._cubed_sphere import cubed_sphere, default_sphere_n
from .._surfaces._rotated import RotatedSphereSurface
from .._surfaces._sphere import rotated_points
from .._surfaces._surface import AbstractSurface
from .._util.arrays import device_array
from .._util.compile import glue_compile_options
from .._util.programs import stored_jit
from ._pair import smooth_if_mesh
from ._sphere_start import (
    _carried_map,
    _constraints,
    _less_strained_start,
    _meshes,
    _on_reference_map,
    _same_template,
    _shared,
    choose_by_relaxation,
    closest_memo,
    closest_starts,
)

SQUARE_DEFAULT_GRID = (32, 32)  # relax's default grid: on the sphere it means "pick n"


def check_sphere_grid(grid, *surfaces) -> int:
    """The cubed sphere's `n` from `grid` (`None`, `'auto'` or relax's square default: from the
    `surfaces`' meshes, `default_sphere_n`)."""
    if grid is None or grid == "auto" or (isinstance(grid, tuple) and grid == SQUARE_DEFAULT_GRID):
        return default_sphere_n(*surfaces)
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or grid < 4:
        raise ValueError(
            f"on the sphere, grid is the cubed sphere's cells per face side n (an integer >= 4; "
            f"6 n^2 points) or 'auto', got {grid!r}"
        )
    return int(grid)


def _landmark_rows(lm, R, weight):
    """Landmark pairs `lm = (a, b)` (unit vectors, `b` in the deformed surface's own parameters)
    as feature rows in the aligned frame, flagged to be carried with the grid snap."""
    if lm is None:
        return None
    a, b = lm
    return a, b @ np.asarray(R), np.full(len(a), float(weight)), np.ones(len(a), bool)


def _joined(feats, rows):
    """User features and landmark rows as one `(a, b, w, carried)` set (either may be `None`)."""
    parts = [f if len(f) > 3 else (*f, np.zeros(len(f[0]), bool)) for f in (feats, rows) if f is not None]
    if not parts:
        return None
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(4))


def sphere_features(features, R):
    """`features` on the sphere, `p_def` in the aligned frame (`R^T p_def`)."""
    f = check_features(features, False, sphere=True)
    return None if f is None else (f[0], f[1] @ np.asarray(R), f[2])


def sphere_setup(
    reference: AbstractSurface,
    deformed: AbstractSurface,
    grid,
    levels: int,
    pins,
    features,
    options: RelaxOptions,
    *,
    smooth_meshes: bool,
    align: bool | None,
    landmarks,
    keep_rotation: bool | None = None,
    start_from: str = "closest",
) -> Setup:
    """The relaxation of two surfaces on the sphere, set up to run (see `relax` and the module
    docstring): aligned, smoothed, its start, levels and constraints chosen. `relax` runs it
    (`run_relax`); `similarity_matrix` batches the runs of many pairs.

    Sphere-specific arguments: `grid` an integer `n` (6 n^2 points) or `'auto'` (relax's square
    default `(32, 32)` also means auto: `n` from the meshes' vertex counts, 16 for parametric
    surfaces); `pins` (k, 3) and `features` `(p_ref (k, 3), p_def (k, 3), weight)` are unit
    vectors (`p_def` in the deformed surface's own parameters); `align` (default: on unless the
    two surfaces share their parameterisation, e.g. `with_vertices` of one mesh, or either is not
    a mesh; landmarks do not force a search), `landmarks` (two `MeshSurface`s: vertex pairs in
    the input's numbering or 3D points snapped to each mesh) fix the alignment and attract each
    other during the relaxation (feature rows of weight `LANDMARK_WEIGHT`, added to `features`;
    each target moved with its reference point's snap to the grid); `keep_rotation` holds the
    mean rotation of the parameters in every global step. Default (`None`): held for meshes
    that share their parameterisation (frames of one template): the start is then trusted, and
    a rotation of the map is a near-neutral direction it drifts along (measured on the shipped
    LV cycle, 21 frames 000 -> k of one template, capped: worst median distance from the
    template 2.37 mm free, 1.63 mm held; 6 frames above 1.5 mm free, 1 held); free otherwise
    (after a search, whose rotation is an estimate, and for other surfaces, whose start the
    relaxation may correct: measured on a star seen through a twist and a 0.05 rad tilt,
    holding kept the tilt, max error 0.075, energy 7e-4; free recovered the map to 8e-6).
    `options` are `relax`'s, checked (`boundary` is `"slide"`: a closed surface has none);
    `smooth_meshes` relaxes meshes through `MeshSurface.to_grid_surface()` (one bicubic patch
    per cube face), as on the square.
    """
    from .._mesh._landmarks import LANDMARK_WEIGHT
    from .._mesh._sphere_align import align_sphere, parse_sphere_landmarks, warn_if_mirror

    if reference.domain != "sphere" or deformed.domain != "sphere":
        raise ValueError(
            "reference and deformed must share the parameter domain: it is "
            f"{reference.domain!r} for reference and {deformed.domain!r} for deformed"
        )
    dtype = jnp.result_type(float)
    own = None  # frames of one connectivity, each with its own spherical map: vertex i <-> i
    if _same_template(reference, deformed):
        own = (deformed, _on_reference_map(reference, deformed))  # (its own map, the shared one)
        deformed = own[1]
    n = check_sphere_grid(grid, reference, deformed)
    sizes = level_sizes_sphere(n, check_levels(levels))
    lm = parse_sphere_landmarks(reference, deformed, landmarks)  # validated even where not aligned
    if align is None:  # frames of one parameterisation need no search, landmarks or not
        align = not _shared(reference, deformed)
    # hold the rotation for frames of one template (meshes sharing a parameterisation): their
    # start is the template's correspondence; not for other surfaces given on one domain (a
    # star seen through a twist and a tilt: held, the tilt stayed, max error 0.075)
    template = own is not None or meshes_of_one_template(reference, deformed)
    hold = template if keep_rotation is None else bool(keep_rotation)
    alignment, R = None, np.eye(3)
    if align:
        _, alignment = align_sphere(reference, deformed, landmarks, warn=False)
        R = alignment.rotation
        warn_if_mirror(alignment, 3)  # said here, where the search's other warnings are
    originals = (reference, deformed)  # a far-away MeshSurface's origin is added to its points
    if smooth_meshes:
        reference, deformed = smooth_if_mesh(reference), smooth_if_mesh(deformed)
    closest = align and pins is None and landmarks is None and _meshes(*originals) and start_from == "closest"
    memo = closest_memo(originals) if closest else None  # the rigid fits of the pair share it
    if alignment is not None and landmarks is None:  # each alternative from the start it would take
        starts = closest_starts(originals, reference, deformed, memo) if closest else None
        alignment = choose_by_relaxation(reference, deformed, alignment, starts)
        R = alignment.rotation
    start = None  # after a search: the closest points, where they strain less than the rotation
    if closest:
        start, R = _less_strained_start(originals, reference, deformed, sphere_grid(sizes[0], dtype), R, memo)
        if start is not None:
            alignment = dataclasses.replace(alignment, rotation=R, reflected=bool(np.linalg.det(R) < 0))
    work = deformed if not align else RotatedSphereSurface(deformed, R)
    pins_arr = None if pins is None else sphere_points(pins, "pins")
    user = sphere_features(features, R)
    if user is not None and own is not None:  # p_def given in the deformed mesh's own map
        user = (user[0], np.asarray(_carried_map(own[0], own[1], user[1]), np.float64), user[2])
    feats = _joined(user, _landmark_rows(lm, R, LANDMARK_WEIGHT))
    grids, constraints = sphere_levels(sizes, pins_arr, feats, dtype)
    config = options.config(hold_rotation=hold)
    Rj = device_array(R, dtype)

    def finish(y):  # phi in the deformed surface's own parameters, as for any other pair
        phi = _rotated_map(Rj, y, grids[-1])
        return phi if own is None else _carried_map(own[1], own[0], phi)

    return Setup(
        reference, work, grids, constraints, config, start=start, finish=finish, originals=originals,
        rotation=Rj, alignment=alignment,
    )


@stored_jit(compiler_options=glue_compile_options)
def _rotated_map(R, y, g):
    """`phi` on the deformed surface's own sphere: the aligned map rotated back by `R`."""
    return rotated_points(R, to_sphere(y, g))


def sphere_levels(sizes, pins, features, dtype):
    """`(grids, constraints)` of the cubed-sphere levels `sizes` (coarse to fine; `pins` and
    `features` parsed): what `relax` and `relaxed_energy` relax on."""
    grids = tuple(sphere_grid(n, dtype) for n in sizes)
    return grids, tuple(_constraints(g.size, cubed_sphere(g.n).points, pins, features, dtype) for g in grids)


def meshes_of_one_template(reference, deformed) -> bool:
    """Two meshes sharing their parameterisation (`with_vertices` of one mesh): the rotation held."""
    return _meshes(reference, deformed) and _shared(reference, deformed)

