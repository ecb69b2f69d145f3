"""The relaxation grid on the sphere: a cubed sphere with a neighbour table (the algorithm notes,
Sec. 10).

The unknowns are 2 numbers per grid point, the point's own gnomonic chart
`phi_u(y_u) = normalize(x_u + B_u y_u)` (`x_u` the grid point, `B_u` its tangent frame), so the
iteration state `y` (N, 2) is a plain vector space as `phi` (ns, nt, 2) is on the square: Anderson
mixing, step halving, the fixed-point residual and the hierarchy work unchanged, and `y = 0` is
the identity. Neighbour access is a gather through the table (`neighbours`); the transpose of the
stencil is a gather through the reverse slots (`scatter_neighbours`), no scatter-add.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._surfaces._cubed_sphere import cubed_sphere
from .._surfaces._sphere import jacobian_in_frame
from .._util.arrays import device_array
from .._util.linalg import normalize
from ._domain import AbstractGrid

MAX_CHART = float(np.tan(np.radians(60.0)))  # a step may not take |y_u| beyond tan(60 deg)


class SphereGrid(AbstractGrid):
    """Arrays of one cubed-sphere level (pytree leaves, passed into the jitted programs).

    `x` (N, 3) grid points, `B` (N, 3, 2) their tangent frames, `nbr` (N, 8) neighbour indices in
    `OFFSETS` order (a missing corner diagonal holds the centre), `rev` (N, 8) the slot pointing
    back (-1 if missing), `w` (N, 8) weights (0 for the missing diagonal), `tris` (M, 3) the
    triangles of the dual cells (each dual quad split both ways, and the 8 dual triangles): all
    of them positive means no dual cell is folded or non-convex. `n` cells per cube-face side.
    """

    x: jax.Array
    B: jax.Array
    nbr: jax.Array
    rev: jax.Array
    w: jax.Array
    tris: jax.Array
    n: int = eqx.field(static=True)
    interp: tuple | None = None  # (locator, triangles) of the grid's triangulation

    @property
    def domain(self) -> str:
        return "sphere"

    @property
    def shape(self) -> tuple[int]:
        return (self.size,)

    @property
    def size(self) -> int:
        return 6 * self.n * self.n

    # the relaxation's domain interface (`_domain.AbstractGrid`): the unknowns are chart
    # coordinates `y` (N, 2), the identity `y = 0`, the parameters `to_sphere(y)` (N, 3)
    def st(self, dtype=None):
        return self.x if dtype is None else self.x.astype(dtype)

    def identity(self, dtype=None):
        return jnp.zeros((self.size, 2), self.x.dtype if dtype is None else dtype)

    def weights(self, dtype):
        return self.w.astype(dtype)

    def quadrature(self, dtype):
        """Each point's cell solid angle (N,) (summing to 4 pi)."""
        return device_array(cubed_sphere(self.n).cell_areas, dtype)

    def evaluate(self, surface, y):
        """Points (N, 3) and Jacobians along the charts (N, 3, 2) of `surface` at `phi(y)`."""
        phi = to_sphere(y, self)
        Q, J = surface.point_and_jacobian(phi)
        return Q, jacobian_in_frame(J, phi, chart_derivative(y, self))

    def points(self, surface, y):
        return surface(to_sphere(y, self))

    def parameters(self, y):
        return to_sphere(y, self)

    def neighbours(self, a):
        return neighbours(a, self)

    def with_neighbours(self, a):
        return with_neighbours(a, self)

    def scatter_neighbours(self, b):
        return scatter_neighbours(b, self)

    def reverse_blocks(self, ab):
        """Block `(p, q = nbr[p, k])` of the normal matrix from row `(q, rev[p, k])`:
        `(a^T b)^T` read there (N, 8, 2, 2); 0 where the slot does not exist."""
        valid = (self.rev >= 0)[..., None, None].astype(ab.dtype)
        back = ab[self.nbr, jnp.where(self.rev >= 0, self.rev, 0)]
        return valid * jnp.swapaxes(back, -1, -2)

    def stencil_apply(self, N, d):
        """`(N d)_p = N[p, 0] d_p + sum_k N[p, k + 1] d_nbr[p, k]` (elementwise per slot: measured
        2.2x faster on CPU than one einsum over the gathered (N, 9, 2) neighbours)."""
        acc = N[:, 0, :, 0] * d[:, 0:1] + N[:, 0, :, 1] * d[:, 1:2]
        for k in range(8):
            dk = d[self.nbr[:, k]]
            acc = acc + N[:, k + 1, :, 0] * dk[:, 0:1] + N[:, k + 1, :, 1] * dk[:, 1:2]
        return acc

    def floor(self, fraction, dtype):
        """The fold floor: `fraction` of the reference grid's smallest dual-cell det."""
        return (fraction * jnp.min(dual_dets(self.x, self))).astype(dtype)

    def smallest_cell(self, y):
        return jnp.min(dual_dets(to_sphere(y, self), self))

    def folded(self, y, floor):
        return sphere_folded_points(y, self, floor)

    def neutral_projector(self, y, mask):
        """The sphere's 3 rotations held (`rotation_projector`)."""
        return rotation_projector(y, mask, self)

    def prolongate(self, y, fine: SphereGrid):
        """Carry `y` to the finer grid `fine`: `phi` (unit vectors) interpolated on this grid's
        triangulation at the fine points, normalised, in the fine charts."""
        phi_f = interpolate_on_grid(to_sphere(y, self), self.interp, fine.x)
        return from_sphere(phi_f / jnp.linalg.norm(phi_f, axis=-1, keepdims=True), fine)

    def map_points(self, phi, p, rotation):
        """`RelaxResult.map`: the aligned `phi` (`rotation^T phi`) interpolated at the unit vectors
        `p`, normalised, turned back by `rotation`."""
        from .._surfaces._sphere import rotated_points

        aligned = rotated_points(rotation.T, phi)
        q = interpolate_on_grid(aligned, self.interp, p)
        return rotated_points(rotation, q / jnp.linalg.norm(q, axis=-1, keepdims=True))


