"""Per-face strain between two meshes with the same connectivity."""

from __future__ import annotations

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, ArrayLike, Float, Real

from .._mesh._checks import (
    ZERO_AREA_RTOL,
    vertex_extent2,
)
from .._util.chunks import map_chunked
from .._util.compile import glue_jit
from .._util.linalg import half_angle, safe_sqrt
from .._util.precision import WARN_STRAIN_ERROR
from ._field import StrainField, strain_from_F
from ._mesh_run import run_checked


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(a):
    n = safe_sqrt(_dot(a, a))
    n = jnp.where(n > 0, n, 1.0)
    return tuple(x / n for x in a)


def _triangle_frame(u, w):
    """Component-wise frame of each triangle and its edges in that frame.

    From the edges `u = v1 - v0`, `w = v2 - v0` (component triples, `_corner_edges`), returns
    `(e1, e2, x00, x01, x11)`: `e1 = unit(u)`, `e2 = n x e1` as triples of (#F,) arrays, and
    the edge matrix `[[x00, x01], [0, x11]]` (columns: `u`, `w` in the frame; upper
    triangular by construction).
    """
    e1 = _unit(u)
    n = _unit(_cross(u, w))
    e2 = _cross(n, e1)
    return e1, e2, _dot(e1, u), _dot(e1, w), _dot(e2, w)


def _corner_edges(V, F):
    """Edge vectors `v1 - v0`, `v2 - v0` of each face as component lists (3 arrays (#F,) each)."""
    VT = V.T
    p = [[VT[i][F[:, k]] for i in range(3)] for k in range(3)]
    return [p[1][i] - p[0][i] for i in range(3)], [p[2][i] - p[0][i] for i in range(3)]


def _edge_green(u, w, U, W):
    """Green strain of each face in its reference frame, from edge Gram matrices.

    With `u, w` the reference edges `v1 - v0, v2 - v0` and `U, W` the deformed
    ones, `D = [[U.U - u.u, U.W - u.w], [., W.W - w.w]]` is `2 X^T E X` for the
    reference edge matrix `X = L^T` (Cholesky of the reference Gram matrix,
    i.e. the edges in the frame `e1 = u/|u|`, `e2 = n x e1`). Solving for `E`
    needs no square root and no deformed frame, and `D` is formed from edge differences
    and sums, `(U - u).(U + u)` (no `1 - 1` cancellation, so small strains and
    thin triangles keep their relative precision in float32); the area term `|u x w|^2` is a sum of squares (exact for slivers).

    Returns `(E00, E01, E11)`, each (#F,), from the edge component triples
    (`_corner_edges` of both meshes).
    """
    a, b = _dot(u, u), _dot(u, w)
    # U.U - u.u = (U - u).(U + u) etc.: exact where the displacement is small or thin
    du, su = [U[i] - u[i] for i in range(3)], [U[i] + u[i] for i in range(3)]
    dw, sw = [W[i] - w[i] for i in range(3)], [W[i] + w[i] for i in range(3)]
    D00 = _dot(du, su)
    D01 = 0.5 * (_dot(du, sw) + _dot(su, dw))
    D11 = _dot(dw, sw)
    n = _cross(u, w)
    det = _dot(n, n)  # a c - b^2, without cancellation
    a = jnp.where(a > 0, a, 1.0)
    det = jnp.where(det > 0, det, 1.0)
    E00 = 0.5 * D00 / a
    E01 = 0.5 * (D01 - b * D00 / a) / safe_sqrt(det)
    E11 = 0.5 * ((b * b / a) * D00 - 2.0 * b * D01 + a * D11) / det
    return E00, E01, E11


