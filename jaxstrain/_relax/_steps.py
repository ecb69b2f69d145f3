"""The local step, filter and global step of one relaxation iteration (pure, jittable), written
once against the grid interface (`_domain.AbstractGrid`): the square and the strip
(`_grid.SquareGrid`, points (ns, nt)) and the cubed sphere (`_sphere_grid.SphereGrid`, points
(N,)). Arrays carry the grid's point axes first (`...` below), then the neighbour slot `k` (8)."""


from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._strain._field import strain_from_F
from .._surfaces._surface import frame_from_jacobian
from .._util.arrays import device_array
from .._util.linalg import lstsq_map2, perp2, polar2, safe_sqrt, sym_eig2
from ._pcg import dense_matrix, invert_blocks, pcg


@dataclasses.dataclass(frozen=True)
class RelaxConfig:
    """Static settings of one relaxation level, the same on every domain (hashable: one
    compilation per distinct value). The defaults are `relax`'s."""

    max_iterations: int = 500
    rtol: float = 1e-6
    atol: float = 1e-12
    memory: int = 5  # Anderson memory; 0 = plain fixed point
    restart_growth: float = 2.0  # restart Anderson when |f| grows by this factor
    tikhonov: float = 1e-3  # mu, relative to the edge rows' scale
    cg_rtol: float = 1e-5
    cg_max_steps: int = 200
    max_halvings: int = 12
    # hold the neutral rotation in every global step (`grid.neutral_projector`): on the strip the
    # mean s-shift of each boundary ring (t = 0, 1), on the sphere its 3 rotations
    hold_rotation: bool = False
    min_area_fraction: float = 1e-3  # the fold floor, of a reference cell (`grid.floor`)
    solver: str = "linear"  # the global step: "linear" (PCG) or "gradient" (optimistix)


class Constraints(eqx.Module):
    """Constraint data of one level. `mask` (..., 2): 1 = free unknown, 0 = held.

    Features: `feat_index` (k,) flat grid indices, `feat_st` (k, d) target parameters on the
    deformed surface (D points on the square and strip, unit vectors on the sphere),
    `feat_weight` (k,).
    """

    mask: jax.Array
    feat_index: jax.Array
    feat_st: jax.Array
    feat_weight: jax.Array


def host_constraints(mask, feat_index, feat_st, feat_weight, dtype) -> Constraints:
    """`Constraints` from host arrays (every domain's `make_constraints`)."""
    return Constraints(
        mask=device_array(mask, dtype),
        feat_index=device_array(feat_index, jnp.int32),
        feat_st=device_array(feat_st, dtype),
        feat_weight=device_array(feat_weight, dtype),
    )


class Geometry(eqx.Module):
    """Reference-side data of one level (fixed during the iteration): the grid, reference points
    `P` (..., 3), frames `Bref` (..., 3, 2), edges to the neighbours in the centre's frame `X`
    (..., 8, 2) and neighbour weights `w` (..., 8)."""

    grid: object
    P: jax.Array
    Bref: jax.Array
    X: jax.Array
    w: jax.Array

    @property
    def st(self):
        return self.grid.st(self.P.dtype)


class Local(eqx.Module):
    """Deformed-side quantities at the current parameters and the frozen targets."""

    Q: jax.Array  # (..., 3)
    Jg: jax.Array  # (..., 3, 2)
    Bdef: jax.Array  # (..., 3, 2)
    F: jax.Array  # (..., 2, 2)
    T: jax.Array  # (..., 2, 2) target map R_u <U>_u
    energy: jax.Array  # () mean strain energy over the grid
    variation: jax.Array  # () mean squared deviation of E_i from the neighbour means


def geometry(reference, grid) -> Geometry:
    """The reference side of one level on `grid`, at the identity map."""
    P, Jf = grid.evaluate(reference, grid.identity())
    Bref = frame_from_jacobian(Jf)
    return Geometry(grid, P, Bref, project_edges(grid, Bref, P), grid.weights(P.dtype))


def project_edges(grid, B, P):
    """Edges to the 8 neighbours, in the frame `B` at each centre: (..., 8, 2)."""
    return jnp.einsum("...ji,...kj->...ki", B, grid.neighbours(P) - P[..., None, :])


def principal(F):
    """Principal Green strains and first direction of (..., 2, 2) maps: `(E1, E2, a1)`, `a1` (..., 2)."""
    C = jnp.swapaxes(F, -1, -2) @ F
    E1, E2, a1 = sym_eig2(0.5 * (C - jnp.eye(2, dtype=F.dtype)))
    return E1, E2, a1


