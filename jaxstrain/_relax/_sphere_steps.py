"""Local step, filter and global step on the cubed sphere (pure, jittable).

The same mathematics as `_steps` (the square grid) with three changes: neighbours are gathers
through the grid's table (`_sphere_grid`), the unknowns are chart coordinates `y` (N, 2) with
`phi = normalize(x + B y)`, so the deformed Jacobian is taken along the chart
(`Jg = J_def(phi) T(phi)^T dphi/dy`), and the neutral directions held in the global step are the
3 rotations of the sphere (`rotation_projector`) instead of the rings' mean rotation.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

from .._surfaces._sphere import jacobian_in_frame
from .._surfaces._surface import frame_from_jacobian
from .._util.linalg import lstsq_map2, perp2, polar2, safe_sqrt, sym_eig2
from ._pcg import invert_blocks, pcg
from ._sphere_grid import (
    SphereGrid,
    chart_derivative,
    neighbours,
    rotation_projector,
    scatter_neighbours,
    to_sphere,
    with_neighbours,
)
from ._steps import Constraints, LevelConfig, Local, principal, tikhonov_mu


@dataclasses.dataclass(frozen=True)
class SphereConfig(LevelConfig):
    """Static settings of one relaxation level on the sphere (hashable)."""

    n: int
    max_iterations: int = 500
    rtol: float = 1e-6
    atol: float = 1e-12
    memory: int = 5
    restart_growth: float = 2.0
    tikhonov: float = 1e-3
    cg_rtol: float = 1e-5
    cg_max_steps: int = 200
    max_halvings: int = 12
    keep_rotation: bool = True  # hold the mean rotation of the sphere's parameters
    min_area_fraction: float = 1e-3  # of the reference grid's smallest dual-cell det
    solver: str = "linear"  # the global step: "linear" (PCG) or "gradient" (optimistix)

    periodic_s = False  # read by code shared with the square grid


class SphereGeometry(eqx.Module):
    """Reference-side data of one level: grid, points `P` (N, 3), frames `Bref` (N, 3, 2), edges
    to the neighbours in the centre's frame `X` (N, 8, 2)."""

    grid: SphereGrid
    P: jax.Array
    Bref: jax.Array
    X: jax.Array

    @property
    def w(self):
        return self.grid.w


def project_edges(B, P, g: SphereGrid):
    """Edges to the 8 neighbours in the frame `B` at each centre: (N, 8, 2)."""
    return jnp.einsum("nji,nkj->nki", B, neighbours(P, g) - P[:, None, :])


def chart_jacobian(surface, y, g: SphereGrid):
    """Points (N, 3) and Jacobians along the charts (N, 3, 2) of `surface` at `phi(y)`."""
    phi = to_sphere(y, g)
    Q, J = surface.point_and_jacobian(phi)
    return Q, jacobian_in_frame(J, phi, chart_derivative(y, g))


def sphere_geometry(reference, g: SphereGrid) -> SphereGeometry:
    P, Jf = chart_jacobian(reference, jnp.zeros(g.x.shape[:1] + (2,), g.x.dtype), g)
    Bref = frame_from_jacobian(Jf)
    return SphereGeometry(g, P, Bref, project_edges(Bref, P, g))


def sphere_local_step(geo: SphereGeometry, deformed, y) -> Local:
    """Local step and filter at `y`: the frozen data of the next global step."""
    g = geo.grid
    Q, Jg = chart_jacobian(deformed, y, g)
    Bdef = frame_from_jacobian(Jg)
    Y = project_edges(Bdef, Q, g)
    w = g.w
    F = lstsq_map2(geo.X, Y, w)
    E1, E2, a1 = principal(F)
    dir1 = jnp.einsum("nij,nj->ni", geo.Bref, a1)
    wsum = jnp.sum(w, axis=-1)
    mE1 = jnp.sum(w * neighbours(E1, g), axis=-1) / wsum
    mE2 = jnp.sum(w * neighbours(E2, g), axis=-1) / wsum
    a = jnp.einsum("nji,nkj->nki", geo.Bref, neighbours(dir1, g))
    M = jnp.einsum("nk,nki,nkj->nij", w, a, a)
    _, _, v1 = sym_eig2(M)
    v2 = perp2(v1)
    l1 = safe_sqrt(1.0 + 2.0 * mE1)[:, None, None]
    l2 = safe_sqrt(1.0 + 2.0 * mE2)[:, None, None]
    U = l1 * v1[:, :, None] * v1[:, None, :] + l2 * v2[:, :, None] * v2[:, None, :]
    R, _ = polar2(F)
    energy = jnp.mean(E1 * E1 + E2 * E2)
    variation = jnp.mean((E1 - mE1) ** 2 + (E2 - mE2) ** 2)
    return Local(Q, Jg, Bdef, F, R @ U, energy, variation)


def rows_from_points(Q, geo: SphereGeometry, Bdef, T, cons: Constraints, feat_points):
    """Edge rows (N, 8, 2) and feature rows (k, 3) of the global step's residual at points `Q`."""
    Y = project_edges(Bdef, Q, geo.grid)
    TX = jnp.einsum("nij,nkj->nki", T, geo.X)
    rows = jnp.sqrt(geo.w)[..., None] * (Y - TX)
    feat = jnp.sqrt(cons.feat_weight)[:, None] * (Q[cons.feat_index] - feat_points)
    return rows, feat