def _face_codes(edges_ref, edges_def, F, nv, limits):
    """Per-face check bits (uint8): 1 index out of range, 2 zero-area in `V_ref`, 4 in `V_def`.

    Zero-area as `check_mesh`: `area <= ZERO_AREA_RTOL * extent^2`, tested as
    `|u x w|^2 > (2 ZERO_AREA_RTOL extent^2)^2` in the computation's precision (NaN fails it),
    on the edges the strain uses (`_corner_edges` of each mesh).
    """
    code = jnp.any((F < 0) | (F >= nv), axis=1).astype(jnp.uint8)
    for bit, (u, w), limit in ((2, edges_ref, limits[0]), (4, edges_def, limits[1])):
        n = _cross(u, w)
        code = code | jnp.where(_dot(n, n) > limit, 0, bit).astype(jnp.uint8)
    return code


def _principal(E00, E01, E11):
    mean = 0.5 * (E00 + E11)
    half = 0.5 * (E00 - E11)
    r = safe_sqrt(half * half + E01 * E01)
    return mean + r, mean - r, half


# Faces per chunk: the 18 coordinate gathers of a chunk stay in cache (XLA CPU does not fuse
# gathers into their consumers, so unchunked each one writes a #F array to memory). Measured
# on 2 cores at 10^6 faces, principal strains: 19.6 M faces/s unchunked, 45.8 in chunks of
# 4096, 59.7 of 32768 (XLA still splits a chunk over the threads); full field 3.9 -> 7.0.
# Batches up to 8 chunks run unchunked (at 10^5 faces they stay in cache anyway).
MESH_CHUNK = 32768


@jax.jit
def _mesh_principal(V_ref, V_def, F):
    return map_chunked(lambda Fc: _principal_faces(*_both_edges(V_ref, V_def, Fc)), F, chunk=MESH_CHUNK)


@jax.jit
def _mesh_strain(V_ref, V_def, F):
    return map_chunked(lambda Fc: _mesh_strain_faces(*_both_edges(V_ref, V_def, Fc)), F, chunk=MESH_CHUNK)


def _both_edges(V_ref, V_def, F):
    """The edges of both meshes (each coordinate of each corner gathered once: tracing and
    lowering a gather costs more than the arithmetic around it)."""
    return _corner_edges(V_ref, F), _corner_edges(V_def, F)


def _checked_program(per_face, with_stats: bool):
    """`(V_ref, V_def, F) -> (per_face(V_ref, V_def, F chunk), flags)`, one jitted program.

    The input checks run in the same program: the face checks (`_face_codes`) in the
    chunks, next to the strain and on the same gathered corners, and the finiteness of the
    vertices as two reductions. `flags` (5,): non-finite `V_ref`, face index out of range,
    zero-area face of `V_ref`, non-finite `V_def`, zero-area face of `V_def` (the order of
    `check_mesh`'s messages). `stats` (4,) (`with_stats`, else None: NumPy inputs only):
    the extents of both meshes, and whether either has an edge short enough for float rounding
    to matter (the host's rounding warning; measured at 10^6 faces, principal strains: 43 ms
    without, 58 ms with them).
    """

    @glue_jit  # not a stored program: deserialising one imports SciPy (jax's LAPACK set-up)
    def program(V_ref, V_def, F):
        nv = V_ref.shape[0]
        limits = [(2 * ZERO_AREA_RTOL * vertex_extent2(V)) ** 2 for V in (V_ref, V_def)]

        # an edge shorter than this makes float rounding of the coordinates a strain error
        # above WARN_STRAIN_ERROR (`rounding_strain_error`; the host then computes it exactly)
        short2 = [(2 * jnp.finfo(V.dtype).eps * jnp.max(jnp.abs(V)) / WARN_STRAIN_ERROR) ** 2 for V in (V_ref, V_def)]

        def one(Fc):
            edges_ref, edges_def = _both_edges(V_ref, V_def, Fc)
            code = _face_codes(edges_ref, edges_def, Fc, nv, limits)
            if with_stats:
                for bit, edges, limit in ((8, edges_ref, short2[0]), (16, edges_def, short2[1])):
                    code = code | jnp.where(_has_short_edge(edges, limit), bit, 0).astype(jnp.uint8)
            return per_face(edges_ref, edges_def), code

        out, code = map_chunked(one, F, chunk=MESH_CHUNK)
        stats = None if not with_stats else lax.stop_gradient(
            jnp.stack(
                [jnp.max(jnp.max(V, axis=0) - jnp.min(V, axis=0)) for V in (V_ref, V_def)]
                + [jnp.any(code & 8), jnp.any(code & 16)]
            )
        )
        flags = jnp.stack(
            [
                ~jnp.all(jnp.isfinite(V_ref)),
                jnp.any(code & 1),
                jnp.any(code & 2),
                ~jnp.all(jnp.isfinite(V_def)),
                jnp.any(code & 4),
            ]
        )
        return out, flags, stats

    return program


