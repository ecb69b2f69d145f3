"""MeshSurface: strain through the parameter domain between meshes of any connectivity."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain
from jaxstrain import MeshSurface, shapes
from tests.mesh_fixtures import heart, jittered_cylinder, regular_cylinder, stretch

E_CIRC = 0.5 * (1.2**2 - 1)  # 0.22
E_AXIAL = 0.5 * (0.9**2 - 1)  # -0.095


@pytest.fixture(scope="module")
def cylinders():
    Va, Fa, uva = regular_cylinder()
    Vb, Fb, uvb = jittered_cylinder()
    assert len(Va) != len(Vb) and len(Fa) != len(Fb)
    a = MeshSurface(Va, Fa, uva, periodic_s=True)
    b = MeshSurface(Vb, Fb, uvb, periodic_s=True)
    b_stretched = b.with_vertices(stretch(Vb))
    return a, b, b_stretched


def _st(n=400, seed=0):
    return np.random.default_rng(seed).uniform([0, 0.02], [1, 0.98], size=(n, 2))


# -- analytic references -----------------------------------------------------
def test_interpolates_vertices_and_is_linear_per_triangle(cylinders):
    a, _, _ = cylinders
    uv = np.asarray(a.uv)
    np.testing.assert_allclose(np.asarray(a(uv)), np.asarray(a.V), atol=1e-5)
    face, bary, inside = (np.asarray(x) for x in a.locate(_st(50)))
    assert inside.all() and np.all(bary > -1e-6)
    V, F = np.asarray(a.V), np.asarray(a.F)
    np.testing.assert_allclose(
        np.asarray(a(_st(50))), np.einsum("qk,qkd->qd", bary, V[F[face]]), atol=1e-5
    )


def test_jacobian_matches_finite_differences(cylinders):
    _, b, _ = cylinders
    face, bary, _ = b.locate(_st(30))
    # move a little inside each triangle so the finite difference stays in it
    st = np.asarray(_st(30))
    J = np.asarray(b.jacobian(st))
    h = 1e-4
    for k in range(2):
        d = np.zeros(2)
        d[k] = h
        fd = (np.asarray(b(st + d)) - np.asarray(b(st - d))) / (2 * h)
        ok = np.asarray(b.locate(st + d)[0]) == np.asarray(b.locate(st - d)[0])
        np.testing.assert_allclose(fd[ok], J[ok][..., k], rtol=2e-2, atol=2e-2)


def test_close_to_parametric_cylinder(cylinders):
    a, b, _ = cylinders
    cyl = shapes.cylinder(1.0, 2.0)
    for mesh in (a, b):
        f = jaxstrain.strain(mesh, cyl, _st())
        E = np.abs(np.r_[np.asarray(f.E1), np.asarray(f.E2)])
        # piecewise-linear interpolation of the cylinder: O(h^2) on the regular grid
        # (chord factor, measured 7e-4), O(h) gradient errors on skinny jittered
        # triangles (measured: median 4e-3, 95th percentile 0.045)
        assert np.median(E) < 0.01 and np.percentile(E, 95) < 0.06


@pytest.mark.parametrize("method", ["analytic", "neighbors"])
def test_two_triangulations_strain_about_zero(cylinders, method):
    a, b, _ = cylinders
    f = jaxstrain.strain(a, b, _st(), method=method)
    E1, E2 = np.asarray(f.E1), np.asarray(f.E2)
    # both meshes interpolate one cylinder; the error is the jittered mesh's
    # interpolation error (measured medians <= 5e-3, 95th percentile 0.03-0.05)
    assert abs(np.median(E1)) < 0.01 and abs(np.median(E2)) < 0.01
    assert np.percentile(np.abs(np.r_[E1, E2]), 95) < 0.06


@pytest.mark.parametrize("method", ["analytic", "neighbors"])
def test_stretched_second_mesh_median_strains(cylinders, method):
    a, _, bs = cylinders
    f = jaxstrain.strain(a, bs, _st(), method=method)
    assert abs(np.median(np.asarray(f.E1)) - E_CIRC) < 0.01
    assert abs(np.median(np.asarray(f.E2)) - E_AXIAL) < 0.01


def test_outside_uv_cover_extrapolates_linearly_with_flag(cylinders):
    a, _, _ = cylinders
    st = np.array([[0.3, -0.05], [0.3, 1.05], [0.3, 0.5]])
    face, bary, inside = a.locate(st)
    assert list(np.asarray(inside)) == [False, False, True]
    z = np.asarray(a(st))[:, 2]
    np.testing.assert_allclose(z, [-0.1, 2.1, 1.0], atol=1e-5)  # linear in t along the axis


def test_periodic_wrap(cylinders):
    _, b, _ = cylinders
    st = _st(40)
    for shift in (1.0, -1.0, 3.0):
        np.testing.assert_allclose(np.asarray(b(st + [shift, 0])), np.asarray(b(st)), atol=2e-5)
    # points on the seam and just across it are continuous
    eps = 1e-6
    seam = np.array([[1 - eps, 0.5], [eps, 0.5], [0.0, 0.5]])
    p = np.asarray(b(seam))
    assert np.linalg.norm(p[0] - p[1]) < 1e-4 and np.linalg.norm(p[1] - p[2]) < 1e-4


# -- jit, vmap, gradients ------------------------------------------------------
def test_jit_vmap_grad(cylinders):
    a, b, _ = cylinders
    st = jnp.asarray(_st(16))
    np.testing.assert_allclose(
        np.asarray(jax.jit(lambda m, x: m(x))(b, st)), np.asarray(b(st)), rtol=1e-6
    )
    Vs = jnp.stack([b.V, 1.1 * b.V, 0.5 * b.V])
    batch = jax.vmap(b.with_vertices)(Vs)
    out = jax.vmap(lambda m: m(st))(batch)
    np.testing.assert_allclose(np.asarray(out[1]), 1.1 * np.asarray(b(st)), rtol=1e-5, atol=1e-6)

    @eqx.filter_jit
    def energy(V):
        return jnp.mean(jaxstrain.strain(a, b.with_vertices(V), st).energy)

    V = b.V * 1.05
    gV = np.asarray(jax.jit(jax.grad(energy))(V))
    assert np.all(np.isfinite(gV)) and np.abs(gV).max() > 0
    # directional derivative vs central finite difference
    d = np.random.default_rng(0).normal(size=gV.shape)
    h = 1e-3
    fd = (energy(V + h * d) - energy(V - h * d)) / (2 * h)
    np.testing.assert_allclose(np.sum(gV * d), fd, rtol=5e-2, atol=1e-5)


def test_quads_are_split():
    n_s, n_t = 12, 4
    i, j = np.meshgrid(np.arange(n_s), np.arange(n_t - 1), indexing="xy")
    a = j * n_s + i
    b = j * n_s + (i + 1) % n_s
    Q = np.stack([a, b, b + n_s, a + n_s], -1).reshape(-1, 4)
    s, t = np.meshgrid(np.arange(n_s) / n_s, np.linspace(0, 1, n_t), indexing="xy")
    uv = np.stack([s, t], -1).reshape(-1, 2)
    V = np.stack([np.cos(2 * np.pi * uv[:, 0]), np.sin(2 * np.pi * uv[:, 0]), uv[:, 1]], 1)
    m = MeshSurface(V, Q, uv, periodic_s=True)
    assert m.F.shape == (2 * len(Q), 3)
    np.testing.assert_allclose(np.asarray(m(uv)), V, atol=1e-5)


# -- the real LV endocardium -----------------------------------------------------
def test_heart_parameter_domain_strain_agrees_with_mesh_strain():
    """Frames 000 -> 008, same-index vertices correspond: both meshes share one uv.

    Sampling at each face's uv centroid, the analytic evaluator sees the same
    two triangles as `mesh_strain` (the Jacobians `E M^-1` of both meshes share
    `M`, so `F` is the exact per-face linear map, only in a different tangent
    frame): principal strains must agree to rounding. Tolerance 1e-4 on
    medians and per face: float32 rounding of edge vectors ~1e-6 relative,
    amplified by the 2x2 inverses of thin triangles (condition numbers ~1e2).
    """
    V0, F = heart(0)
    V8, _ = heart(8)
    a = MeshSurface(V0, F, holes="keep")  # the strip
    assert a.periodic_s
    b = a.with_vertices(V8)
    tri = np.asarray(a.grid.tri_uv)[: len(F)]
    st = tri.mean(1)
    face, _, inside = a.locate(st)
    assert np.all(np.asarray(inside)) and np.all(np.asarray(face) == np.arange(len(F)))
    f = jaxstrain.strain(a, b, st)
    ref = jaxstrain.mesh_strain(V0, V8, F)
    for k in ("E1", "E2"):
        x, y = np.asarray(getattr(f, k)), np.asarray(getattr(ref, k))
        assert abs(np.median(x) - np.median(y)) < 1e-4
        np.testing.assert_allclose(x, y, atol=1e-4)


# -- bad input ---------------------------------------------------------------------
@pytest.mark.bad_shapes
def test_bad_uv(cylinders):
    V, F, uv = jittered_cylinder(12, 5)
    with pytest.raises(ValueError, match=r"uv must have shape \(#V, 2\)"):
        MeshSurface(V, F, uv[:-1], periodic_s=True)
    bad = uv.copy()
    bad[3, 1] = 1.5
    with pytest.raises(ValueError, match="uv t values must lie in"):
        MeshSurface(V, F, bad, periodic_s=True)
    with pytest.raises(ValueError, match="uv s values must lie in"):
        MeshSurface(V, F, uv + [0.5, 0], periodic_s=False)
    MeshSurface(V, F, uv + [3.25, 0], periodic_s=True)  # s any real on a tube
    bad = uv.copy()
    bad[4] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        MeshSurface(V, F, bad, periodic_s=True)
    bad = uv.copy()
    inner = np.flatnonzero((uv[:, 1] > 0.2) & (uv[:, 1] < 0.8))[0]
    bad[inner, 1] += 0.4  # drag one vertex across its neighbours: folds
    with pytest.raises(ValueError, match="flipped triangles"):
        MeshSurface(V, F, bad, periodic_s=True)
    with pytest.raises(ValueError, match="zero-area"):
        MeshSurface(V, F, np.zeros_like(uv) + 0.5)


def test_bad_vertices():
    V, F, uv = jittered_cylinder(12, 5)
    bad = V.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        MeshSurface(bad, F, uv, periodic_s=True)
    Fd = F.copy()
    Fd[0, 1] = Fd[0, 0]
    with pytest.raises(ValueError, match="zero-area"):
        MeshSurface(V, Fd, uv, periodic_s=True)
    with pytest.raises(ValueError, match="out of range"):
        MeshSurface(V, F + len(V), uv, periodic_s=True)


# -- relaxation with meshes (slow: each relax compiles for a minute on 2 cores) --------------
def _relax_medians(a, b, smooth_meshes=False):
    r = jaxstrain.relax(a, b, grid=(24, 20), throw=False, smooth_meshes=smooth_meshes)
    f = r.strain_after
    return float(np.median(np.asarray(f.E1))), float(np.median(np.asarray(f.E2)))


@pytest.mark.slow
def test_relax_stretched_meshes_median_near_analytic(cylinders):
    """Raw MeshSurfaces: after relax, median principal strains within 0.02 (measured ~0.01)."""
    a, _, bs = cylinders
    E1, E2 = _relax_medians(a, bs)
    assert abs(E1 - E_CIRC) < 0.02 and abs(E2 - E_AXIAL) < 0.02


@pytest.mark.slow
def test_relax_smoothed_meshes_keeps_zero_and_finds_stretch(cylinders):
    """GridSurfaces through the meshes: relax keeps ~0 strain and the stretched medians."""
    a, b, bs = cylinders
    ga, gb, gbs = (m.to_grid_surface((32, 16)) for m in (a, b, bs))
    E1, E2 = _relax_medians(ga, gb)
    assert abs(E1) < 0.02 and abs(E2) < 0.02  # measured 0.005, -0.015
    E1, E2 = _relax_medians(ga, gbs)
    assert abs(E1 - E_CIRC) < 0.02 and abs(E2 - E_AXIAL) < 0.02  # measured 0.009, 0.001 off


@pytest.mark.slow
def test_relax_meshes_by_default_keeps_zero(cylinders):
    """`relax` on two triangulations relaxes their smooth surfaces by default: strain stays ~0."""
    a, b, _ = cylinders
    E1, E2 = _relax_medians(a, b, smooth_meshes=True)
    assert abs(E1) < 0.02 and abs(E2) < 0.02


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True, reason="relax drifts on piecewise-flat meshes (use to_grid_surface)"
)
def test_relax_raw_meshes_keeps_zero(cylinders):
    a, b, _ = cylinders
    E1, E2 = _relax_medians(a, b)  # measured 0.033, -0.045 after 200 iterations
    assert abs(E1) < 0.02 and abs(E2) < 0.02


def test_to_grid_surface_samples_the_mesh(cylinders):
    a, _, _ = cylinders
    g = a.to_grid_surface((24, 9))
    assert g.periodic_s and g.points.shape == (24, 9, 3)
    st = np.stack(np.meshgrid(np.arange(24) / 24, np.linspace(0, 1, 9), indexing="ij"), -1)
    np.testing.assert_allclose(np.asarray(g(st)), np.asarray(a(st)), atol=1e-5)
    ms, mt = a.to_grid_surface().points.shape[:2]
    assert ms > mt  # circumference 2 pi > length 2
    with pytest.raises(ValueError, match="shape"):
        a.to_grid_surface((2, 2))
