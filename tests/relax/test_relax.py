"""Strain relaxation (paper §5): the paper's experiments, the global step, constraints, bad input."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain
from jaxstrain import ParametricSurface, parameter_grid, relax, shapes
from jaxstrain._relax._core import (
    RelaxConfig,
    geometry,
    global_step,
    local_step,
    run_level,
)
from jaxstrain._relax._grid import SquareGrid, cell_areas, wrap_delta
from jaxstrain._relax._levels import run_level_jit
from jaxstrain._relax._pcg import dense_matrix
from jaxstrain._relax._setup import make_constraints
from jaxstrain._relax._steps import (
    _relax_linear,
    _relax_residual,
    _row_coefficients,
    dense_global_step,
    rows_from_points,
    tikhonov_mu,
)

A, B = 1.2, 0.9  # radial and axial stretch
E1_EXACT, E2_EXACT = (A**2 - 1) / 2, (B**2 - 1) / 2

# module-level surfaces: identical objects share compiled code between tests
CYL = shapes.cylinder(1.0, 2.0)
STRETCHED = shapes.skewed(shapes.cylinder(A, 2.0 * B), 0.08, 0.05)
SELF_SKEWED = shapes.skewed(shapes.cylinder(1.0, 2.0), 0.08, 0.05)


def _skew_vanishing_mid(amount_s=0.04, amount_t=0.03):
    """A skew that is the identity on the rings t = 0, 1/2, 1 (so pinning the middle ring is right)."""

    def phi(st):
        s, t = st[0], st[1]
        bump = jnp.sin(2 * jnp.pi * t)
        return jnp.stack([s + amount_s * bump, t + amount_t * bump * jnp.sin(2 * jnp.pi * s)])

    return phi


BENT = shapes.bent_twisted_cylinder(1.0, 2.0, 3.0, 0.5)
BENT_SKEWED = shapes.skewed(BENT, 0.06, 0.04)
BENT_MID_SKEWED = jaxstrain.reparameterize(BENT, _skew_vanishing_mid())


def _oft(closing, uneven, length=2.0):
    """Outflow-tract-like tube: elliptic cross-section that closes towards the middle and opens at
    the ends; `uneven` samples the contours unevenly (angle and ring spacing)."""

    def fn(st):
        s, t = st[0], st[1]
        bump = jnp.sin(jnp.pi * t)
        a = 1.0 + 0.3 * closing * bump
        b = 1.0 - closing * bump
        th = 2 * jnp.pi * s + uneven * jnp.sin(4 * jnp.pi * s) * (0.5 + t)
        tt = t + 0.4 * uneven * jnp.sin(2 * jnp.pi * t) / (2 * jnp.pi)
        return jnp.stack([a * jnp.cos(th), b * jnp.sin(th), length * tt])

    return ParametricSurface(fn, periodic_s=True)


OFT_OPEN = _oft(0.0, 0.0)
OFT_CLOSING = _oft(0.5, 0.25)


def _no_fold(r):
    phi = r.st + wrap_delta(r.phi - r.st, r.periodic_s)
    return float(jnp.min(cell_areas(phi, r.periodic_s))) > 0


# ---------------------------------------------------------------------------------------------
# paper experiments


def test_fig8_identity_recovered_with_rings_fixed(precision):
    """A cylinder mapped to itself through a skew that vanishes on both rings, rings fixed."""
    r = relax(CYL, SELF_SKEWED, grid=(24, 17), boundary="fixed", max_iterations=300)
    assert r.converged and r.result == 0
    # before: the skew creates strain; after: the identity
    assert float(jnp.max(r.strain_before.energy)) > 1e-2
    dist = jnp.linalg.norm(r.def_points - r.ref_points, axis=-1)
    assert float(jnp.max(dist)) < 1e-4 * 1.0  # radius 1
    assert float(jnp.max(r.strain_after.energy)) < 1e-8
    # fixed boundary: the rings did not move at all
    np.testing.assert_array_equal(np.asarray(r.phi[:, [0, -1]]), np.asarray(r.st[:, [0, -1]]))
    assert r.phi.dtype == (jnp.float64 if precision == "float64" else jnp.float32)


def test_stretched_cylinder_through_skew_rings_slide():
    r = relax(CYL, STRETCHED, grid=(24, 20))
    assert r.converged
    assert r.iterations[0] <= 60
    f = r.strain_after
    assert float(jnp.max(jnp.abs(f.E1 - E1_EXACT))) < 5e-3
    assert float(jnp.max(jnp.abs(f.E2 - E2_EXACT))) < 5e-3
    # the initial map was far from uniform
    assert float(jnp.max(jnp.abs(r.strain_before.E1 - E1_EXACT))) > 0.1
    # rings stay on their boundaries, nothing folds, points stay in D
    np.testing.assert_array_equal(np.asarray(r.phi[:, 0, 1]), 0.0)
    np.testing.assert_array_equal(np.asarray(r.phi[:, -1, 1]), 1.0)
    assert _no_fold(r)
    assert float(jnp.min(r.phi)) >= 0 and float(jnp.max(r.phi)) <= 1
    # the history records a drop of the variation
    assert r.history.variation[-1] < 0.05 * r.history.variation[0]
    assert r.history.energy.shape == (r.iterations[0],)


def test_stretched_cylinder_with_hierarchy():
    r = relax(CYL, STRETCHED, grid=(24, 20), levels=2)
    assert len(r.iterations) == 2 and r.converged
    f = r.strain_after
    assert float(jnp.max(jnp.abs(f.E1 - E1_EXACT))) < 5e-3
    assert float(jnp.max(jnp.abs(f.E2 - E2_EXACT))) < 5e-3
    assert set(np.asarray(r.history.level).tolist()) == {0, 1}


def test_fig10_pinned_middle_ring_does_not_move():
    st = parameter_grid(24, 21, periodic_s=True)
    pins = st[:, 10]  # t = 0.5
    r = relax(CYL, BENT_MID_SKEWED, grid=(24, 21), pins=pins, max_iterations=300)
    np.testing.assert_array_equal(np.asarray(r.phi[:, 10]), np.asarray(st[:, 10]))
    # the rest relaxes: points on both halves moved and the variation dropped
    moved = np.abs(np.asarray(wrap_delta(r.phi - r.st, True)))
    assert moved[:, 5].max() > 1e-3 and moved[:, 15].max() > 1e-3
    v = np.asarray(r.history.variation)
    assert v[-1] < v[0] / 1.5


@pytest.mark.slow
def test_fig9_bent_twisted_cylinder_rings_slide():
    r = relax(CYL, BENT_SKEWED, grid=(24, 21), max_iterations=400)
    v = np.asarray(r.history.variation)
    # the variation of the map returned: the least seen when the relaxation stagnated (result 4)
    returned = np.nanmin(v) if r.result == 4 else v[-1]
    # measured 2.4x (last iterate, result 0) before the unified core and the 3-iteration
    # convergence window; since, 2.0x at the returned map (result 4 after 182 iterations, the
    # least variation at iteration 121, the last iterate 1.9x): the energy wanders here and the
    # ratio moves with rounding (the default set's XLA level 0 gave 1.7x)
    assert returned < v[0] / 1.8
    P = np.asarray(r.def_points)
    rho = np.hypot(P[..., 0] + 3.0, P[..., 2])  # distance from the bend axis (bend radius 3)
    W = np.asarray(r.strain_after.energy)
    assert W[rho > 3.5].mean() > W[rho < 2.5].mean()
    assert _no_fold(r)


@pytest.mark.slow
def test_fig12_outflow_tract_hot_spots_removed():
    r = relax(OFT_OPEN, OFT_CLOSING, grid=(24, 20), max_iterations=400)
    v = np.asarray(r.history.variation)
    # the variation stops improving after ~10 iterations and the energy then wanders: the
    # stagnation stop ends it (measured 70 iterations, result 4; 308 without it)
    assert r.converged and sum(r.iterations) < 150
    assert np.nanmin(v) < v[0] / 3  # measured 4.2x at the returned (least-variation) map
    # the hot spots: the largest energy deviation from the neighbourhood mean goes down
    assert float(jnp.max(r.strain_after.energy)) < float(jnp.max(r.strain_before.energy))
    assert _no_fold(r)


# ---------------------------------------------------------------------------------------------
# the global step


def _small_problem(periodic, boundary="slide"):
    ns, nt = 6, 5
    if periodic:
        ref, dfm = CYL, STRETCHED
    else:
        ref, dfm = shapes.plane_patch(), shapes.skewed(shapes.sphere_patch(), 0.08, 0.05)
    st = parameter_grid(ns, nt, periodic)
    feats = (np.array([[0.25, 0.25]]), np.array([[0.3, 0.3]]), np.array([2.0]))
    cons = make_constraints(ns, nt, periodic, boundary, pins=np.array([[0.5, 0.5]]), features=feats)
    geo = geometry(ref, SquareGrid(ns, nt, periodic))
    phi = st + 0.01 * jnp.sin(7 * st[..., ::-1]) * cons.mask
    loc = local_step(geo, dfm, phi)
    fp = dfm(dfm.wrap(cons.feat_st))
    return ns, nt, geo, loc, cons, fp, dfm, phi


@pytest.mark.slow  # 25-80 s on 2 shared cores (durations of a full run)
@pytest.mark.parametrize("periodic", [True, False])
def test_global_step_equals_dense_lstsq(periodic):
    with jax.enable_x64(True):
        ns, nt, geo, loc, cons, fp, _, _ = _small_problem(periodic, "slide-free")
        cfg = RelaxConfig(cg_rtol=1e-12, cg_max_steps=2000, tikhonov=1e-3)
        d, _ = global_step(geo, loc, geo.st, cons, fp, cfg)
        a, b = _row_coefficients(geo, loc.Jg, loc.Bdef)
        mu = tikhonov_mu(a, b, loc.Jg, 1e-3)
        d_dense = dense_global_step(geo, loc, cons, fp, mu)
        np.testing.assert_allclose(np.asarray(d), d_dense, atol=1e-10 * np.abs(d_dense).max() + 1e-14)
        assert np.abs(d_dense).max() > 1e-4


def test_global_step_with_ring_rotation_held_equals_constrained_lstsq():
    import scipy.linalg

    with jax.enable_x64(True):
        ns, nt, geo, loc, cons, fp, _, _ = _small_problem(True, "slide")
        cfg = RelaxConfig(cg_rtol=1e-12, cg_max_steps=2000, hold_rotation=True)
        d, _ = global_step(geo, loc, geo.st, cons, fp, cfg)
        d = np.asarray(d)
        for j in (0, -1):
            assert abs(d[:, j, 0].mean()) < 1e-12
        a, b = _row_coefficients(geo, loc.Jg, loc.Bdef)
        mu = tikhonov_mu(a, b, loc.Jg, cfg.tikhonov)
        Amat = np.asarray(
            dense_matrix(lambda x: _relax_linear(x, geo, loc.Jg, loc.Bdef, cons, mu), geo.st.shape, geo.st.dtype)
        )
        rows0, feat0 = rows_from_points(loc.Q, geo, loc.Bdef, loc.T, cons, fp)
        r0 = np.concatenate([np.ravel(rows0), np.ravel(feat0), np.zeros(geo.P.size)])
        n = ns * nt * 2
        C = [np.diag(1 - np.asarray(cons.mask).ravel())]
        for j in (0, nt - 1):
            row = np.zeros((ns, nt, 2))
            row[:, j, 0] = 1
            C.append(row.reshape(1, n))
        Z = scipy.linalg.null_space(np.concatenate(C))
        y = np.linalg.lstsq(Amat @ Z, -r0, rcond=None)[0]
        np.testing.assert_allclose(d.ravel(), Z @ y, atol=1e-10)


def test_residual_linearises_to_the_global_operator():
    """`_relax_residual` (targets frozen) has `_relax_linear` as its Jacobian: the hook for a
    Gauss–Newton / optimistix variant."""
    with jax.enable_x64(True):
        ns, nt, geo, loc, cons, fp, dfm, phi = _small_problem(True, "slide-free")
        d = 1e-3 * jnp.cos(3 * geo.st)
        _, jvp = jax.jvp(lambda p: _relax_residual(dfm, p, geo, loc.Bdef, loc.T, cons, fp), (phi,), (d,))
        rows, feat, _ = _relax_linear(d, geo, loc.Jg, loc.Bdef, cons, 0.0)
        np.testing.assert_allclose(np.asarray(jvp[0]), np.asarray(rows), atol=1e-12)
        np.testing.assert_allclose(np.asarray(jvp[1]), np.asarray(feat), atol=1e-12)


# ---------------------------------------------------------------------------------------------
# constraints and the map


def test_open_patch_sliding_boundary_and_features():
    ref = shapes.plane_patch()
    dfm = shapes.skewed(shapes.sphere_patch(1.0, 0.4), 0.05, 0.05)
    r = relax(ref, dfm, grid=(9, 9), max_iterations=300)
    phi, st = np.asarray(r.phi), np.asarray(r.st)
    np.testing.assert_array_equal(phi[:, [0, -1], 1], st[:, [0, -1], 1])  # rows keep t
    np.testing.assert_array_equal(phi[[0, -1], :, 0], st[[0, -1], :, 0])  # columns keep s
    assert _no_fold(r)
    # a feature attracts the centre point to another parameter location
    target = np.array([[0.56, 0.47]])
    rf = relax(ref, dfm, grid=(9, 9), features=(np.array([[0.5, 0.5]]), target, 50.0), max_iterations=300)
    centre = np.asarray(rf.phi[4, 4])
    free = np.asarray(r.phi[4, 4])
    assert np.linalg.norm(centre - target[0]) < 0.3 * np.linalg.norm(free - target[0])


def test_map_interpolates_the_grid_and_wraps():
    r = relax(CYL, STRETCHED, grid=(24, 20))
    np.testing.assert_allclose(np.asarray(r.map(r.st)), np.asarray(r.phi), atol=1e-6)
    a = np.asarray(r.map(jnp.array([[1.0 - 1e-7, 0.3], [0.0, 0.3]])))
    np.testing.assert_allclose(wrap_delta(jnp.asarray(a[0] - a[1]), True), 0.0, atol=1e-5)
    assert a.shape == (2, 2) and 0 <= a[:, 0].min() and a[:, 0].max() < 1


def test_not_converged_reported_or_raised_and_progress():
    with pytest.raises(RuntimeError, match="did not converge"):
        relax(CYL, STRETCHED, grid=(8, 6), max_iterations=2)
    r = relax(CYL, STRETCHED, grid=(8, 6), max_iterations=2, throw=False)
    assert not r.converged and r.result == 1 and r.iterations == (2,) and "maximum" in r.message
    rp = relax(CYL, STRETCHED, grid=(8, 6), max_iterations=2, throw=False, progress=True)
    np.testing.assert_allclose(np.asarray(rp.phi), np.asarray(r.phi), atol=1e-6)


@pytest.mark.slow
def test_relax_level_is_jittable_and_vmappable():
    """The pure level function batches over surface pairs of identical structure."""

    class Cyl(jaxstrain.AbstractSurface):
        radius: jax.Array
        periodic_s: bool = eqx.field(static=True)

        def _point(self, st):
            a = 2 * jnp.pi * st[0]
            return jnp.stack([self.radius * jnp.cos(a), self.radius * jnp.sin(a), 2 * st[1]])

        def _jacobian(self, st):
            return jax.jacfwd(self._point)(st)

    ns, nt = 8, 6
    st = parameter_grid(ns, nt, True)
    cons = make_constraints(ns, nt, True)
    cfg = RelaxConfig(max_iterations=200, atol=1e-10, tikhonov=1e-4, hold_rotation=True)
    radii = jnp.array([1.0, 1.3])
    ref = Cyl(radius=jnp.ones(2), periodic_s=True)
    dfm = Cyl(radius=radii, periodic_s=True)
    skewed_st = jax.vmap(shapes.skew(0.05, 0.03))(st.reshape(-1, 2)).reshape(st.shape)
    batched = eqx.filter_jit(eqx.filter_vmap(lambda r, d: run_level(r, d, skewed_st, cons, SquareGrid(ns, nt, True), cfg)))
    phis, stats = batched(ref, dfm)
    assert phis.shape == (2, ns, nt, 2) and stats["iterations"].shape == (2,)
    one = Cyl(radius=jnp.asarray(1.0), periodic_s=True)
    phi1, s1 = run_level_jit(one, Cyl(radius=radii[1], periodic_s=True), skewed_st, cons, SquareGrid(ns, nt, True), cfg)
    np.testing.assert_allclose(np.asarray(phis[1]), np.asarray(phi1), atol=1e-5)
    assert int(stats["iterations"][1]) == int(s1["iterations"])


# ---------------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(grid=(2, 5)), "grid"),
        (dict(grid=(8,)), "grid"),
        (dict(grid=(8, 6), boundary="free"), "boundary"),
        (dict(grid=(8, 6), pins=[[0.5, 1.5]]), "pins"),
        (dict(grid=(8, 6), pins=[[0.5, 0.5, 0.5]]), "pins"),
        (dict(grid=(8, 6), levels=0), "levels"),
        (dict(grid=(8, 6), levels=4), "levels"),
        (dict(grid=(8, 6), solver="newton"), "solver"),
        (dict(grid=(8, 6), tol=-1.0), "tol"),
        (dict(grid=(8, 6), max_iterations=0), "max_iterations"),
        (dict(grid=(8, 6), features=(np.zeros((2, 2)), np.zeros((3, 2)), 1.0)), "features"),
        (dict(grid=(8, 6), features=(np.zeros((1, 2)), np.full((1, 2), 2.0), 1.0)), "features"),
    ],
)
@pytest.mark.bad_shapes
def test_bad_input_names_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        relax(CYL, STRETCHED, **kwargs)


@pytest.mark.bad_shapes
def test_bad_surfaces():
    with pytest.raises(ValueError, match="reference"):
        relax(np.zeros((3, 3)), STRETCHED)
    with pytest.raises(ValueError, match="deformed"):
        relax(CYL, "cylinder")
    with pytest.raises(ValueError, match="periodic_s"):
        relax(CYL, shapes.plane_patch())


@pytest.mark.slow
def test_fig12_outflow_tract_from_contours_mesh():
    """The same tube built as quad meshes from stacked contours (`tube_from_contours`)."""
    n, rings = 32, 17
    s = np.arange(n) / n
    t = np.linspace(0, 1, rings)
    S, T = np.meshgrid(s, t, indexing="xy")  # (rings, n)
    st = jnp.asarray(np.stack([S, T], -1))
    ref = jaxstrain.tube_from_contours(np.asarray(OFT_OPEN(st)))
    dfm = jaxstrain.tube_from_contours(np.asarray(OFT_CLOSING(st)))
    r = relax(ref, dfm, grid=(24, 16), max_iterations=400)
    v = np.asarray(r.history.variation)
    assert v[-1] < v[0] / 2
    assert _no_fold(r)


def test_float32_pair_converges_alone_and_batched():
    """Regression: tubes that used to stall (a float32 PCG drifting past its attainable
    accuracy threw the map away: energy 0.0058 -> 41, code STALLED) and to depend on their
    batch (vmap vs plain). Now both converge to the same distance."""
    import jax

    from benchmarks.bench_similarity import tube_family
    from jaxstrain._similarity._pairs import DEFAULT_GRID, as_grid_surfaces, make_plan
    from jaxstrain._similarity._plan import pair_distance
    from jaxstrain._surfaces._gridsurface import GridSurface

    A = as_grid_surfaces(tube_family(8, 0)[6:7] + tube_family(8, 0)[1:2], DEFAULT_GRID)
    B = as_grid_surfaces(tube_family(8, 1)[5:6] + tube_family(8, 1)[4:5], DEFAULT_GRID)
    plan, cons = make_plan(DEFAULT_GRID, True)

    def one(p, q):
        return pair_distance(GridSurface(p, True), GridSurface(q, True), cons, plan)

    plain = [jax.jit(one)(A.points[k], B.points[k]) for k in range(2)]
    batched = jax.jit(jax.vmap(one))(A.points, B.points)
    for k in range(2):
        d, code, its = plain[k]
        assert int(code) == 0 and int(batched[1][k]) == 0, (k, int(code), int(batched[1][k]))
        assert float(d) < 0.1  # a relaxed distance, not a blown-up map (was 41 and 19)
        np.testing.assert_allclose(float(batched[0][k]), float(d), rtol=5e-3)


def test_result_codes_combine_first_failure_then_stagnation():
    from jaxstrain._relax._core import MAX_ITERATIONS, STAGNATED, STALLED, SUCCESS
    from jaxstrain._relax._results import combine_codes

    a = np.array([SUCCESS, SUCCESS, STAGNATED, STAGNATED, STALLED, SUCCESS])
    b = np.array([SUCCESS, STAGNATED, SUCCESS, MAX_ITERATIONS, SUCCESS, STALLED])
    want = [SUCCESS, STAGNATED, STAGNATED, MAX_ITERATIONS, STALLED, STALLED]
    np.testing.assert_array_equal(combine_codes(a, b, np), want)
    np.testing.assert_array_equal(combine_codes(jnp.asarray(a), jnp.asarray(b)), want)