def _has_short_edge(edges, limit2):
    """Per face: has it an edge of positive length whose square is below `limit2`?"""
    u, w = edges
    lengths = [_dot(e, e) for e in (u, w, [u[i] - w[i] for i in range(3)])]
    return jnp.any(jnp.stack([(x > 0) & (x < limit2) for x in lengths]), axis=0)


def _principal_faces(edges_ref, edges_def):
    E1, E2, _ = _principal(*_edge_green(*edges_ref, *edges_def))
    return E1, E2




def _mesh_strain_faces(edges_ref, edges_def):
    e1, e2, x00, x01, x11 = _triangle_frame(*edges_ref)
    f1, f2, y00, y01, y11 = _triangle_frame(*edges_def)
    # F = Y X^{-1} with X, Y upper triangular (elementwise: faster than batched 2x2 algebra)
    x00 = jnp.where(x00 != 0, x00, 1.0)
    x11 = jnp.where(x11 != 0, x11, 1.0)
    F00 = y00 / x00
    F01 = (y01 - F00 * x01) / x11
    F11 = y11 / x11
    Fm = jnp.stack([jnp.stack([F00, F01], -1), jnp.stack([jnp.zeros_like(F00), F11], -1)], -2)
    B = jnp.stack([jnp.stack(e1, -1), jnp.stack(e2, -1)], -1)
    Bt = jnp.stack([jnp.stack(f1, -1), jnp.stack(f2, -1)], -1)
    field = strain_from_F(Fm, B, Bt)
    # Strain values from the edge Gram matrices (same quantities, cheaper and more
    # precise); selecting only these under `jit` skips the frames entirely.
    E00, E01, E11 = _edge_green(*edges_ref, *edges_def)
    E1, E2, half = _principal(E00, E01, E11)
    c, s = half_angle(E01, half)
    dir1 = jnp.stack([e1[i] * c + e2[i] * s for i in range(3)], -1)
    dir2 = jnp.stack([e2[i] * c - e1[i] * s for i in range(3)], -1)
    green = jnp.stack([jnp.stack([E00, E01], -1), jnp.stack([E01, E11], -1)], -2)
    stretches = jnp.stack([safe_sqrt(1.0 + 2.0 * E1), safe_sqrt(1.0 + 2.0 * E2)], -1)
    return eqx.tree_at(
        lambda f: (f.green, f.E1, f.E2, f.energy, f.stretches, f.J, f.dir1, f.dir2),
        field,
        (
            green,
            E1,
            E2,
            E1 * E1 + E2 * E2,
            stretches,
            stretches[..., 0] * stretches[..., 1],
            dir1,
            dir2,
        ),
    )


# (device or traced inputs, NumPy inputs)
_mesh_strain_checked = (_checked_program(_mesh_strain_faces, False), _checked_program(_mesh_strain_faces, True))
_mesh_principal_checked = (_checked_program(_principal_faces, False), _checked_program(_principal_faces, True))


