"""The local step, filter and global step of one relaxation iteration (pure, jittable)."""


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
from ._grid import (
    OFFSETS,
    _slice,
    _wrap_pad,
    neighbour_weights,
    neighbours,
    scatter_neighbours,
    shift,
    with_neighbours,
)
from ._pcg import dense_matrix, invert_blocks, pcg


class LevelConfig:
    """What the shared iteration (`_core.init_state`, `_core.advance`) reads of one level's
    static settings: `max_iterations`, `rtol`, `atol`, `memory`, `restart_growth`,
    `max_halvings`, `periodic_s`. `RelaxConfig` (square grid) and `SphereConfig` (cubed sphere)
    are both level configs."""


@dataclasses.dataclass(frozen=True)
class RelaxConfig(LevelConfig):
    """Static settings of one relaxation level (hashable: one compilation per distinct value)."""

    ns: int
    nt: int
    periodic_s: bool
    max_iterations: int = 200
    rtol: float = 1e-6
    atol: float = 1e-10
    memory: int = 5  # Anderson memory; 0 = plain fixed point
    restart_growth: float = 2.0  # restart Anderson when |f| grows by this factor
    tikhonov: float = 1e-4  # mu, relative to the edge rows' scale
    cg_rtol: float = 1e-5
    cg_max_steps: int = 200
    max_halvings: int = 12
    keep_ring_rotation: bool = False  # hold the mean s-shift of each boundary ring (t = 0, 1)
    min_area_fraction: float = 1e-3  # of a reference cell's area in D


class Constraints(eqx.Module):
    """Constraint data of one level. `mask` (ns, nt, 2): 1 = free unknown, 0 = held.

    Features: `feat_index` (k,) flat grid indices, `feat_st` (k, 2) target
    parameters on the deformed surface, `feat_weight` (k,).
    """

    mask: jax.Array
    feat_index: jax.Array
    feat_st: jax.Array
    feat_weight: jax.Array


def host_constraints(mask, feat_index, feat_st, feat_weight, dtype) -> Constraints:
    """`Constraints` from host arrays (the square's and the sphere's `make_constraints`)."""
    return Constraints(
        mask=device_array(mask, dtype),
        feat_index=device_array(feat_index, jnp.int32),
        feat_st=device_array(feat_st, dtype),
        feat_weight=device_array(feat_weight, dtype),
    )


class Geometry(eqx.Module):
    """Reference-side data of one level (fixed during the iteration)."""

    st: jax.Array  # (ns, nt, 2)
    P: jax.Array  # (ns, nt, 3) reference points
    Bref: jax.Array  # (ns, nt, 3, 2) reference frames
    X: jax.Array  # (ns, nt, 8, 2) reference edges in u's frame
    w: jax.Array  # (ns, nt, 8) neighbour weights


class Local(eqx.Module):
    """Deformed-side quantities at the current parameters and the frozen targets."""

    Q: jax.Array  # (ns, nt, 3)
    Jg: jax.Array  # (ns, nt, 3, 2)
    Bdef: jax.Array  # (ns, nt, 3, 2)
    F: jax.Array  # (ns, nt, 2, 2)
    T: jax.Array  # (ns, nt, 2, 2) target map R_u <U>_u
    energy: jax.Array  # () mean strain energy over the grid
    variation: jax.Array  # () mean squared deviation of E_i from the neighbour means


def geometry(reference, st, periodic_s: bool) -> Geometry:
    P, Jf = reference.point_and_jacobian(st)
    Bref = frame_from_jacobian(Jf)
    ns, nt = st.shape[:2]
    w = device_array(neighbour_weights(ns, nt, periodic_s), P.dtype)
    X = project_edges(Bref, P)
    return Geometry(st, P, Bref, X, w)


def project_edges(B, P):
    """Edges to the 8 neighbours, in the frame `B` at each centre: (ns, nt, 8, 2)."""
    return jnp.einsum("...ji,...kj->...ki", B, neighbours(P) - P[..., None, :])


