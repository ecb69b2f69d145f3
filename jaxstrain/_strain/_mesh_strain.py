"""Per-face strain between two meshes with the same connectivity."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Real

from .._mesh._checks import check_mesh
from .._util.chunks import map_chunked
from .._util.linalg import half_angle, normalize, safe_sqrt
from ._field import StrainField, strain_from_F


def _face_frames(V, F):
    """Edge vectors (#F, 3, 2) and orthonormal frames (#F, 3, 2) of each triangle."""
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    edges = jnp.stack([v1 - v0, v2 - v0], axis=-1)
    t1 = normalize(edges[..., 0])
    n = normalize(jnp.cross(edges[..., 0], edges[..., 1]))
    t2 = jnp.cross(n, t1)
    return edges, jnp.stack([t1, t2], axis=-1)


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(a):
    n = safe_sqrt(_dot(a, a))
    n = jnp.where(n > 0, n, 1.0)
    return tuple(x / n for x in a)


def _triangle_frame(V, F):
    """Component-wise frame of each triangle and its edges in that frame.

    Returns `(e1, e2, x00, x01, x11)`: `e1 = unit(v1 - v0)`, `e2 = n x e1` as
    triples of (#F,) arrays, and the edge matrix `[[x00, x01], [0, x11]]`
    (columns: `v1 - v0`, `v2 - v0` in the frame; upper triangular by construction).
    """
    VT = V.T
    p = [[VT[i][F[:, k]] for i in range(3)] for k in range(3)]
    u = tuple(p[1][i] - p[0][i] for i in range(3))
    w = tuple(p[2][i] - p[0][i] for i in range(3))
    e1 = _unit(u)
    n = _unit(_cross(u, w))
    e2 = _cross(n, e1)
    return e1, e2, _dot(e1, u), _dot(e1, w), _dot(e2, w)


def _edge_green(V_ref, V_def, F):
    """Green strain of each face in its reference frame, from edge Gram matrices.

    With `u, w` the reference edges `v1 - v0, v2 - v0` and `U, W` the deformed
    ones, `D = [[U.U - u.u, U.W - u.w], [., W.W - w.w]]` is `2 X^T E X` for the
    reference edge matrix `X = L^T` (Cholesky of the reference Gram matrix,
    i.e. the edges in the frame `e1 = u/|u|`, `e2 = n x e1`). Solving for `E`
    needs no square root and no deformed frame, and `D` is formed from edge differences
    and sums, `(U - u).(U + u)` (no `1 - 1` cancellation, so small strains and
    thin triangles keep their relative precision in float32); the area term `|u x w|^2` is a sum of squares (exact for slivers).

    Returns `(E00, E01, E11)`, each (#F,).
    """
    VT, WT = V_ref.T, V_def.T
    p = [[VT[i][F[:, k]] for i in range(3)] for k in range(3)]
    q = [[WT[i][F[:, k]] for i in range(3)] for k in range(3)]
    u = [p[1][i] - p[0][i] for i in range(3)]
    w = [p[2][i] - p[0][i] for i in range(3)]
    U = [q[1][i] - q[0][i] for i in range(3)]
    W = [q[2][i] - q[0][i] for i in range(3)]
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
    def one(Fc):
        E1, E2, _ = _principal(*_edge_green(V_ref, V_def, Fc))
        return E1, E2

    return map_chunked(one, F, chunk=MESH_CHUNK)


@jax.jit
def _mesh_strain(V_ref, V_def, F):
    return map_chunked(lambda Fc: _mesh_strain_faces(V_ref, V_def, Fc), F, chunk=MESH_CHUNK)


def _mesh_strain_faces(V_ref, V_def, F):
    e1, e2, x00, x01, x11 = _triangle_frame(V_ref, F)
    f1, f2, y00, y01, y11 = _triangle_frame(V_def, F)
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
    E00, E01, E11 = _edge_green(V_ref, V_def, F)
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
    area-weight any per-face field to the vertices. Differentiable with
    respect to both vertex arrays (call `mesh_strain_unchecked` inside `jax.grad`).
    """
    return _mesh_strain(*_checked(V_ref, V_def, F))


def _checked(V_ref, V_def, F):
    V_ref_np, F_np = check_mesh(V_ref, F, "V_ref", "F")
    if np.shape(V_def) != V_ref_np.shape and np.ndim(V_def) == 2 and np.shape(V_def)[-1] == 3:
        raise ValueError(
            f"V_ref and V_def must have the same shape (same vertices), got {V_ref_np.shape} "
            f"and {np.shape(V_def)}"
        )
    check_mesh(V_def, F_np, "V_def", "F")
    dtype = jnp.result_type(float)
    return jnp.asarray(V_ref, dtype=dtype), jnp.asarray(V_def, dtype=dtype), jnp.asarray(F_np)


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
    `mesh_strain_unchecked` gives the same saving: XLA drops unused outputs.

    **Arguments:** `V_ref`, `V_def` #V by 3; `F` #F by 3 (as `mesh_strain`).

    **Returns:** `(E1, E2)`, each (#F,), dimensionless.
    """
    args = _checked(V_ref, V_def, F)
    return _mesh_principal(*args)


def mesh_strain_unchecked(V_ref, V_def, F) -> StrainField:
    """`mesh_strain` without the boundary checks: traceable, for use inside `jax.grad`/`jit`."""
    return _mesh_strain(V_ref, V_def, F)