def local_step(geo: Geometry, deformed, phi) -> Local:
    """Local step and filter at `phi`: the frozen data of the next global step."""
    grid, w = geo.grid, geo.w
    Q, Jg = grid.evaluate(deformed, phi)
    Bdef = frame_from_jacobian(Jg)
    F = lstsq_map2(geo.X, project_edges(grid, Bdef, Q), w)
    E1, E2, a1 = principal(F)
    dir1 = jnp.einsum("...ij,...j->...i", geo.Bref, a1)
    wsum = jnp.sum(w, axis=-1)
    mE1 = jnp.sum(w * grid.neighbours(E1), axis=-1) / wsum
    mE2 = jnp.sum(w * grid.neighbours(E2), axis=-1) / wsum
    a = jnp.einsum("...ji,...kj->...ki", geo.Bref, grid.neighbours(dir1))
    M = jnp.einsum("...k,...ki,...kj->...ij", w, a, a)
    _, _, v1 = sym_eig2(M)
    v2 = perp2(v1)
    l1 = safe_sqrt(1.0 + 2.0 * mE1)[..., None, None]
    l2 = safe_sqrt(1.0 + 2.0 * mE2)[..., None, None]
    U = l1 * v1[..., :, None] * v1[..., None, :] + l2 * v2[..., :, None] * v2[..., None, :]
    R, _ = polar2(F)
    energy = jnp.mean(E1 * E1 + E2 * E2)
    variation = jnp.mean((E1 - mE1) ** 2 + (E2 - mE2) ** 2)
    return Local(Q, Jg, Bdef, F, R @ U, energy, variation)


def grid_strain_field(geo: Geometry, loc: Local):
    """The `StrainField` of the local step (8-neighbour least-squares `F`)."""
    return strain_from_F(loc.F, geo.Bref, loc.Bdef)


def _relax_residual(deformed, phi, geo: Geometry, Bdef, T, cons: Constraints, feat_points):
    """Global-step residual with the targets frozen, as a function of `phi` (nonlinear in `phi`).

    Rows: `sqrt(w_uk) (B~_u^T (g(phi_v) - g(phi_u)) - T_u x_uk)` (..., 8, 2) and the feature
    rows `sqrt(weight) (g(phi_u) - g(st_target))` (k, 3). Its linearisation in `phi` is
    `_relax_linear` (without the Tikhonov rows).
    """
    return rows_from_points(geo.grid.points(deformed, phi), geo, Bdef, T, cons, feat_points)


def rows_from_points(Q, geo: Geometry, Bdef, T, cons: Constraints, feat_points):
    """Edge rows (..., 8, 2) and feature rows (k, 3) of the global step's residual at points `Q`."""
    Y = project_edges(geo.grid, Bdef, Q)
    TX = jnp.einsum("...ij,...kj->...ki", T, geo.X)
    rows = jnp.sqrt(geo.w)[..., None] * (Y - TX)
    Qf = Q.reshape(-1, 3)[cons.feat_index]
    feat = jnp.sqrt(cons.feat_weight)[:, None] * (Qf - feat_points)
    return rows, feat


def _relax_linear(d, geo: Geometry, Jg, Bdef, cons: Constraints, mu):
    """The linearised operator: displacements (..., 2) -> (edge rows, feature rows, Tikhonov rows)."""
    z = jnp.einsum("...ij,...j->...i", Jg, d)
    rows = jnp.sqrt(geo.w)[..., None] * jnp.einsum(
        "...ji,...kj->...ki", Bdef, geo.grid.neighbours(z) - z[..., None, :]
    )
    feat = jnp.sqrt(cons.feat_weight)[:, None] * z.reshape(-1, 3)[cons.feat_index]
    return rows, feat, jnp.sqrt(mu) * z


def _row_coefficients(geo: Geometry, Jg, Bdef):
    """Per edge row (u, k): the 2x2 coefficients of `d_u` (`a`) and of `d_{u+k}` (`b`).

    `a_uk = -sqrt(w_uk) B~_u^T Jg_u`, `b_uk = sqrt(w_uk) B~_u^T Jg_{u+k}`; each (..., 8, 2, 2).
    """
    sw = jnp.sqrt(geo.w)[..., None, None]
    C = jnp.einsum("...ji,...jk->...ik", Bdef, Jg)  # (..., 2, 2)
    a = -sw * C[..., None, :, :]
    b = sw * jnp.einsum("...ji,...kjl->...kil", Bdef, geo.grid.neighbours(Jg))
    return a, b


def _at_features(x, cons: Constraints, values):
    """`x` (..., 2, 2) with `values` (k, 2, 2) added at the feature points."""
    return x.reshape((-1,) + x.shape[-2:]).at[cons.feat_index].add(values).reshape(x.shape)