def principal(F):
    """Principal Green strains and first direction of (..., 2, 2) maps: `(E1, E2, a1)`, `a1` (..., 2)."""
    C = jnp.swapaxes(F, -1, -2) @ F
    E1, E2, a1 = sym_eig2(0.5 * (C - jnp.eye(2, dtype=F.dtype)))
    return E1, E2, a1


def local_step(geo: Geometry, deformed, phi) -> Local:
    """Local step and filter at `phi`: the frozen data of the next global step."""
    Q, Jg = deformed.point_and_jacobian(deformed.wrap(phi))
    Bdef = frame_from_jacobian(Jg)
    Y = project_edges(Bdef, Q)
    F = lstsq_map2(geo.X, Y, geo.w)
    E1, E2, a1 = principal(F)
    dir1 = jnp.einsum("...ij,...j->...i", geo.Bref, a1)
    w = geo.w
    wsum = jnp.sum(w, axis=-1)
    mE1 = jnp.sum(w * neighbours(E1), axis=-1) / wsum
    mE2 = jnp.sum(w * neighbours(E2), axis=-1) / wsum
    a = jnp.einsum("...ji,...kj->...ki", geo.Bref, neighbours(dir1))
    M = jnp.einsum("...k,...ki,...kj->...ij", w, a, a)
    _, _, v1 = sym_eig2(M)
    v2 = perp2(v1)
    l1 = safe_sqrt(1.0 + 2.0 * mE1)[..., None, None]
    l2 = safe_sqrt(1.0 + 2.0 * mE2)[..., None, None]
    U = l1 * v1[..., :, None] * v1[..., None, :] + l2 * v2[..., :, None] * v2[..., None, :]
    R, _ = polar2(F)
    T = R @ U
    energy = jnp.mean(E1 * E1 + E2 * E2)
    variation = jnp.mean((E1 - mE1) ** 2 + (E2 - mE2) ** 2)
    return Local(Q, Jg, Bdef, F, T, energy, variation)


def grid_strain_field(geo: Geometry, loc: Local):
    """The `StrainField` of the local step (8-neighbour least-squares `F`)."""
    return strain_from_F(loc.F, geo.Bref, loc.Bdef)


def _relax_residual(deformed, phi, geo: Geometry, Bdef, T, cons: Constraints, feat_points):
    """Global-step residual with the targets frozen, as a function of `phi` (nonlinear in `phi`).

    Rows: `sqrt(w_uk) (B~_u^T (g(phi_v) - g(phi_u)) - T_u x_uk)` (ns, nt, 8, 2) and the
    feature rows `sqrt(weight) (g(phi_u) - g(st_target))` (k, 3). Its linearisation in
    `phi` is `_relax_linear` (without the Tikhonov rows). A Gauss–Newton or
    optimistix variant can minimise it directly.
    """
    Q = deformed(deformed.wrap(phi))
    return rows_from_points(Q, geo, Bdef, T, cons, feat_points)


def rows_from_points(Q, geo, Bdef, T, cons, feat_points):
    Y = project_edges(Bdef, Q)
    TX = jnp.einsum("...ij,...kj->...ki", T, geo.X)
    rows = jnp.sqrt(geo.w)[..., None] * (Y - TX)
    Qf = Q.reshape(-1, 3)[cons.feat_index]
    feat = jnp.sqrt(cons.feat_weight)[:, None] * (Qf - feat_points)
    return rows, feat


def _relax_linear(d, geo: Geometry, Jg, Bdef, cons: Constraints, mu):
    """The linearised operator: parameter displacements (ns, nt, 2) -> (edge rows, feature rows, Tikhonov rows)."""
    z = jnp.einsum("...ij,...j->...i", Jg, d)
    rows = jnp.sqrt(geo.w)[..., None] * jnp.einsum(
        "...ji,...kj->...ki", Bdef, neighbours(z) - z[..., None, :]
    )
    feat = jnp.sqrt(cons.feat_weight)[:, None] * z.reshape(-1, 3)[cons.feat_index]
    tik = jnp.sqrt(mu) * z
    return rows, feat, tik


