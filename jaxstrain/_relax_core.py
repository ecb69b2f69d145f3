"""The pure, jittable pieces of strain relaxation (paper §5, ALGORITHM.md §3).

Everything here works on fixed-shape arrays and takes the surfaces as pytree
arguments, so one relaxation level is a single `lax.while_loop` that `jax.jit`
compiles once per static configuration and that `jax.vmap` can batch over
surface pairs of identical structure.

Per iteration, at the current parameters `phi` (ns, nt, 2) on the deformed surface:

1. local step: `F_u` = least-squares 2x2 map of the 8 neighbour edges, projected
   onto the reference frame at `u` and onto the deformed frame at `u`
   (`x_uk = B_u^T (f_v - f_u)`, `y_uk = B~_u^T (g_v - g_u)`); `R_u` its polar rotation;
2. filter: `<E_i>_u` = mean over the neighbours; `<a_1>_u` = PCA of the neighbours'
   3D first principal directions projected into `u`'s reference frame;
   `<U>_u = sum_i sqrt(1 + 2 <E_i>) a_i a_i^T`; target map `T_u = R_u <U>_u`;
3. global step: least squares in parameter displacements `d` of the residual
   `r_uk = y_uk(phi + d) - T_u x_uk`, linearised `g(phi + d) ~ g(phi) + Jg d`,
   with hard constraints (masked unknowns), feature rows and a small Tikhonov term
   `mu |Jg d|^2`, solved by block-Jacobi PCG on the normal equations;
4. step `phi + alpha d`, alpha halved until no cell of the grid in D is inverted.

The same edge measure in steps 1 and 3 makes the identity map an exact fixed point.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import _anderson as anderson
from ._field import strain_from_F
from ._grid import (
    OFFSETS,
    _slice,
    _wrap_pad,
    cell_areas,
    grid_ok,
    neighbour_weights,
    neighbours,
    scatter_neighbours,
    shift,
    with_neighbours,
)
from ._linalg import lstsq_map2, perp2, polar2, safe_sqrt, sym_eig2
from ._solve import dense_matrix, invert_blocks, pcg
from ._surface import frame_from_jacobian

# result codes of one level
SUCCESS = 0
MAX_ITERATIONS = 1
STALLED = 2  # no step without a fold could be found
NONFINITE = 3
STAGNATED = 4  # accepted: the strain variation stopped improving; the least-variation map
DIVERGED = 5  # the strain variation grew far above its best: the iteration is not a descent
ACCEPTED = (SUCCESS, STAGNATED)


def combine_codes(first, second, xp=jnp):
    """Result of two stages (levels, directions): the first failure, else STAGNATED if either
    stagnated, else SUCCESS. `xp` is `jnp` (traced) or `numpy`."""
    ok1 = (first == SUCCESS) | (first == STAGNATED)
    ok2 = (second == SUCCESS) | (second == STAGNATED)
    return xp.where(ok1, xp.where(ok2, xp.maximum(first, second), second), first)

STAGNATION_PATIENCE = 60  # iterations without ...
STAGNATION_GAIN = 1e-3  # ... a 0.1% improvement of the best strain variation: converged
# Divergence: the strain variation above DIVERGENCE_FACTOR times its best and above its start.
# Converging runs stay below 1.4x their best (measured: paper cylinder 1.19, Fig. 8 1.11, bent
# and twisted tube 1.38, outflow tract 1.05); a grid that does not resolve the surface (the heart
# frames' two-valve strip: 3 of 160 cells hold half the area) passes 3x within ~8 iterations and
# then folds, and large real deformations on a sound grid (heart end-diastole -> end-systole)
# halve the variation in 2-3 iterations and then drift up. No step length helps (the fixed-point
# direction raises the variation for every alpha), so stop and return the least-variation map:
# STAGNATED (accepted, as the stagnation stop would) when the variation had improved on its
# start by STAGNATION_GAIN, else DIVERGED.
DIVERGENCE_FACTOR = 3.0
# ... and above this absolute level (an RMS deviation of 1e-3 in E1, E2 from the neighbour means):
# below it the variation is rounding noise of an already uniform strain (measured: a uniformly
# stretched mesh tube, float64, starts at 7.5e-10 and reads 9.7e-9 one iteration later)
DIVERGENCE_FLOOR = 1e-6
RESULT_MESSAGES = {
    SUCCESS: "converged",
    MAX_ITERATIONS: "the maximum number of iterations was reached before the energy settled",
    STALLED: "no step without a fold-over could be found (step halved to nothing); the map "
    "with the least strain variation is returned",
    NONFINITE: "the strain energy became NaN or inf; the map with the least strain variation "
    "is returned",
    STAGNATED: "converged: the strain variation stopped improving (no 0.1% gain in 60 "
    "iterations, or it grew back to 3x its best); the map with the least variation is returned "
    "(not an exact fixed point)",
    DIVERGED: "diverged: the strain variation grew to 3x its start without improving on it "
    "(the iteration is not a descent; typically the grid does not resolve the surfaces: check "
    "that no few cells of the parameter domain hold most of the area); the start map is returned",
}


@dataclasses.dataclass(frozen=True)
class RelaxConfig:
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
    w = jnp.asarray(neighbour_weights(ns, nt, periodic_s), P.dtype)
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
    return _rows_from_points(Q, geo, Bdef, T, cons, feat_points)


def _rows_from_points(Q, geo, Bdef, T, cons, feat_points):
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
    rows0, feat0 = _rows_from_points(loc.Q, geo, Bdef, loc.T, cons, feat_points)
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
    rows0, feat0 = _rows_from_points(loc.Q, geo, Bdef, loc.T, cons, feat_points)
    A = np.asarray(dense_matrix(lambda d: _relax_linear(d, geo, Jg, Bdef, cons, mu), geo.st.shape, geo.st.dtype))
    r0 = np.concatenate([np.ravel(rows0), np.ravel(feat0), np.zeros(geo.P.size)])
    free = np.asarray(cons.mask).ravel() > 0
    sol = np.linalg.lstsq(A[:, free], -r0, rcond=None)[0]
    d = np.zeros(free.shape)
    d[free] = sol
    return d.reshape(geo.st.shape)


class State(eqx.Module):
    phi: jax.Array
    mem: anderson.AndersonMemory
    x_prev: jax.Array
    f_prev: jax.Array
    fnorm_prev: jax.Array
    energy_prev: jax.Array
    k: jax.Array
    done: jax.Array
    code: jax.Array
    hist_energy: jax.Array
    hist_variation: jax.Array
    cg_steps: jax.Array
    halvings: jax.Array
    best_variation: jax.Array
    since_best: jax.Array
    best_phi: jax.Array


def init_state(phi0, config: RelaxConfig) -> State:
    dtype = phi0.dtype
    nanv = jnp.full((config.max_iterations,), jnp.nan, dtype)
    return State(
        phi=phi0,
        mem=anderson.empty(config.memory, phi0),
        x_prev=phi0,
        f_prev=jnp.zeros_like(phi0),
        fnorm_prev=jnp.asarray(jnp.inf, dtype),
        energy_prev=jnp.asarray(jnp.inf, dtype),
        k=jnp.asarray(0),
        done=jnp.asarray(False),
        code=jnp.asarray(MAX_ITERATIONS),
        hist_energy=nanv,
        hist_variation=nanv,
        cg_steps=jnp.asarray(0),
        halvings=jnp.asarray(0),
        best_variation=jnp.asarray(jnp.inf, dtype),
        since_best=jnp.asarray(0),
        best_phi=phi0,
    )


def _safe_step(phi, d, periodic_s, min_area, max_halvings):
    """`phi + alpha d` with alpha halved until the grid is fold-free and in D. Returns (phi_new, n_halvings, ok)."""

    def cond(c):
        alpha, n, ok = c
        return (~ok) & (n < max_halvings)

    def body(c):
        alpha, n, _ = c
        alpha = 0.5 * alpha
        return alpha, n + 1, grid_ok(phi + alpha * d, periodic_s, min_area)

    one = jnp.asarray(1.0, phi.dtype)
    alpha, n, ok = lax.while_loop(cond, body, (one, jnp.asarray(0), grid_ok(phi + d, periodic_s, min_area)))
    alpha = jnp.where(ok, alpha, 0.0)
    return phi + alpha * d, n, ok


def iterate(state: State, geo: Geometry, deformed, cons: Constraints, feat_points, min_area, config: RelaxConfig):
    """One relaxation iteration (local step, filter, global step, accelerated and fold-checked update)."""
    phi, min_area, loc, converged, finite = measure(state, geo, deformed, min_area, config)
    d, cg_steps = global_step(geo, loc, cons, feat_points, config)
    return advance(state, phi, d, loc, converged, finite, min_area, cg_steps, config)


def measure(state: State, geo: Geometry, deformed, min_area, config: RelaxConfig):
    """Local step at the current map and the stopping test: `(phi, min_area, loc, converged, finite)`."""
    phi = state.phi
    # a step may not shrink any cell below half the current smallest one (nor below the floor)
    min_area = jnp.minimum(min_area, 0.5 * jnp.min(cell_areas(phi, config.periodic_s)))
    loc = local_step(geo, deformed, phi)
    E = loc.energy
    dE = jnp.abs(E - state.energy_prev)
    converged = (state.k > 0) & (dE <= config.atol + config.rtol * jnp.abs(E))
    return phi, min_area, loc, converged, jnp.isfinite(E)


def advance(state: State, phi, f, loc, converged, finite, min_area, cg_steps, config: RelaxConfig):
    """Take the fixed-point step `f` (the global step's displacement): Anderson-accelerated,
    fold-checked with halving, and record history. Shared by every global-step solver.

    Stops on: the energy settled (SUCCESS); no 0.1% gain of the best strain variation in
    STAGNATION_PATIENCE iterations, or the variation back above DIVERGENCE_FACTOR times its best
    after a gain (STAGNATED); NaN (NONFINITE); the variation above DIVERGENCE_FACTOR times its
    start without any gain (DIVERGED); no fold-free step (STALLED). Every stop but SUCCESS (and
    MAX_ITERATIONS) returns the map with the least variation seen."""
    E = loc.energy
    k = state.k
    fnorm = jnp.sqrt(jnp.sum(f * f))
    d = f

    mem = state.mem
    if config.memory > 0:
        have_prev = k > 0
        grew = fnorm > config.restart_growth * state.fnorm_prev
        mem_pushed = anderson.push(mem, phi - state.x_prev, f - state.f_prev)
        mem = jax.tree_util.tree_map(
            lambda a, b: jnp.where(have_prev, a, b), mem_pushed, mem
        )
        mem = jax.tree_util.tree_map(lambda a, b: jnp.where(grew, a, b), anderson.restart(mem), mem)
        cand = anderson.step(mem, phi, f)
        cand_ok = grid_ok(cand, config.periodic_s, min_area)
        plain, n_half, plain_ok = _safe_step(phi, d, config.periodic_s, min_area, config.max_halvings)
        new_phi = jnp.where(cand_ok, cand, plain)
        mem = jax.tree_util.tree_map(lambda a, b: jnp.where(cand_ok, a, b), mem, anderson.restart(mem))
        step_ok = cand_ok | plain_ok
        n_half = jnp.where(cand_ok, 0, n_half)
    else:
        new_phi, n_half, step_ok = _safe_step(phi, d, config.periodic_s, min_area, config.max_halvings)

    # Also converged: the fixed-point step at rounding level (RMS below 4 eps in parameter
    # units) while the energy has settled to 100 rtol. In float32 the energy can keep
    # drifting by ~5e-5 relative per iteration there, so the energy test alone may never
    # fire, and the extra iterations only accumulate rounding (measured: a solve then broke
    # down and threw the map away). A small step alone is no test: slow contraction.
    small = fnorm <= 4 * jnp.finfo(f.dtype).eps * np.sqrt(f.size)
    settled = jnp.abs(E - state.energy_prev) <= config.atol + 100 * config.rtol * jnp.abs(E)
    converged = converged | (small & settled)
    # Stagnation: the strain variation (what the relaxation reduces) has not improved by
    # STAGNATION_GAIN on its best in STAGNATION_PATIENCE iterations. Hard cases (tapering or
    # bent tubes) otherwise drift for hundreds of iterations along near-neutral directions
    # with the energy wandering by a few percent and no further gain in uniformity.
    improved = loc.variation < (1.0 - STAGNATION_GAIN) * state.best_variation
    best_variation = jnp.where(improved, loc.variation, state.best_variation)
    since_best = jnp.where(improved, 0, state.since_best + 1)
    best_phi = jnp.where(improved, phi, state.best_phi)
    # (NaN at k = 0: the comparisons are False)
    start = state.hist_variation[0]
    blown = (
        (loc.variation > DIVERGENCE_FACTOR * state.best_variation)
        & (loc.variation > start)
        & (loc.variation > DIVERGENCE_FLOOR)
        & ~converged
    )
    gained = state.best_variation < (1.0 - STAGNATION_GAIN) * start
    stagnated = ((since_best >= STAGNATION_PATIENCE) | (blown & gained)) & ~converged
    diverged = blown & ~gained
    stop = converged | stagnated | ~finite | ~step_ok | diverged
    code = jnp.where(
        converged,
        SUCCESS,
        jnp.where(
            stagnated,
            STAGNATED,
            jnp.where(
                ~finite,
                NONFINITE,
                jnp.where(diverged, DIVERGED, jnp.where(~step_ok, STALLED, MAX_ITERATIONS)),
            ),
        ),
    )
    # on stagnation, divergence, a fold or NaN the map with the least variation seen is the result
    keep_best = stagnated | diverged | ~finite | ~step_ok
    new_phi = jnp.where(stop, jnp.where(keep_best, best_phi, phi), new_phi)
    idx = jnp.minimum(k, config.max_iterations - 1)
    return State(
        phi=new_phi,
        mem=mem,
        x_prev=phi,
        f_prev=f,
        fnorm_prev=fnorm,
        energy_prev=E,
        k=k + 1,
        done=stop,
        code=code,
        hist_energy=state.hist_energy.at[idx].set(E),
        hist_variation=state.hist_variation.at[idx].set(loc.variation),
        cg_steps=state.cg_steps + cg_steps,
        halvings=state.halvings + n_half,
        best_variation=best_variation,
        since_best=since_best,
        best_phi=best_phi,
    )


def min_cell_area(geo: Geometry, config: RelaxConfig):
    ns, nt = config.ns, config.nt
    cell = (1.0 / (ns if config.periodic_s else ns - 1)) * (1.0 / (nt - 1))
    return jnp.asarray(config.min_area_fraction * 0.5 * cell, geo.P.dtype)


def run_level(reference, deformed, phi0, cons: Constraints, config: RelaxConfig, step=None):
    """One relaxation level as a pure function: a `lax.while_loop` with fixed shapes.

    **Arguments:** surfaces (pytrees), `phi0` (ns, nt, 2) start, `cons` from
    `make_constraints`, `config` a static `RelaxConfig`, `step` the iteration
    `step(state, geo, deformed, cons, feat_points, min_area, config) -> state`
    (default `iterate`, the linear global step).

    **Returns:** `(phi, stats)`, `stats` a dict of arrays: `iterations`, `result`
    (code), `energy`/`variation` histories (NaN-padded to `max_iterations`),
    `cg_steps`, `halvings`.
    """
    from ._grid import parameter_grid

    step = iterate if step is None else step
    st = parameter_grid(config.ns, config.nt, config.periodic_s, dtype=phi0.dtype)
    geo = geometry(reference, st, config.periodic_s)
    feat_points = deformed(deformed.wrap(cons.feat_st))
    min_area = min_cell_area(geo, config)

    def cond(s):
        return (~s.done) & (s.k < config.max_iterations)

    def body(s):
        return step(s, geo, deformed, cons, feat_points, min_area, config)

    final = lax.while_loop(cond, body, init_state(phi0, config))
    stats = dict(
        iterations=final.k,
        result=final.code,
        energy=final.hist_energy,
        variation=final.hist_variation,
        cg_steps=final.cg_steps,
        halvings=final.halvings,
    )
    return final.phi, stats


def _relax_level(reference, deformed, phi0, cons: Constraints, config: RelaxConfig):
    """`run_level` with the linear global step (see there)."""
    return run_level(reference, deformed, phi0, cons, config)


_relax_jit = eqx.filter_jit(_relax_level)