def fold_triangles(quads: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """The 4 corner triangles of every dual quad (both diagonal splits) and the dual triangles."""
    q = quads
    corner = [q[:, [0, 1, 2]], q[:, [0, 2, 3]], q[:, [0, 1, 3]], q[:, [1, 2, 3]]]
    return np.concatenate(corner + [tris], axis=0)


def interpolation_triangles(quads: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """A triangulation of the sphere by the grid points: each dual quad split once, plus the 8
    dual triangles (counter-clockwise seen from outside)."""
    return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]], tris], axis=0)


def sphere_grid(n: int, dtype=None, interp: bool = True) -> SphereGrid:
    """The `SphereGrid` of `cubed_sphere(n)` in `dtype` (default JAX's float), with its
    triangulation's locator (`interp`: for prolongation and `RelaxResult.map`). Built once per
    `n`, float type and `interp` (its arrays are immutable; measured 11 ms at n = 8 and 87 ms at
    n = 24 besides the locator, which a warm `relax` spent again at every call)."""
    return _sphere_grid(int(n), jnp.dtype(jnp.result_type(float) if dtype is None else dtype), bool(interp))


@functools.lru_cache(maxsize=16)
def _sphere_grid(n: int, dtype, interp: bool) -> SphereGrid:
    g = cubed_sphere(n)
    i32 = jnp.int32
    with jax.ensure_compile_time_eval():  # concrete arrays, also when first built inside a trace
        return SphereGrid(
            x=device_array(g.points, dtype),
            B=device_array(g.frames, dtype),
            nbr=device_array(g.neighbours, i32),
            rev=device_array(g.reverse, i32),
            w=device_array(g.weights, dtype),
            tris=device_array(fold_triangles(g.dual_quads, g.dual_triangles), i32),
            n=int(n),
            interp=grid_interpolator(n, dtype) if interp else None,
        )


def grid_interpolator(n: int, dtype=None):
    """The triangulation of `cubed_sphere(n)`'s points (dual quads split, dual triangles) as a
    sphere locator with its triangles: `(locator, triangles)` for `interpolate_on_grid`."""
    return _grid_interpolator(int(n), jnp.dtype(jnp.result_type(float) if dtype is None else dtype))


@functools.lru_cache(maxsize=16)
def _grid_interpolator(n: int, dtype):  # `dtype`: the locator's float type (jax_enable_x64)
    from .._surfaces._sphere_locate import build_sphere_locator

    g = cubed_sphere(n)
    tris = interpolation_triangles(g.dual_quads, g.dual_triangles)
    with jax.ensure_compile_time_eval():  # concrete arrays, also when first built inside a trace
        return build_sphere_locator(g.points, tris), device_array(tris, jnp.int32)


def interpolate_on_grid(values, interp, P):
    """Piecewise-linear interpolation of grid values (N, ...) at unit vectors `P` (..., 3)."""
    from .._surfaces._sphere_locate import interpolate, locate_sphere

    loc, tris = interp
    face, bary, _ = locate_sphere(loc, P)
    return interpolate(tris, values, face, bary.astype(values.dtype))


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


def neighbours(a, g: SphereGrid):
    """The 8 neighbour values: (N, ...) -> (N, 8, ...)."""
    return a[g.nbr]


def with_neighbours(a, g: SphereGrid):
    """Centre and 8 neighbours: (N, ...) -> (N, 9, ...), centre first."""
    return jnp.concatenate([a[:, None], a[g.nbr]], axis=1)