def _row_coefficients(geo: Geometry, Jg, Bdef):
    """Per edge row (u, k): the 2x2 coefficients of `d_u` (`a`) and of `d_{u+k}` (`b`).

    `a_uk = -sqrt(w_uk) B~_u^T Jg_u`, `b_uk = sqrt(w_uk) B~_u^T Jg_{u+k}`; each (ns, nt, 8, 2, 2).
    """
    sw = jnp.sqrt(geo.w)[..., None, None]
    C = jnp.einsum("...ji,...jk->...ik", Bdef, Jg)  # (ns, nt, 2, 2)
    a = -sw * C[:, :, None]
    b = sw * jnp.einsum("...ji,...kjl->...kil", Bdef, neighbours(Jg))
    return a, b


def normal_stencil(a, b, Jg, cons: Constraints, mu):
    """The normal matrix `A^T A` of `_relax_linear` as a 9-point stencil of 2x2 blocks.

    **Returns:** `N` (ns, nt, 9, 2, 2): `(A^T A d)_p = sum_o N[p, o] d_{p + OFFSETS9[o]}`,
    with `OFFSETS9 = [(0, 0)] + OFFSETS`. Masked (held) unknowns get identity rows; `a`, `b` from `_row_coefficients`.
    """
    aa = jnp.einsum("...ji,...jk->...ik", a, a)
    bb = jnp.einsum("...ji,...jk->...ik", b, b)
    ab = jnp.einsum("...ji,...jk->...ik", a, b)  # row (u,k): block (u, u+k)
    JtJ = jnp.einsum("...ji,...jk->...ik", Jg, Jg)
    ns, nt = Jg.shape[:2]
    diag = jnp.sum(aa, axis=2) + scatter_neighbours(bb) + mu * JtJ
    fw = cons.feat_weight[:, None, None] * JtJ.reshape(ns * nt, 2, 2)[cons.feat_index]
    diag = diag.reshape(ns * nt, 2, 2).at[cons.feat_index].add(fw).reshape(ns, nt, 2, 2)
    off = []
    for k, (di, dj) in enumerate(OFFSETS):
        # block (p, p + o) with o = OFFSETS[k]: from row (p, k) as a^T b, and from row
        # (p + o, k') with OFFSETS[k'] = -o as b^T a, read at u = p + o
        kk = _OPPOSITE[k]
        ba = jnp.swapaxes(ab[:, :, kk], -1, -2)
        off.append(ab[:, :, k] + shift(ba, int(di), int(dj)))
    N = jnp.stack([diag] + off, axis=2)
    m = cons.mask
    mm = m[..., None, :, None] * _shift9(m)[..., None, :]  # (ns, nt, 9, 2, 2)
    N = N * mm
    eye = jnp.eye(2, dtype=N.dtype)
    return N.at[:, :, 0].add((1 - m)[..., :, None] * eye)


def _shift9(x):
    """(ns, nt, ...) -> (ns, nt, 9, ...): the value at p + OFFSETS9[o]."""
    return with_neighbours(x)


_OPPOSITE = [int(np.flatnonzero((OFFSETS == -o).all(axis=1))[0]) for o in OFFSETS]


def stencil_apply(N, d):
    """`(N d)_p = sum_o N[p, o] d_{p + OFFSETS9[o]}`."""
    p = _wrap_pad(d)
    ns, nt = d.shape[:2]
    acc = N[:, :, 0, :, 0] * d[..., 0:1] + N[:, :, 0, :, 1] * d[..., 1:2]
    for k, (di, dj) in enumerate(OFFSETS):
        dk = _slice(p, int(di), int(dj), ns, nt)
        acc = acc + N[:, :, k + 1, :, 0] * dk[..., 0:1] + N[:, :, k + 1, :, 1] * dk[..., 1:2]
    return acc