def normal_stencil(grid, a, b, Jg, cons: Constraints, mu):
    """The normal matrix `A^T A` of `_relax_linear` as 9 blocks of 2x2 per point.

    **Returns:** `N` (..., 9, 2, 2): `(A^T A d)_p = N[p, 0] d_p + sum_k N[p, k+1] d_{nbr(p, k)}`.
    The block of `(p, q = nbr(p, k))` collects row `(p, k)` (`a^T b`) and the row of `q` whose
    neighbour is `p` (`(a^T b)^T` read there: `grid.reverse_blocks`). Held unknowns get identity
    rows; `a`, `b` from `_row_coefficients`.
    """
    aa = jnp.einsum("...ji,...jk->...ik", a, a)
    bb = jnp.einsum("...ji,...jk->...ik", b, b)
    ab = jnp.einsum("...ji,...jk->...ik", a, b)
    JtJ = jnp.einsum("...ji,...jk->...ik", Jg, Jg)
    diag = jnp.sum(aa, axis=-3) + grid.scatter_neighbours(bb) + mu * JtJ
    fw = cons.feat_weight[:, None, None] * JtJ.reshape((-1, 2, 2))[cons.feat_index]
    diag = _at_features(diag, cons, fw)
    N = jnp.concatenate([diag[..., None, :, :], ab + grid.reverse_blocks(ab)], axis=-3)
    m = cons.mask
    N = N * (m[..., None, :, None] * grid.with_neighbours(m)[..., None, :])
    eye = jnp.eye(2, dtype=N.dtype)
    return N.at[..., 0, :, :].add((1 - m)[..., :, None] * eye)


def normal_rhs(grid, a, b, Jg, rows0, feat0, cons: Constraints):
    """`-A^T r0` for the edge rows `rows0` (..., 8, 2) and feature rows `feat0` (k, 3), masked."""
    g = -jnp.einsum("...kji,...kj->...i", a, rows0) - grid.scatter_neighbours(
        jnp.einsum("...kji,...kj->...ki", b, rows0)
    )
    sw = jnp.sqrt(cons.feat_weight)[:, None]
    gf = -jnp.einsum("kji,kj->ki", Jg.reshape((-1, 3, 2))[cons.feat_index], sw * feat0)
    g = g.reshape(-1, 2).at[cons.feat_index].add(gf).reshape(g.shape)
    return cons.mask * g


def tikhonov_mu(a, b, Jg, tikhonov):
    """`mu` = `tikhonov` times the mean diagonal of the edge normal matrix over that of `Jg^T Jg`."""
    edge = jnp.sum(a * a) + jnp.sum(b * b)
    return tikhonov * edge / jnp.sum(Jg * Jg)


def constraint_projector(grid, phi, cons: Constraints, config: RelaxConfig):
    """The projector onto the free unknowns with the neutral rotation held, where `config` holds
    it (`None` otherwise, or where the domain has none)."""
    return grid.neutral_projector(phi, cons.mask) if config.hold_rotation else None


def global_step(geo: Geometry, loc: Local, phi, cons: Constraints, feat_points, config: RelaxConfig):
    """Solve the linearised least-squares problem for the displacement `d` (..., 2).

    Assembles the normal matrix as 9 blocks of 2x2 per point and solves it by block-Jacobi PCG
    (the neutral rotation projected out when `config.hold_rotation`). Returns `(d, cg_steps)`.
    """
    grid, Jg, Bdef = geo.grid, loc.Jg, loc.Bdef
    rows0, feat0 = rows_from_points(loc.Q, geo, Bdef, loc.T, cons, feat_points)
    a, b = _row_coefficients(geo, Jg, Bdef)
    mu = tikhonov_mu(a, b, Jg, config.tikhonov)
    N = normal_stencil(grid, a, b, Jg, cons, mu)
    rhs = normal_rhs(grid, a, b, Jg, rows0, feat0, cons)
    d, steps, _ = pcg(
        lambda x: grid.stencil_apply(N, x),
        rhs,
        invert_blocks(N[..., 0, :, :]),
        rtol=config.cg_rtol,
        max_steps=config.cg_max_steps,
        project=constraint_projector(grid, phi, cons, config),
    )
    return cons.mask * d, steps


def dense_global_step(geo: Geometry, loc: Local, cons: Constraints, feat_points, mu):
    """Reference global step for small grids: dense `numpy.linalg.lstsq` of `_relax_linear`.

    Held unknowns are removed as columns. Returns `d` (..., 2) as NumPy.
    """
    Jg, Bdef = loc.Jg, loc.Bdef
    rows0, feat0 = rows_from_points(loc.Q, geo, Bdef, loc.T, cons, feat_points)
    shape = cons.mask.shape
    A = np.asarray(dense_matrix(lambda d: _relax_linear(d, geo, Jg, Bdef, cons, mu), shape, geo.P.dtype))
    r0 = np.concatenate([np.ravel(rows0), np.ravel(feat0), np.zeros(geo.P.size)])
    free = np.asarray(cons.mask).ravel() > 0
    sol = np.linalg.lstsq(A[:, free], -r0, rcond=None)[0]
    d = np.zeros(free.shape)
    d[free] = sol
    return d.reshape(shape)