def linear_rows(d, geo: SphereGeometry, Jg, Bdef, cons: Constraints, mu):
    """The linearised operator: chart displacements (N, 2) -> (edge, feature, Tikhonov rows)."""
    z = jnp.einsum("nij,nj->ni", Jg, d)
    rows = jnp.sqrt(geo.w)[..., None] * jnp.einsum(
        "nji,nkj->nki", Bdef, neighbours(z, geo.grid) - z[:, None, :]
    )
    feat = jnp.sqrt(cons.feat_weight)[:, None] * z[cons.feat_index]
    return rows, feat, jnp.sqrt(mu) * z


def row_coefficients(geo: SphereGeometry, Jg, Bdef):
    """Per edge row (u, k) the 2x2 coefficients of `d_u` (`a`) and of `d_nbr[u,k]` (`b`), (N, 8, 2, 2)."""
    sw = jnp.sqrt(geo.w)[..., None, None]
    C = jnp.einsum("nji,njk->nik", Bdef, Jg)
    a = -sw * C[:, None]
    b = sw * jnp.einsum("nji,nkjl->nkil", Bdef, neighbours(Jg, geo.grid))
    return a, b


def normal_stencil(a, b, Jg, cons: Constraints, mu, g: SphereGrid):
    """`A^T A` as 9 blocks per point (N, 9, 2, 2): `(A^T A d)_p = N[p, 0] d_p + sum_k N[p, k+1]
    d_nbr[p,k]`. The block of `(p, q = nbr[p, k])` collects row `(p, k)` (`a^T b`) and row
    `(q, rev[p, k])` (`(a^T b)^T` read there); held unknowns get identity rows."""
    aa = jnp.einsum("...ji,...jk->...ik", a, a)
    bb = jnp.einsum("...ji,...jk->...ik", b, b)
    ab = jnp.einsum("...ji,...jk->...ik", a, b)
    JtJ = jnp.einsum("nji,njk->nik", Jg, Jg)
    diag = jnp.sum(aa, axis=1) + scatter_neighbours(bb, g) + mu * JtJ
    diag = diag.at[cons.feat_index].add(cons.feat_weight[:, None, None] * JtJ[cons.feat_index])
    valid = (g.rev >= 0)[..., None, None].astype(ab.dtype)
    back = ab[g.nbr, jnp.where(g.rev >= 0, g.rev, 0)]  # (N, 8, 2, 2): row (q, rev) of each pair
    off = ab + valid * jnp.swapaxes(back, -1, -2)
    N = jnp.concatenate([diag[:, None], off], axis=1)
    m = cons.mask
    mm = m[:, None, :, None] * with_neighbours(m, g)[:, :, None, :]
    N = N * mm
    return N.at[:, 0].add((1 - m)[:, :, None] * jnp.eye(2, dtype=N.dtype))


def stencil_apply(N, d, g: SphereGrid):
    """`(N d)_p = N[p, 0] d_p + sum_k N[p, k + 1] d_nbr[p, k]` (elementwise per slot: measured 2.2x
    faster on CPU than one einsum over the gathered (N, 9, 2) neighbours)."""
    acc = N[:, 0, :, 0] * d[:, 0:1] + N[:, 0, :, 1] * d[:, 1:2]
    for k in range(8):
        dk = d[g.nbr[:, k]]
        acc = acc + N[:, k + 1, :, 0] * dk[:, 0:1] + N[:, k + 1, :, 1] * dk[:, 1:2]
    return acc


def normal_rhs(a, b, Jg, rows0, feat0, cons: Constraints, g: SphereGrid):
    """`-A^T r0` for edge rows `rows0` (N, 8, 2) and feature rows `feat0` (k, 3), masked."""
    rhs = -jnp.einsum("nkji,nkj->ni", a, rows0) - scatter_neighbours(jnp.einsum("nkji,nkj->nki", b, rows0), g)
    sw = jnp.sqrt(cons.feat_weight)[:, None]
    gf = -jnp.einsum("kji,kj->ki", Jg[cons.feat_index], sw * feat0)
    return cons.mask * rhs.at[cons.feat_index].add(gf)


def sphere_global_step(geo: SphereGeometry, loc: Local, y, cons: Constraints, feat_points, config: SphereConfig):
    """Solve the linearised least squares for the chart displacement `d` (N, 2): block-Jacobi PCG
    on the 9-block normal equations, the 3 rotations projected out when `config.keep_rotation`.
    Returns `(d, cg_steps)`."""
    g = geo.grid
    Jg, Bdef = loc.Jg, loc.Bdef
    rows0, feat0 = rows_from_points(loc.Q, geo, Bdef, loc.T, cons, feat_points)
    a, b = row_coefficients(geo, Jg, Bdef)
    mu = tikhonov_mu(a, b, Jg, config.tikhonov)
    N = normal_stencil(a, b, Jg, cons, mu, g)
    rhs = normal_rhs(a, b, Jg, rows0, feat0, cons, g)
    project = rotation_projector(y, cons.mask, g) if config.keep_rotation else None
    d, steps, _ = pcg(
        lambda v: stencil_apply(N, v, g),
        rhs,
        invert_blocks(N[:, 0]),
        rtol=config.cg_rtol,
        max_steps=config.cg_max_steps,
        project=project,
    )
    return cons.mask * d, steps
