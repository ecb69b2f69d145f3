"""Evaluating a sphere-parameterised mesh: points, Jacobians in the canonical tangent frame.

A closed genus-0 mesh `(V, F)` with a bijective spherical map `X` (#V by 3 unit vectors) is the
surface `f(p) = sum_k lambda_k(p) V[F[face, k]]` on the sphere, where `face` is the spherical
triangle holding `p` and `lambda = mu / sum(mu)`, `mu_k = p . c_k`, are the barycentric
coordinates of the central projection of `p` onto that triangle's chord plane (`c_k` the normals
of its edge planes, stored by the locator). The map is continuous across edges. Its Jacobian along
the tangent frame `T` at `p` has the closed form

    d lambda_k / dp = (c_k - lambda_k sum_j c_j) / sum(mu),   Jf = sum_k V_k (d lambda_k / dp)^T T,

constant along rays (`f` is homogeneous of degree 0 in `p`).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._surfaces._sphere import tangent_frame
from .._surfaces._sphere_locate import build_sphere_locator, locate_sphere_flat


def check_sphere_map(X, F, nv: int, name: str = "uv") -> np.ndarray:
    """Validate a user-supplied spherical map `X` (#V by 3 unit vectors, bijective: no flipped
    triangle, and the triangles cover the sphere once)."""
    from ._closed import is_bijective, normalize_rows, sphere_orientation

    X = np.asarray(X, dtype=np.float64)
    if X.shape != (nv, 3):
        raise ValueError(f"{name} on the sphere must have shape ({nv}, 3) (unit 3-vectors), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{name} contains NaN or inf")
    dev = np.abs(np.linalg.norm(X, axis=1) - 1.0)
    if dev.max() > 1e-6:
        raise ValueError(f"{name} must hold unit 3-vectors (|x| - 1 up to {dev.max():.3g}; normalise them)")
    X = normalize_rows(X)
    if not is_bijective(X, F):
        n_flip = int(np.sum(sphere_orientation(X, F) <= 0))
        raise ValueError(
            f"{name} is not a bijective map onto the sphere: {n_flip} spherical triangles are "
            "flipped (det[x0, x1, x2] <= 0) or the triangles do not cover the sphere once"
        )
    return X


def interpolated(mesh, face, bary, inside, batch, want_point: bool):
    """`(out, corners)`: the located points' `face`, `bary`, `inside` (shaped `batch`) and, if
    `want_point`, their `point` on `mesh` (barycentric interpolation of the corners (N, 3, 3)).
    Shared by every parameter domain's evaluation."""
    c = mesh.V[mesh.F[face]]  # N, 3 (corners), 3 (xyz)
    out = {
        "face": face.reshape(batch),
        "bary": bary.reshape(batch + (3,)),
        "inside": inside.reshape(batch),
    }
    if want_point:
        b = bary.astype(c.dtype)
        pt = b[:, 0:1] * c[:, 0] + b[:, 1:2] * c[:, 1] + b[:, 2:3] * c[:, 2]
        out["point"] = pt.reshape(batch + (3,))
    return out, c


def evaluate_sphere(mesh, p, want_point: bool, want_jacobian: bool):
    """Locate unit vectors `p` (..., 3) on the sphere-parameterised `mesh`, then interpolate."""
    batch = p.shape[:-1]
    x = p.reshape(-1, 3).astype(mesh.grid.data.dtype)
    face, bary, inside = locate_sphere_flat(mesh.grid, x)
    out, c = interpolated(mesh, face, bary, inside, batch, want_point)
    if want_jacobian:
        d = mesh.grid.data  # (9, #F): rows 3k..3k+2 the edge-plane normal c_k
        C = [jnp.stack([d[3 * k + i][face] for i in range(3)], axis=-1).astype(c.dtype) for k in range(3)]
        xs = x.astype(c.dtype)
        csum = C[0] + C[1] + C[2]
        s = jnp.sum(xs * csum, axis=-1, keepdims=True)
        s = jnp.where(jnp.abs(s) > 0, s, 1.0)
        T = tangent_frame(xs)  # N, 3, 2
        b = bary.astype(c.dtype)
        J = 0.0
        for k in range(3):
            g = (C[k] - b[:, k : k + 1] * csum) / s  # d lambda_k / dp, N, 3
            gT = jnp.einsum("ni,nij->nj", g, T)  # N, 2
            J = J + c[:, k, :, None] * gT[:, None, :]
        out["jacobian"] = J.reshape(batch + (3, 2))
    return out


def turned_map(mesh, R):
    """The closed `mesh` with its spherical map turned by the orthogonal `R` (3, 3): the
    `MeshSurface` `p -> mesh(R p)`, its uv `R^T uv` and a new locator (its resolution kept). A
    reflection (`det R = -1`) also reverses every face, so that the map stays positively
    oriented (the surface's points and Jacobians are those of the turned map either way); `V`,
    `origin` and `repair` are the mesh's."""
    import equinox as eqx

    from .._util.arrays import device_array

    R = np.asarray(R, np.float64)
    X = np.asarray(mesh.uv, np.float64) @ R
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    F = np.asarray(mesh.F)
    if np.linalg.det(R) < 0:
        F = np.ascontiguousarray(F[:, ::-1])
    grid = build_sphere_locator(X, F, mesh.grid.resolution)
    fields = (device_array(X, dtype=mesh.uv.dtype), device_array(F, dtype=mesh.F.dtype), grid)
    return eqx.tree_at(lambda m: (m.uv, m.F, m.grid), mesh, fields)