def mesh_strain(
    V_ref: Float[ArrayLike, "nv 3"],
    V_def: Float[ArrayLike, "nv 3"],
    F: Real[ArrayLike, "nf 3"],
) -> StrainField:
    """Exact per-face strain of the piecewise-linear map between two meshes.

    Vertex `i` of `V_ref` corresponds to vertex `i` of `V_def` (same
    connectivity `F`). Each triangle maps linearly, so its deformation
    gradient is exact: `F = Y X^{-1}` with `X`, `Y` the two edge vectors in the
    reference and deformed triangle frames (`e1` along the first edge `v1 - v0`,
    `n` the right-handed normal, `e2 = n x e1`). This is the per-element strain
    of GIBBON/MultiDIC-style tools.

    **Arguments:**

    - `V_ref`, `V_def`: #V by 3 vertex positions (any length unit).
    - `F`: #F by 3 vertex indices (triangles).

    **Returns:** a `StrainField` of batch shape (#F,). Use `face_to_vertex` to
    area-weight any per-face field to the vertices.

    **Checks:** shapes and dtypes always (`ValueError`). Values (finite
    vertices, face indices in `[0, #V)`, no zero-area face in either mesh: area
    `<= 1e-14 extent^2`, in the computation's precision) are checked in the same
    compiled program as the strain: on concrete inputs a failure raises a
    `ValueError` naming the offending entries; under `jax.jit`/`jax.grad`/`jax.vmap`
    it is an `equinox.error_if` (an error at run time, never silent values).

    Works eagerly and under `jax.jit`, `jax.grad` (with respect to both vertex
    arrays; finite gradients at the identity and at isotropic strain) and
    `jax.vmap` (e.g. over frames `V_def` of one template).
    """
    return run_checked(_mesh_strain_checked, V_ref, V_def, F)


def mesh_principal_strains(
    V_ref: Float[ArrayLike, "nv 3"],
    V_def: Float[ArrayLike, "nv 3"],
    F: Real[ArrayLike, "nf 3"],
) -> tuple[Float[Array, " nf"], Float[Array, " nf"]]:
    """Only the principal Green strains `(E1, E2)` per face, `E1 >= E2`.

    The same values as `mesh_strain(V_ref, V_def, F).E1` / `.E2` (same checks,
    same conventions), computed from the edge Gram matrices alone — no frames,
    directions or deformation gradient — for batch runs that need only the
    strain magnitudes (about 4x faster than the full field on CPU; see
    `benchmarks/`). Under your own `jax.jit`, selecting fields of
    `mesh_strain` gives the same saving: XLA drops unused outputs.

    **Arguments:** `V_ref`, `V_def` #V by 3; `F` #F by 3 (as `mesh_strain`).

    **Returns:** `(E1, E2)`, each (#F,), dimensionless.

    **Checks:** shapes and dtypes always (`ValueError`). Values (finite
    vertices, face indices in `[0, #V)`, no zero-area face in either mesh: area
    `<= 1e-14 extent^2`, in the computation's precision) are checked in the same
    compiled program as the strain: on concrete inputs a failure raises a
    `ValueError` naming the offending entries; under `jax.jit`/`jax.grad`/`jax.vmap`
    it is an `equinox.error_if` (an error at run time, never silent values).

    Works eagerly and under `jax.jit`, `jax.grad` and `jax.vmap`, as `mesh_strain`.
    """
    return run_checked(_mesh_principal_checked, V_ref, V_def, F)


def mesh_strain_unchecked(V_ref, V_def, F) -> StrainField:
    """Deprecated: `mesh_strain` now works under `jax.jit`/`jax.grad`/`jax.vmap` (its checks
    become `equinox.error_if` there). This alias runs `mesh_strain` and will be removed."""

    warnings.warn(
        "jaxstrain.mesh_strain_unchecked is deprecated: mesh_strain works under jax.jit, "
        "jax.grad and jax.vmap (its checks become equinox.error_if there); use mesh_strain",
        DeprecationWarning,
        stacklevel=2,
    )
    return mesh_strain(V_ref, V_def, F)