def normal_rhs(a, b, Jg, rows0, feat0, cons: Constraints):
    """`-A^T r0` for the edge rows `rows0` (ns, nt, 8, 2) and feature rows `feat0` (k, 3), masked."""
    g = -jnp.einsum("...kji,...kj->...i", a, rows0) - scatter_neighbours(
        jnp.einsum("...kji,...kj->...ki", b, rows0)
    )
    ns, nt = Jg.shape[:2]
    sw = jnp.sqrt(cons.feat_weight)[:, None]
    gf = -jnp.einsum("kji,kj->ki", Jg.reshape(ns * nt, 3, 2)[cons.feat_index], sw * feat0)
    g = g.reshape(ns * nt, 2).at[cons.feat_index].add(gf).reshape(ns, nt, 2)
    return cons.mask * g


def tikhonov_mu(a, b, Jg, tikhonov):
    """`mu` = `tikhonov` times the mean diagonal of the edge normal matrix over that of `Jg^T Jg`."""
    edge = jnp.sum(a * a) + jnp.sum(b * b)
    return tikhonov * edge / jnp.sum(Jg * Jg)


def global_step(geo: Geometry, loc: Local, cons: Constraints, feat_points, config: RelaxConfig):
    """Solve the linearised least-squares problem for the displacement `d` (ns, nt, 2).

    Assembles the normal matrix as a 9-point stencil of 2x2 blocks and solves it by
    block-Jacobi PCG. Returns `(d, cg_steps)`.
    """
    Jg, Bdef = loc.Jg, loc.Bdef
    rows0, feat0 = rows_from_points(loc.Q, geo, Bdef, loc.T, cons, feat_points)
    a, b = _row_coefficients(geo, Jg, Bdef)
    mu = tikhonov_mu(a, b, Jg, config.tikhonov)
    N = normal_stencil(a, b, Jg, cons, mu)
    rhs = normal_rhs(a, b, Jg, rows0, feat0, cons)
    Minv = invert_blocks(N[:, :, 0])
    project = ring_projector(cons.mask) if config.keep_ring_rotation else None
    d, steps, _ = pcg(
        lambda x: stencil_apply(N, x),
        rhs,
        Minv,
        rtol=config.cg_rtol,
        max_steps=config.cg_max_steps,
        project=project,
    )
    return cons.mask * d, steps


def ring_projector(mask):
    """Orthogonal projector onto `{d : held unknowns 0, mean s-shift of the free points of each
    boundary ring (t = 0 and t = 1) 0}`: sliding rings redistribute but keep their mean rotation."""

    def project(d):
        d = mask * d
        for j in (0, -1):
            f = mask[:, j, 0]
            m = jnp.sum(f * d[:, j, 0]) / jnp.maximum(jnp.sum(f), 1.0)
            d = d.at[:, j, 0].add(-f * m)
        return d

    return project


def dense_global_step(geo: Geometry, loc: Local, cons: Constraints, feat_points, mu):
    """Reference global step for small grids: dense `numpy.linalg.lstsq` of `_relax_linear`.

    Held unknowns are removed as columns. Returns `d` (ns, nt, 2) as NumPy.
    """
    Jg, Bdef = loc.Jg, loc.Bdef
    rows0, feat0 = rows_from_points(loc.Q, geo, Bdef, loc.T, cons, feat_points)
    A = np.asarray(dense_matrix(lambda d: _relax_linear(d, geo, Jg, Bdef, cons, mu), geo.st.shape, geo.st.dtype))
    r0 = np.concatenate([np.ravel(rows0), np.ravel(feat0), np.zeros(geo.P.size)])
    free = np.asarray(cons.mask).ravel() > 0
    sol = np.linalg.lstsq(A[:, free], -r0, rcond=None)[0]
    d = np.zeros(free.shape)
    d[free] = sol
    return d.reshape(geo.st.shape)
