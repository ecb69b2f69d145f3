"""`relax`: refine a correspondence between two surfaces so that strain varies smoothly (paper §5)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from .._mesh._align import check_align
from .._relax._run import Setup, run_relax
from .._relax._setup import (
    RelaxOptions,
    as_points,
    check_features,
    check_grid,
    check_levels,
    level_sizes,
    square_levels,
)
from .._relax._types import RelaxResult
from .._surfaces._surface import AbstractSurface
from .._util.mode import in_trace
from ._holes import capped_as_the_other, relax_capped, relax_or_capped, retries_capped
from ._pair import prepare_pair, smooth_if_mesh
from ._sphere_api import sphere_setup
from ._uneven import warn_if_uneven


def relax(
    reference: AbstractSurface,
    deformed: AbstractSurface,
    grid: tuple[int, int] | int | None = None,
    levels: int | None = None,
    boundary: str = "slide",
    pins: Float[ArrayLike, "k d"] | None = None,
    features: tuple | None = None,
    solver: str = "linear",
    tol: float | tuple[float, float] = (1e-6, 1e-12),
    max_iterations: int = 500,
    progress: bool = False,
    throw: bool = True,
    *,
    memory: int = 5,
    tikhonov: float = 1e-3,
    smooth_meshes: bool = True,
    align: str | None = "auto",
    landmarks=None,
) -> RelaxResult:
    """Refine the correspondence from `reference` to `deformed` so that strain varies smoothly.

    Paper §5 (the algorithm notes in the docs, Sec. 3). The initial correspondence is the identity in
    parameter space, `reference(st) <-> deformed(st)` (two `MeshSurface`s are aligned first, see
    `align`); the relaxation moves the
    deformed parameters `phi` of a grid so that the strain at every grid point
    approaches the average of its neighbours' (principal strains averaged,
    principal direction by PCA), which spreads strain evenly — "minimise the change
    in strain", not the strain: a uniform deformation (including a uniform twist
    between free ends) is a fixed point and stays.

    One iteration: local step (8-neighbour least-squares `F`, edges projected onto
    the tangent frames), filter, global step (sparse linear least squares in the
    parameter displacements, 2 unknowns per grid point, solved matrix-free by
    block-Jacobi PCG on the normal equations with a small Tikhonov term
    `tikhonov * mean-diagonal * |Jg d|^2` that damps the near-null rotation of
    sliding rings), then a fold-over-checked update.

    **Acceleration:** the plain fixed point diffuses strain one neighbourhood per
    iteration (hundreds of iterations). The update is type-II Anderson
    acceleration with `memory` (default 5) on the fixed-point residual `d`,
    `phi_{k+1} = phi_k + d_k - (dPhi + dD) gamma`, safeguarded: the memory is
    emptied when `|d|` grows more than 2x, and whenever the accelerated grid folds
    or leaves D the plain step `phi + alpha d` (alpha halved until fold-free)
    is taken instead. Measured on the paper's 24x20 cylinder (stretched 1.2
    radially, 0.9 axially, seen through a skew, rings sliding, float32): 5e-3
    strain uniformity after 18 iterations, stop at the default tolerance after
    about 34 (max error 1e-4); the plain iteration was still 3e-2 from uniform
    after 400. `memory=0` gives the plain iteration. Harder cases (bent and
    twisted tube, outflow-tract-like tube) take 150–200 iterations to meet the
    energy tolerance, most of the variation drop happening in the first 20.

    **Arguments:**

    - `reference`, `deformed`: `AbstractSurface`s (`ParametricSurface`, `MeshSurface`) on
      the same parameter domain (both periodic in `s` or neither).
    - `grid`: `(ns, nt)` points, each >= 3. Periodic: `s_i = i/ns`; else `s_i = i/(ns-1)`;
      `t_j = j/(nt-1)`. `None` (default): `(32, 32)`, or for two `MeshSurface`s a grid from
      the reference mesh: about a third as many points as it has vertices (64 to 512), in the
      proportion of its 3D lengths along `s` and `t` (e.g. 29 x 17 on the LV tube).
    - `levels`: number of grid levels, coarse to fine, each halving the cells; the
      coarse solution's `phi - id` is prolongated bilinearly to the next level. `None`
      (default): 2 when an alignment was searched (two independently parameterised meshes,
      whose aligned start is a few mm off: measured on a re-meshed LV pair, the median error
      fell from 2.7 mm with one level to 1.9 mm with two), else 1.
    - `boundary`: `"slide"` (rows `t = 0, 1` keep `t`; non-periodic columns `s = 0, 1`
      keep `s`; on a periodic surface each boundary ring also keeps its *mean*
      rotation, i.e. the mean `s`-shift of its free points is 0), `"slide-free"`
      (the same without the mean-rotation constraint: the paper's literal sliding) or
      `"fixed"` (boundary grid points do not move). Why the default holds the ring
      rotation: a rigid rotation of a tube is strain-free and a uniform twist between
      free rings is a fixed point of the relaxation (uniform strain), so with
      free rings these directions are neutral and the iteration drifts along them
      (measured on the bent and twisted cylinder, paper Fig. 9: the mean energy grew
      from 0.086 to 6 in 100 accelerated iterations, 0.086 to 0.117 in 100 plain
      ones, by adding twist).
    - `pins`: reference parameter points (k, 2) (on the sphere unit 3-vectors (k, 3)), snapped
      to the nearest grid point, which keep `phi = st` (paper Fig. 10).
    - `features`: `(st_ref (k,2), st_def (k,2), weight)`: the grid point nearest to
      `st_ref` is attracted to `deformed(st_def)` by a weighted row
      `sqrt(weight) (g(phi_u + d_u) - deformed(st_def))` (3D, the units of the edge rows).
    - `solver`: `"linear"` (the paper's implicit linear solve) or `"gradient"` (the same
      frozen-target least squares minimised by optimistix Gauss–Newton with matrix-free
      LSMR; see Differentiability in the docs; on the sphere too).
    - `tol`: `rtol` or `(rtol, atol)`: stop a level when the change of the mean strain
      energy between iterations is `<= atol + rtol * energy` in 3 iterations in a row.
    - `max_iterations`: per level.
    - `progress`: show a tqdm bar (runs a Python loop of a jitted iteration).
    - `throw`: raise `RuntimeError` when a level does not converge; otherwise report it
      in `converged` / `result`.
    - `memory`: Anderson memory (0 = plain fixed point). `tikhonov`: relative weight of
      the step damping.
    - `smooth_meshes`: relax a `MeshSurface` through its smooth bicubic
      `MeshSurface.to_grid_surface()` (default). A raw mesh is piecewise flat, its
      Jacobian jumps across edges, and the iteration drifts on it (measured on two
      triangulations of one cylinder: median strain 0 -> 0.03-0.06 in 200
      iterations); the smooth surface passes through the mesh's samples. The
      result's points and strain fields are then those of the smooth surfaces;
      `phi` is a map of the shared parameter domain either way. `False` relaxes the
      piecewise-linear surfaces as given.
    - `align`: `"auto"` (default): two `MeshSurface`s with their own uv are aligned first
      (`jaxstrain.align`: the rotation, reflection and loop order of a tube's `s`, the boundary
      placement of a disk; frames with the same faces take the reference's uv), a `UserWarning`
      when that is ambiguous; `result.alignment` reports it and `phi` is a map onto the aligned
      mesh (`result.deformed`). `None` keeps the identity on D. Other surfaces are not aligned.
    - `landmarks`: for two `MeshSurface`s, `(reference vertex, deformed vertex)` pairs (k, 2) or
      a pair of 3D point arrays ((k, 3), (k, 3)) snapped to each mesh: they fix the alignment
      and attract each other during the relaxation (feature rows of weight 10, added to
      `features`). Bad ones raise a `ValueError` naming the landmark.

    **Closed surfaces:** when both surfaces are on the sphere domain (closed genus-0 meshes,
    `ParametricSurface(..., domain="sphere")`), the relaxation runs on a cubed sphere
    (`grid` an integer `n`, 6 n^2 points, or the default: `n` from the meshes' vertex counts),
    after aligning the deformed surface's parameterisation over the rotations of the sphere and a
    reflection; `pins` and `features` are then unit 3-vectors and the result's `domain` is
    `"sphere"` (`st`, `phi` (N, 3); `map` takes unit vectors). The same relaxation runs on every
    domain (see Domains in the docs): `jit`, `vmap`, `progress` and `solver` work on each.

    **Returns:** a `RelaxResult` (its `domain` `"square"`, `"strip"` or `"sphere"`).

    **Under `jax.jit` and `jax.vmap`** (e.g. over a batch of `GridSurface`s) every level
    runs inside the caller's program: the arguments above are checked at trace time
    (`pins` and `features` must be concrete), `iterations`, `converged` and `result`
    are arrays, the history holds each level's full `max_iterations` entries (NaN after
    the level stopped), there is no warning about an uneven grid, `throw=True` becomes
    an `equinox.error_if`, `progress=True` is refused and a `MeshSurface` must be passed
    as `mesh.to_grid_surface(shape)` (its default shape depends on its values). Reverse
    mode (`jax.grad`) cannot go through the iteration's while loop: differentiate the
    relaxed energy with `relaxed_energy` (implicit function theorem).

    **Tubes kept on the strip by `MeshSurface(holes="auto")`** (both meshes, `holes == "auto"`,
    no `pins` or `features`): when the strip relaxation is not accepted (result other than 0 or
    4), both are capped (`MeshSurface.capped`) and relaxed once more on the sphere (its default
    grid), as the command line's `--holes auto` does; the result is then a `CappedRelaxResult`
    (a `RelaxResult` on the sphere with the capped meshes `reference`, `deformed`, the strip's result
    `strip` and why, `holes`), which `transfer_correspondence` of the two tubes uses. Where
    `holes="auto"` capped one tube and kept the other (each mesh decided on its own, e.g. a frame
    meshed anew), the kept one is capped too and the pair relaxes on the sphere (a
    `CappedRelaxResult` without `strip`).
    """
    kwargs = dict(
        grid=grid, levels=levels, boundary=boundary, pins=pins, features=features, solver=solver, tol=tol,
        max_iterations=max_iterations, progress=progress, memory=memory, tikhonov=tikhonov,
        smooth_meshes=smooth_meshes, align=align, landmarks=landmarks,
    )
    if retries_capped(reference, deformed, pins, features):
        return relax_or_capped(_relax, reference, deformed, kwargs, throw)
    mixed = capped_as_the_other(reference, deformed, pins, features)
    if mixed is not None:
        return relax_capped(_relax, mixed, kwargs, throw)
    return _relax(reference, deformed, throw=throw, **kwargs)


def _relax(reference, deformed, throw, progress, **kwargs):
    """`relax` on the parameter domain of the two surfaces: set up, then run."""
    setup, tol = relax_setup(reference, deformed, progress=progress, **kwargs)
    return run_relax(setup, progress=progress, throw=throw, tol=tol)


def setup_with_defaults(reference, deformed, **relax_kwargs) -> tuple[Setup, tuple]:
    """What `relax(reference, deformed, **relax_kwargs)` runs (its defaults filled in; `throw`
    ignored), set up: `(Setup, tol)`. For runs that batch many pairs (`similarity_matrix`)."""
    import inspect

    bound = inspect.signature(relax).bind(reference, deformed, **relax_kwargs)
    bound.apply_defaults()
    args = dict(bound.arguments)
    args.pop("throw")
    return relax_setup(**args)


def relax_setup(
    reference, deformed, grid, levels, boundary, pins, features, solver, tol, max_iterations, progress, *,
    memory, tikhonov, smooth_meshes, align, landmarks,
) -> tuple[Setup, tuple]:
    """`relax`'s checks and set-up on the parameter domain of the two surfaces: `(Setup, tol)`
    (`tol` as the non-convergence message names it)."""
    for name, surf in (("reference", reference), ("deformed", deformed)):
        if not isinstance(surf, AbstractSurface):
            raise ValueError(
                f"{name} must be an AbstractSurface (ParametricSurface or MeshSurface), got {type(surf).__name__}"
            )
    _warn_inside_out(reference, deformed)
    sphere = "sphere" in (reference.domain, deformed.domain)
    options = RelaxOptions.checked(
        boundary=boundary, solver=solver, tol=tol, max_iterations=max_iterations, memory=memory,
        tikhonov=tikhonov, sphere=sphere,
    )
    if sphere:  # closed surfaces: the cubed-sphere set-up
        check_align(align)
        setup = sphere_setup(
            reference, deformed, grid, 1 if levels is None else levels, pins, features, options,
            smooth_meshes=smooth_meshes, align=None if align == "auto" else False, landmarks=landmarks,
        )
        return setup, (options.rtol, options.atol)
    if reference.periodic_s != deformed.periodic_s:
        raise ValueError(
            "reference and deformed must share the parameter domain: periodic_s is "
            f"{reference.periodic_s} for reference and {deformed.periodic_s} for deformed"
        )
    periodic = bool(reference.periodic_s)
    deformed, alignment, features, grid, levels = prepare_pair(
        reference, deformed, align, landmarks, features, grid, levels
    )
    surface = deformed
    originals = (reference, deformed)  # a far-away MeshSurface's origin is added to its points
    given_reference = reference  # a MeshSurface gives exact cell shares for the warning
    traced = in_trace()
    if traced and progress:  # (said before a mesh is smoothed)
        raise ValueError("progress=True needs concrete inputs (not under jax.jit/jax.vmap)")
    if smooth_meshes:
        reference, deformed = smooth_if_mesh(reference, traced), smooth_if_mesh(deformed, traced)
    ns, nt = check_grid(grid, periodic)
    sizes = level_sizes(ns, nt, periodic, check_levels(levels))
    pins_arr = None if pins is None else as_points(pins, "pins", periodic)
    feats = check_features(features, periodic)

    dtype = jnp.result_type(float)
    grids, constraints = square_levels(sizes, periodic, boundary, pins_arr, feats, dtype)
    config = options.config(hold_rotation=periodic and boundary == "slide")
    setup = Setup(
        reference, deformed, grids, constraints, config, originals=originals, alignment=alignment,
        surface=surface, check=lambda measured: warn_if_uneven(measured[2], periodic, given_reference),
    )
    return setup, tol


def _warn_inside_out(reference, deformed) -> None:
    """One warning where the deformed mesh is an inside-out copy of the reference's faces."""
    import warnings

    from .._mesh._align import INSIDE_OUT, inside_out, traced
    from .._mesh._surface import MeshSurface

    if not (isinstance(reference, MeshSurface) and isinstance(deformed, MeshSurface)):
        return
    if traced(reference.F, deformed.F) or len(reference.V) != len(deformed.V):
        return
    if inside_out(reference.F, deformed.F):
        warnings.warn(
            f"relax: {INSIDE_OUT}; pass MeshSurface(V_def, F_ref) (the reference's faces) to pair them",
            UserWarning, stacklevel=3,
        )