def scatter_neighbours(b, g: SphereGrid):
    """Transpose of `neighbours`: (N, 8, ...) -> (N, ...), `out[nbr[p, k]] += b[p, k]`, as a
    gather: `out[q] = sum_k' b[nbr[q, k'], rev[q, k']]` over the slots that exist."""
    valid = g.rev >= 0
    vals = b[g.nbr, jnp.where(valid, g.rev, 0)]  # (N, 8, ...)
    mask = valid.reshape(valid.shape + (1,) * (vals.ndim - 2)).astype(vals.dtype)
    return jnp.sum(vals * mask, axis=1)


def to_sphere(y, g: SphereGrid):
    """Unit vectors `phi = normalize(x + B y)` (N, 3) of the chart coordinates `y` (N, 2)."""
    return normalize(g.x + jnp.einsum("nij,nj->ni", g.B, y))


def from_sphere(phi, g: SphereGrid):
    """Chart coordinates `y = B^T phi / (x . phi)` (N, 2) of unit vectors `phi` (N, 3) (the
    inverse of `to_sphere` on the hemisphere around each grid point)."""
    dot = jnp.sum(g.x * phi, axis=-1, keepdims=True)
    return jnp.einsum("nij,ni->nj", g.B, phi) / dot


def chart_derivative(y, g: SphereGrid):
    """`d phi / d y` (N, 3, 2): `(I - phi phi^T) B / |x + B y|`."""
    v = g.x + jnp.einsum("nij,nj->ni", g.B, y)
    r = jnp.linalg.norm(v, axis=-1)
    phi = v / r[:, None]
    PB = g.B - phi[:, :, None] * jnp.einsum("ni,nij->nj", phi, g.B)[:, None, :]
    return PB / r[:, None, None]


def dual_dets(phi, g: SphereGrid):
    """`det[phi_a, phi_b, phi_c]` (M,) of the dual-cell triangles (`g.tris`): all positive while
    no cell of the grid is folded (6 times the signed volume of the tetrahedron with the origin)."""
    a, b, c = phi[g.tris[:, 0]], phi[g.tris[:, 1]], phi[g.tris[:, 2]]
    return jnp.sum(a * jnp.cross(b, c), axis=-1)


def sphere_grid_ok(y, g: SphereGrid, min_det):
    """`True` when every dual-cell triangle keeps `det > min_det` and every `|y_u| < MAX_CHART`."""
    return ~jnp.any(sphere_folded_points(y, g, min_det))


def sphere_folded_points(y, g: SphereGrid, min_det):
    """(N,) `True` at the corners of every dual-cell triangle with `det <= min_det` and at the
    points whose chart coordinate leaves `MAX_CHART`: where a step must be shortened."""
    bad_tri = ~(dual_dets(to_sphere(y, g), g) > min_det)  # NaN counts as bad
    bad = jnp.zeros(y.shape[0], bool).at[g.tris].max(jnp.broadcast_to(bad_tri[:, None], g.tris.shape))
    return bad | ~(jnp.sum(y * y, axis=-1) < MAX_CHART**2)


def rotation_fields(y, g: SphereGrid):
    """The chart velocities (3, N, 2) of the 3 rigid rotations `omega_i x phi` of the sphere."""
    phi = to_sphere(y, g)
    D = chart_derivative(y, g)  # N, 3, 2
    DtD = jnp.einsum("nki,nkj->nij", D, D)
    inv = jnp.linalg.inv(DtD)
    out = []
    for i in range(3):
        e = jnp.zeros(3, phi.dtype).at[i].set(1.0)
        v = jnp.cross(jnp.broadcast_to(e, phi.shape), phi)  # N, 3 (tangent at phi)
        out.append(jnp.einsum("nij,nkj,nk->ni", inv, D, v))
    return jnp.stack(out)


def rotation_projector(y, mask, g: SphereGrid):
    """Orthogonal projector onto `{d : held unknowns 0, no component along the 3 rotations}`.

    The 3 rotation fields (masked by the free unknowns) are orthonormalised once (Cholesky of
    their 3x3 Gram matrix); `project(d) = m d - Q (Q^T m d)`.
    """
    G = mask[None] * rotation_fields(y, g)  # 3, N, 2
    flat = G.reshape(3, -1)
    gram = flat @ flat.T
    scale = jnp.trace(gram) / 3.0 + jnp.finfo(gram.dtype).tiny
    L = jnp.linalg.cholesky(gram + 1e-6 * scale * jnp.eye(3, dtype=gram.dtype))
    Q = jax.scipy.linalg.solve_triangular(L, flat, lower=True)  # 3, N*2, orthonormal rows

    def project(d):
        d = mask * d
        return d - (Q.T @ (Q @ d.reshape(-1))).reshape(d.shape)

    return project
