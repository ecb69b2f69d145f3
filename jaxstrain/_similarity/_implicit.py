"""`relaxed_energy`: the similarity (strain left after relaxation), differentiable through the relaxation.

**What is differentiated.** The relaxation does not minimise an energy: it
iterates to a fixed point `phi*` of "local step + filter + global step", where
the global step's displacement vanishes. With the targets of `phi*` frozen that
is the stationarity condition of the global step's least squares,

    G(phi*, theta) = P(mask * A(phi*)^T r(phi*; T(phi*), B~(phi*))) + (held rows) = 0,

`r` the edge and feature rows, `A` their Jacobian in `phi`, `P`/`mask` the
constraints (held unknowns; with `boundary="slide"` also the mean rotation of
each boundary ring, added back as the rows `(I - P)(phi - st) = 0`) and `theta`
whatever the surfaces depend on (vertices, shape parameters). Because the
relaxation minimises strain *variation* and not the energy, the envelope
argument (`dE/dtheta = dE/dtheta|_phi`) does **not** apply: the map moves with
`theta` and that motion changes the energy at first order. So the derivative
here is the **implicit function theorem** on `G = 0`:
`dphi*/dtheta = -(dG/dphi)^{-1} dG/dtheta`, applied in reverse mode by
`optimistix.ImplicitAdjoint` with a matrix-free `lineax.GMRES` solve of the
transposed system (`dG/dphi` is applied by `jax.vjp`, never formed; it contains
the derivative of the targets `T(phi)`, the local step and filter, not only of
the last solve).

**Measured** (float64, reference `cylinder(1, 2)`, deformed
`bent_cylinder(1, 2, b)` at `b = 3`, 10x7 grid, rings sliding; relaxation
converged in 19 iterations to `max|G| = 2e-7`): `dE/db` implicit -0.02946798,
central differences of the relaxed energy -0.02946798 (h = 1e-3; relative
difference 1.5e-7); the envelope approximation (`phi*` held) -0.02819 (4.3 %
off); differentiating the last linear solve only (one global step from `phi*`,
targets and Gauss-Newton matrix frozen) -0.02861 (2.9 % off); ten unrolled
steps -0.02939 (0.26 % off, 3x the implicit version's compile-and-run time).
Unrolling converges to the implicit derivative (2.9 % off after one step, 0.26 %
after ten) at a cost that grows with the steps, while the implicit derivative
is exact at the fixed point for one linear solve: that is why it is used. It is exact at an exact fixed point; with the
relaxation stopped at tolerance the error is set by the residual `|G(phi*)|`.

**Not differentiable everywhere.** The filter averages principal strains and
principal directions separately, and these are not smooth where `E1 == E2`
(isotropic strain, the identity included), so neither is the fixed-point map
there; the computed derivative is finite but conventional. Measured (10x7,
float64, `cylinder(r, L)` against `skewed(cylinder(1, 2))`): at the identity the
gradient is 1e-7 (1e-17 without the skew; the energy is quadratic there); at
anisotropic uniform stretch `(r, L) = (1.2, 1.8)` it equals the analytic
`((r^2-1) r, ...)` (0.52800001 vs 0.528);
at isotropic stretch `(1.2, 2.4)` it is 0.9 % off (0.5327 vs 0.528 for `d/dr`;
exact, 1e-15, when the reference is not skewed and the map stays the identity).

The forward pass runs the ordinary (linear-solver) relaxation, level by level as
`relax`; its result is under `stop_gradient` and JAX drops the unused derivative of its
`while_loop` (measured: the same compile time as relaxing surfaces whose outputs
are under `stop_gradient`). optimistix closure-converts the residual `G`, so
shape parameters closed over by a `ParametricSurface` function (not pytree
leaves) are differentiated too.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from jax import lax
from jaxtyping import Array, ArrayLike, Float

from .._relax._core import SUCCESS, RelaxConfig, feature_points, geometry, local_step
from .._relax._levels import relax_levels
from .._relax._results import RESULT_MESSAGES
from .._relax._setup import (
    RelaxOptions,
    as_points,
    check_features,
    check_grid,
    level_sizes,
    square_levels,
)
from .._relax._steps import constraint_projector, rows_from_points
from .._surfaces._surface import AbstractSurface
from ._plan import energy_from_F


class _AtSolution(optx.AbstractRootFinder):
    """A root finder that returns its starting point: the root is found beforehand (by the
    relaxation); optimistix supplies the implicit-function-theorem adjoint."""

    rtol: float = 0.0
    atol: float = 0.0
    norm: object = optx.max_norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        return None

    def step(self, fn, y, args, options, state, tags):
        return y, state, None

    def terminate(self, fn, y, args, options, state, tags):
        return jnp.array(True), optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


def fixed_point_residual(phi, reference, deformed, cons, grid, config: RelaxConfig):
    """`G(phi)` (the grid's unknowns): zero exactly at a fixed point of the relaxation (see the
    module docstring)."""
    geo = geometry(reference, grid)
    feat_points = feature_points(grid, deformed, cons.feat_st)
    loc = local_step(geo, deformed, phi)

    def rows(p):
        return rows_from_points(grid.points(deformed, p), geo, loc.Bdef, loc.T, cons, feat_points)

    r, vjp = jax.vjp(rows, phi)
    (grad,) = vjp(r)
    project = constraint_projector(grid, phi, cons, config) or (lambda d: cons.mask * d)
    moved = phi - grid.identity(phi.dtype)
    return project(grad) + (moved - project(moved))


def _grid_energy(reference, deformed, phi, grid):
    """Area-weighted mean strain energy on the grid (the similarity's value) at `phi`: each
    point's weight its reference area, `|J_1 x J_2|` times the grid's quadrature weight."""
    geo = geometry(reference, grid)
    energy = energy_from_F(local_step(geo, deformed, phi).F)
    J = reference.jacobian(geo.st)
    w = jnp.linalg.norm(jnp.cross(J[..., 0], J[..., 1]), axis=-1) * grid.quadrature(J.dtype)
    return jnp.sum(w * energy) / jnp.sum(w)


def _relaxed_phi(reference, deformed, grids, cons_levels, config, gmres):
    """The relaxed map on the finest level (forward: every level, coarse to fine, as `relax`;
    derivative: the implicit function theorem at the finest level's fixed point, which is what
    the value depends on; the coarse levels only choose the starting point) and its result code."""
    phi, record = relax_levels(reference, deformed, grids, cons_levels, config)
    code = record.code(jnp)
    cons, grid = cons_levels[-1], grids[-1]
    phi_star = lax.stop_gradient(phi)

    def G(phi, surfaces):
        return fixed_point_residual(phi, surfaces[0], surfaces[1], cons, grid, config)

    sol = optx.root_find(
        G,
        _AtSolution(),
        phi_star,
        args=(reference, deformed),
        adjoint=optx.ImplicitAdjoint(linear_solver=gmres),
        throw=False,
    )
    return sol.value, code


@eqx.filter_jit
def _relaxed_energy(reference, deformed, grids, cons_levels, config, gmres, throw: bool):
    phi, code = _relaxed_phi(reference, deformed, grids, cons_levels, config, gmres)
    value = _grid_energy(reference, deformed, phi, grids[-1])
    if throw:
        value = eqx.error_if(
            value,
            code != SUCCESS,
            "relaxed_energy: the relaxation did not converge (codes: "
            + "; ".join(f"{k} {m}" for k, m in RESULT_MESSAGES.items() if k != SUCCESS)
            + "); code 4 is accepted by relax but not here: the implicit gradient needs an exact"
            " fixed point. Raise max_iterations, loosen tol, or pass throw=False",
        )
    return value


def _sphere_levels(surfaces, grid, levels, pins, features, dtype):
    """`(grids, constraints, hold_rotation)` of the cubed-sphere levels (`relax`'s rules: `grid`
    an integer `n`, or the default / `None` for the meshes' `n`; pins and features unit vectors;
    the rotation held for meshes of one template; `surfaces` as given). They must share their
    parameterisation: there is no alignment search here (it is not differentiable)."""
    from .._pairing._sphere_api import (
        check_sphere_grid,
        meshes_of_one_template,
        sphere_features,
        sphere_levels,
        sphere_points,
    )
    from .._relax._sphere_grid import level_sizes_sphere

    n = check_sphere_grid(None if isinstance(grid, tuple) else grid, *surfaces)
    pins_arr = None if pins is None else sphere_points(pins, "pins")
    feats = sphere_features(features, np.eye(3))
    grids, cons = sphere_levels(level_sizes_sphere(n, levels), pins_arr, feats, dtype)
    return grids, cons, meshes_of_one_template(*surfaces)


def _positive_int(value, name: str, minimum: int = 1) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _positive_float(value, name: str, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be finite and {'>=' if allow_zero else '>'} 0, got {value!r}")
    return v


def _check_mesh_grid(mesh_grid) -> tuple[int, int]:
    try:
        ms, mt = mesh_grid
        ok = all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in (ms, mt))
    except (TypeError, ValueError):
        ok = False
    if not ok or ms < 3 or mt < 2:
        raise ValueError(f"mesh_grid must be a pair (ms >= 3, mt >= 2) of integers, got {mesh_grid!r}")
    return int(ms), int(mt)


def _smooth_mesh(surface, mesh_grid, name: str):
    """A `MeshSurface`'s `to_grid_surface(mesh_grid)` (as `relax(smooth_meshes=True)`); others unchanged."""
    from .._mesh._surface import MeshSurface

    if not isinstance(surface, MeshSurface):
        return surface
    if mesh_grid is None:
        if isinstance(surface.V, jax.core.Tracer):
            raise ValueError(
                f"{name} is a MeshSurface with traced vertices (inside jit/grad): its smooth "
                "surface's default sample grid depends on the vertex values; pass "
                "mesh_grid=(ms, mt), e.g. mesh.to_grid_surface().shape, or smooth_meshes=False"
            )
        return surface.to_grid_surface()
    return surface.to_grid_surface(mesh_grid)


def relaxed_energy(
    reference: AbstractSurface,
    deformed: AbstractSurface,
    grid: tuple[int, int] | int = (16, 11),
    levels: int = 1,
    boundary: str = "slide",
    pins: Float[ArrayLike, "k 2"] | None = None,
    features: tuple | None = None,
    tol: float | tuple[float, float] = (1e-7, 1e-12),
    max_iterations: int = 200,
    throw: bool = True,
    *,
    memory: int = 5,
    tikhonov: float = 1e-3,
    smooth_meshes: bool = True,
    mesh_grid: tuple[int, int] | None = None,
    gmres_rtol: float | None = None,
    gmres_max_steps: int = 400,
    gmres_restart: int = 40,
) -> Float[Array, ""]:
    """The strain-based distance after relaxation, differentiable through the relaxation.

    **Value:** the area-weighted mean strain energy `sum_u A_u W_u / sum_u A_u`
    (`W = E1^2 + E2^2`, `A_u` the reference area of grid point `u`) on the relaxed
    grid: the same number as `similarity(reference, deformed, grid, levels, ...)`
    with the same relaxation settings (measured equal to 2e-17 in float64).

    **Gradients** (`jax.grad`, `jax.vjp`; `jax.jvp` too) with respect to any array the
    surfaces hold or close over (`GridSurface.points`, `MeshSurface.V` through
    `with_vertices`, shape parameters of a `ParametricSurface` built inside the
    differentiated function, e.g. `jaxstrain.shapes.cylinder(radius, length)`) come
    from the **implicit function theorem** at the relaxation's fixed point, not from
    the envelope theorem (the relaxation minimises strain variation, not this energy,
    so the map's motion counts) nor from the last solve (that misses how the targets
    move with the map). Measured against central differences in float64: relative difference
    1.5e-7 (bend radius of a bent tube), where holding the map (envelope) is 4.3 %
    off and differentiating the last global step 2.9 % off; see Differentiability
    in the docs. Jittable (jit the whole loss once:
    a `ParametricSurface` built inside it compiles once for all parameter values).
    Where the strain is isotropic (`E1 == E2`) the relaxation's filter is not
    differentiable: the gradient stays finite but can be off by about 1 % (measured
    0.9 % at a uniform isotropic stretch seen through a skewed parameterisation).

    Precision: float64 (`jax.config.update("jax_enable_x64", True)`) where the gradient
    matters. float32 works with its default adjoint tolerance (`gmres_rtol=1e-4`; measured
    1e-7 relative to the analytic gradient on a stretched tube, 7e-7 from float64 on the
    bent tube); a tighter `gmres_rtol` in float32 makes lineax raise ("stagnation",
    "breakdown").

    **Arguments:**

    - `reference`, `deformed`: `AbstractSurface`s on the same parameter domain: the square,
      the strip, or the sphere (closed surfaces: `grid` the cubed sphere's `n`, the default
      from the surfaces as in `relax`; `pins` and `features` unit vectors; the surfaces must
      share their parameterisation, e.g. parametric surfaces or `with_vertices` of one mesh:
      there is no alignment search, it is not differentiable).
    - `grid`, `levels`, `boundary`, `pins`, `features`, `tol`, `max_iterations`, `memory`,
      `tikhonov`, `smooth_meshes`: as `relax`. With `levels > 1` the coarse levels only
      choose the finest level's starting point; the derivative is that of the finest
      level's fixed point (each level compiles its own loop). A tight `tol` (default
      `1e-7` relative change of the energy) matters: the gradient is exact at the
      exact fixed point.
    - `throw`: raise (through `equinox.error_if`) when the relaxation does not converge.
    - `mesh_grid`: sample grid of a `MeshSurface`'s smooth surface
      (`MeshSurface.to_grid_surface(mesh_grid)`); needed when its vertices are traced.
    - `gmres_rtol` (default `1e-8` in float64, `1e-4` in float32; the absolute
      tolerance is the same number, both per component), `gmres_max_steps` (restart
      cycles, lineax's count), `gmres_restart` (Krylov vectors per cycle): the adjoint
      GMRES solve (lineax). It raises if it does not reach the tolerance. Measured
      (bent tube, float64): 3 cycles on 10x7, 24 on 16x11, 16 on 24x16.

    **Returns:** a scalar array (dimensionless, >= 0).
    """
    for name, surf in (("reference", reference), ("deformed", deformed)):
        if not isinstance(surf, AbstractSurface):
            raise ValueError(
                f"{name} must be an AbstractSurface (ParametricSurface, GridSurface, MeshSurface), "
                f"got {type(surf).__name__}"
            )
    if reference.domain != deformed.domain:
        raise ValueError(
            f"reference and deformed must share the parameter domain: it is {reference.domain!r} "
            f"for reference and {deformed.domain!r} for deformed (periodic_s {reference.periodic_s} "
            f"and {deformed.periodic_s})"
        )
    periodic = bool(reference.periodic_s)
    if periodic != bool(deformed.periodic_s):
        raise ValueError(
            "reference and deformed must share the parameter domain: periodic_s is "
            f"{reference.periodic_s} for reference and {deformed.periodic_s} for deformed"
        )
    sphere = reference.domain == "sphere"
    options = RelaxOptions.checked(
        boundary=boundary, tol=tol, max_iterations=max_iterations, memory=memory, tikhonov=tikhonov, sphere=sphere
    )
    levels = _positive_int(levels, "levels")
    given = (reference, deformed)
    dtype = jnp.result_type(float)
    if gmres_rtol is None:
        gmres_rtol = 1e-8 if dtype == jnp.float64 else 1e-4
    gmres_rtol = _positive_float(gmres_rtol, "gmres_rtol")
    gmres_max_steps = _positive_int(gmres_max_steps, "gmres_max_steps")
    gmres_restart = _positive_int(gmres_restart, "gmres_restart")
    if mesh_grid is not None:
        mesh_grid = _check_mesh_grid(mesh_grid)
    if smooth_meshes:
        reference = _smooth_mesh(reference, mesh_grid, "reference")
        deformed = _smooth_mesh(deformed, mesh_grid, "deformed")

    if sphere:
        grids, cons_levels, hold = _sphere_levels(given, grid, levels, pins, features, dtype)
    else:
        sizes = level_sizes(*check_grid(grid, periodic), periodic, levels)
        pins_arr = None if pins is None else as_points(pins, "pins", periodic)
        feats = check_features(features, periodic)
        grids, cons_levels = square_levels(sizes, periodic, boundary, pins_arr, feats, dtype)
        hold = periodic and boundary == "slide"
    config = options.config(hold_rotation=hold)
    gmres = lx.GMRES(rtol=gmres_rtol, atol=gmres_rtol, max_steps=gmres_max_steps, restart=gmres_restart)
    return _relaxed_energy(reference, deformed, grids, cons_levels, config, gmres, bool(throw))
