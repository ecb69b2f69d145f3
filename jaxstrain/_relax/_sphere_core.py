"""One relaxation level on the sphere as a pure function (a `lax.while_loop` with fixed shapes),
and the hierarchy's prolongation between cubed spheres.

The iteration is `_core`'s: the same state, Anderson acceleration, stopping rules and result
codes (`_core.advance`), with the sphere's fold check (`sphere_folded_points`: every dual-cell
triangle keeps its orientation) in place of the square grid's.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._strain._field import strain_from_F
from .._surfaces._cubed_sphere import cubed_sphere
from .._surfaces._cubed_sphere import default_sphere_n as default_sphere_n  # noqa: F401 (its home was here)
from .._util.arrays import device_array
from .._util.compile import fast_jit
from ._core import advance, iterate_until_stop
from ._sphere_grid import (
    SphereGrid,
    dual_dets,
    from_sphere,
    interpolation_triangles,
    sphere_folded_points,
    to_sphere,
)
from ._sphere_steps import (
    SphereConfig,
    SphereGeometry,
    sphere_geometry,
    sphere_global_step,
    sphere_local_step,
)
from ._steps import Constraints


def min_det(geo: SphereGeometry, config: SphereConfig):
    """The floor of the dual-cell dets: `min_area_fraction` of the reference grid's smallest."""
    return config.min_area_fraction * jnp.min(dual_dets(geo.grid.x, geo.grid))


def sphere_iterate(state, geo: SphereGeometry, deformed, cons: Constraints, feat_points, floor, config):
    """One iteration: local step, filter, global step, accelerated and fold-checked update."""
    g = geo.grid
    y = state.phi
    # a step may not shrink any dual cell below half the current smallest one (nor below the floor)
    floor = jnp.minimum(floor, 0.5 * jnp.min(dual_dets(to_sphere(y, g), g)))
    loc = sphere_local_step(geo, deformed, y)
    E = loc.energy
    dE = jnp.abs(E - state.energy_prev)
    converged = (state.k > 0) & (dE <= config.atol + config.rtol * jnp.abs(E))
    if config.solver == "gradient":  # optimistix Gauss–Newton on the frozen-target problem
        from ._sphere_gradient import sphere_gradient_step  # imports optimistix (0.2-0.4 s)

        d, cg_steps = sphere_gradient_step(geo, deformed, loc, y, cons, feat_points, config)
    else:
        d, cg_steps = sphere_global_step(geo, loc, y, cons, feat_points, config)
    return advance(
        state, y, d, loc, converged, jnp.isfinite(E), floor, cg_steps, config,
        folded=lambda v, m: sphere_folded_points(v, g, m),
    )


def run_sphere_level(
    reference, deformed, y0, cons: Constraints, grid: SphereGrid, config: SphereConfig, geo=None
):
    """One level: `(y, stats)` from the start `y0` (N, 2); `stats` as `_core.run_level`'s.
    `geo`: the reference's `sphere_geometry` on `grid`, if the caller has it."""
    geo = sphere_geometry(reference, grid) if geo is None else geo
    feat_points = _feature_points(deformed, cons.feat_st)
    floor = min_det(geo, config)

    return iterate_until_stop(
        lambda s: sphere_iterate(s, geo, deformed, cons, feat_points, floor, config), y0, config
    )


def _feature_points(deformed, feat_st):
    """The deformed surface at the features' targets (k, 3); without features no evaluation (a
    surface evaluation is ~200 operations in every program that holds it)."""
    if feat_st.shape[0] == 0:
        return jnp.zeros((0, 3), feat_st.dtype)
    return deformed(feat_st)


def before_after(reference, deformed, y, grid: SphereGrid, geo=None):
    """Grid strain (8-neighbour least-squares `F`) of the identity and of `y`, the reference
    grid points and the deformed points. `geo` as `run_sphere_level`'s."""
    geo = sphere_geometry(reference, grid) if geo is None else geo

    def field(v):
        loc = sphere_local_step(geo, deformed, v)
        return strain_from_F(loc.F, geo.Bref, loc.Bdef), loc.Q

    (fields, Q) = jax.vmap(field)(jnp.stack([jnp.zeros_like(y), y]))
    before, after = (jax.tree.map(lambda a, i=i: a[i], fields) for i in range(2))
    return before, after, geo.P, Q[1]


run_sphere_level_jit = fast_jit(run_sphere_level)


@fast_jit
def relax_and_measure(reference, deformed, y0, cons, grid, config):
    """The last level and `before_after` as one program (one compile instead of two), on one
    reference geometry (the reference evaluated once)."""
    geo = sphere_geometry(reference, grid)
    y, stats = run_sphere_level(reference, deformed, y0, cons, grid, config, geo)
    return y, stats, before_after(reference, deformed, y, grid, geo)


def grid_interpolator(n: int, dtype=None):
    """The triangulation of `cubed_sphere(n)`'s points (dual quads split, dual triangles) as a
    sphere locator with its triangles: `(locator, triangles)` for `interpolate_on_grid`. Built
    once per `n` and float type (16 ms at n = 8, 97 ms at n = 24; the command line needs it
    before the relaxation, which needs it again)."""
    return _grid_interpolator(int(n), jnp.dtype(jnp.result_type(float)))


@functools.lru_cache(maxsize=16)
def _grid_interpolator(n: int, dtype):  # `dtype`: the locator's float type (jax_enable_x64)
    from .._mesh._sphere_locate import build_sphere_locator

    g = cubed_sphere(n)
    tris = interpolation_triangles(g.dual_quads, g.dual_triangles)
    return build_sphere_locator(g.points, tris), device_array(tris, jnp.int32)


def interpolate_on_grid(values, interp, P):
    """Piecewise-linear interpolation of grid values (N, ...) at unit vectors `P` (..., 3)."""
    from .._mesh._sphere_locate import interpolate, locate_sphere

    loc, tris = interp
    face, bary, _ = locate_sphere(loc, P)
    return interpolate(tris, values, face, bary.astype(values.dtype))


def prolongate_sphere(y_coarse, g_coarse: SphereGrid, interp_coarse, g_fine: SphereGrid, pinned=None):
    """Carry a coarse level's map to the next finer grid: interpolate `phi` (unit vectors) on the
    coarse grid's triangulation at the fine points, normalise, take the fine charts' `y`."""
    phi_c = to_sphere(y_coarse, g_coarse)
    phi_f = interpolate_on_grid(phi_c, interp_coarse, g_fine.x)
    phi_f = phi_f / jnp.linalg.norm(phi_f, axis=-1, keepdims=True)
    y = from_sphere(phi_f, g_fine)
    if pinned is not None:
        y = jnp.where(pinned, 0.0, y)
    return y


def level_sizes_sphere(n: int, levels: int) -> list[int]:
    """Cubed-sphere sizes coarse to fine: each coarser level halves `n` (at least 4)."""
    sizes = [int(n)]
    for _ in range(levels - 1):
        c = sizes[0] // 2
        if c < 4:
            raise ValueError(
                f"levels={levels} is too many for grid n={n}: level {len(sizes)} would have n={c} "
                f"(at least 4); at most {len(sizes)} levels fit"
            )
        sizes.insert(0, c)
    return sizes
