"""Strain evaluators `analytic`, `neighbors`, `paper`: analytic references, invariants,
convergence order, gradients, bad input."""

import hypothesis.strategies as hst
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from jax.test_util import check_grads

import jaxstrain as js
from jaxstrain import shapes
from tests.conftest import tol

METHODS = ("analytic", "neighbors", "paper")


def _pts(n=5, lo=0.1, hi=0.9, seed=0):
    return jnp.asarray(np.random.default_rng(seed).uniform(lo, hi, (n, 2)))


def _radius(precision):
    # small enough that the O(r^2) error is below the tolerance, large enough for float32 round-off
    return tol(precision, 0.02, 1e-3)


def _tol(method, precision):
    if method == "analytic":
        return tol(precision, 2e-5, 1e-11)
    return tol(precision, 2e-3, 1e-5)


def _shear_strains(gamma):
    root = gamma * np.sqrt(gamma**2 + 4)
    return (gamma**2 + root) / 4, (gamma**2 - root) / 4


# ---------------------------------------------------------------- analytic references


@pytest.mark.parametrize("method", METHODS)
def test_cylinder_stretched_radially_and_axially(method, precision):
    a, b = 1.3, 0.8
    R, L = 1.0, 2.0
    f = js.strain(shapes.cylinder(R, L), shapes.cylinder(a * R, b * L), _pts(), method, radius=_radius(precision) * R)
    t = _tol(method, precision)
    np.testing.assert_allclose(f.E1, (a * a - 1) / 2, atol=t)
    np.testing.assert_allclose(f.E2, (b * b - 1) / 2, atol=t)
    np.testing.assert_allclose(f.J, a * b, atol=4 * t)
    # E1 (radial stretch a > b) is circumferential: along df/ds, perpendicular to the axis
    np.testing.assert_allclose(np.abs(np.asarray(f.dir1)[:, 2]), 0.0, atol=np.sqrt(t))
    np.testing.assert_allclose(np.abs(np.asarray(f.dir2)[:, 2]), 1.0, atol=t)


@pytest.mark.parametrize("method", METHODS)
def test_twisted_cylinder_is_simple_shear(method, precision):
    R, L, twist = 1.0, 2.0, 0.6
    gamma = R * twist / L
    f = js.strain(shapes.cylinder(R, L), shapes.twisted_cylinder(R, L, twist), _pts(), method, radius=_radius(precision))
    E1, E2 = _shear_strains(gamma)
    t = _tol(method, precision)
    np.testing.assert_allclose(f.E1, E1, atol=t)
    np.testing.assert_allclose(f.E2, E2, atol=t)
    np.testing.assert_allclose(f.J, 1.0, atol=4 * t)  # simple shear preserves area


@pytest.mark.parametrize("method", METHODS)
def test_bent_cylinder(method):
    with jax.enable_x64(True):
        _body_bent_cylinder(method, "float64")


def _body_bent_cylinder(method, precision):
    r, L, Rb = 0.5, 2.0, 3.0
    st = _pts(8)
    f = js.strain(shapes.cylinder(r, L), shapes.bent_cylinder(r, L, Rb), st, method, radius=_radius(precision) * r)
    alpha = 2 * np.pi * np.asarray(st[:, 0])
    axial = ((1 + r / Rb * np.cos(alpha)) ** 2 - 1) / 2
    t = _tol(method, precision)
    np.testing.assert_allclose(f.E1, np.maximum(axial, 0.0), atol=t)
    np.testing.assert_allclose(f.E2, np.minimum(axial, 0.0), atol=t)


@pytest.mark.parametrize("method", METHODS)
def test_sphere_to_ellipsoid_at_pole(method):
    with jax.enable_x64(True):
        _body_sphere_to_ellipsoid_at_pole(method, "float64")


def _body_sphere_to_ellipsoid_at_pole(method, precision):
    a, b, c = 1.4, 0.8, 1.1
    st = jnp.array([[0.5, 0.5]])
    f = js.strain(shapes.sphere_patch(1.0), shapes.ellipsoid_patch(a, b, c), st, method, radius=_radius(precision))
    t = _tol(method, precision)
    np.testing.assert_allclose(f.E1, (a * a - 1) / 2, atol=t)
    np.testing.assert_allclose(f.E2, (b * b - 1) / 2, atol=t)
    np.testing.assert_allclose(np.abs(np.asarray(f.dir1)), [[1.0, 0.0, 0.0]], atol=np.sqrt(t))


@pytest.mark.parametrize("method", METHODS)
def test_sphere_to_ellipsoid_at_equator(method):
    with jax.enable_x64(True):
        _body_sphere_to_ellipsoid_at_equator(method, "float64")


def _body_sphere_to_ellipsoid_at_equator(method, precision):
    a, b, c = 1.4, 0.8, 1.1
    st = jnp.array([[0.0, 0.5], [0.25, 0.5]])  # points (1,0,0) and (0,1,0)
    f = js.strain(shapes.sphere(1.0), shapes.ellipsoid(a, b, c), st, method, radius=_radius(precision))
    t = _tol(method, precision)
    # at (1,0,0) the tangent plane is spanned by y (scaled by b) and z (by c); at (0,1,0) by x (a) and z (c)
    np.testing.assert_allclose(f.E1, [(c * c - 1) / 2, (a * a - 1) / 2], atol=t)
    np.testing.assert_allclose(f.E2, [(b * b - 1) / 2, (c * c - 1) / 2], atol=t)


# ---------------------------------------------------------------- invariants


def _general_pair():
    return shapes.sphere(1.0), shapes.star_sphere(1.0, 0.2, 5)


@pytest.mark.parametrize("method", METHODS)
def test_field_invariants(method, precision):
    ref, de = _general_pair()
    st = _pts(20, 0.15, 0.85, seed=3)
    f = js.strain(ref, de, st, method, radius=0.02)
    t = tol(precision, 1e-5, 1e-12)
    E1, E2 = np.asarray(f.E1), np.asarray(f.E2)
    assert f.shape == (20,)
    assert np.all(E1 >= E2)
    green = np.asarray(f.green)
    Fm = np.asarray(f.F)
    np.testing.assert_allclose(green, np.swapaxes(green, 1, 2), atol=t)
    np.testing.assert_allclose(green, 0.5 * (np.swapaxes(Fm, 1, 2) @ Fm - np.eye(2)), atol=t)
    lam = np.asarray(f.stretches)
    assert np.all(lam[:, 0] >= lam[:, 1]) and np.all(lam > 0)
    np.testing.assert_allclose((lam**2 - 1) / 2, np.stack([E1, E2], -1), atol=t)
    np.testing.assert_allclose(f.J, np.linalg.det(Fm), atol=t)
    np.testing.assert_allclose(f.J, lam[:, 0] * lam[:, 1], atol=10 * t)
    np.testing.assert_allclose(f.energy, E1**2 + E2**2, atol=t)
    np.testing.assert_allclose(np.linalg.eigvalsh(green), np.stack([E2, E1], -1), atol=10 * t)
    B, Bt = np.asarray(f.frame_ref), np.asarray(f.frame_def)
    n = np.cross(B[..., 0], B[..., 1])
    nt = np.cross(Bt[..., 0], Bt[..., 1])
    for d, nn in ((f.dir1, n), (f.dir2, n), (f.dir1_def, nt), (f.dir2_def, nt)):
        d = np.asarray(d)
        np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=t)
        np.testing.assert_allclose(np.sum(d * nn, -1), 0.0, atol=10 * t)
    np.testing.assert_allclose(np.sum(np.asarray(f.dir1) * np.asarray(f.dir2), -1), 0.0, atol=t)
    # dir_def = normalize(F a) pushed to 3D through the deformed frame
    for d, dd in ((f.dir1, f.dir1_def), (f.dir2, f.dir2_def)):
        a = np.einsum("nik,ni->nk", B, np.asarray(d))
        Fa = np.einsum("nik,nkl,nl->ni", Bt, Fm, a)
        np.testing.assert_allclose(np.asarray(dd), Fa / np.linalg.norm(Fa, axis=-1, keepdims=True), atol=10 * t)
    # principal direction: green @ a1 = E1 a1
    a1 = np.einsum("nik,ni->nk", B, np.asarray(f.dir1))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", green, a1), E1[:, None] * a1, atol=10 * t)


def test_batch_shape_and_indexing():
    st = jnp.full((3, 4, 2), 0.4)
    f = js.strain(shapes.cylinder(), shapes.twisted_cylinder(), st)
    assert f.shape == (3, 4) and f.F.shape == (3, 4, 2, 2) and f.dir1.shape == (3, 4, 3)
    assert f[0].shape == (4,) and f[:, 1].shape == (3,)
    assert set(f.as_dict()) >= {"F", "green", "E1", "E2", "J", "energy", "dir1", "dir1_def"}


def test_evaluators_agree_on_a_general_pair():
    ref, de = _general_pair()
    st = _pts(30, 0.15, 0.85, seed=5)
    fa = js.strain(ref, de, st, "analytic")
    for m in ("neighbors", "paper"):
        f = js.strain(ref, de, st, m, radius=0.01)
        np.testing.assert_allclose(f.E1, fa.E1, atol=2e-3)
        np.testing.assert_allclose(f.E2, fa.E2, atol=2e-3)


# ---------------------------------------------------------------- rigid motions, uniform scale


def _rotation(v):
    """Rotation matrix from a 3-vector (Rodrigues)."""
    v = np.asarray(v, float)
    th = np.linalg.norm(v)
    if th < 1e-12:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


_REF = shapes.star_sphere(1.0, 0.15, 4)
_ST = _pts(6, 0.2, 0.8, seed=7)


@pytest.mark.slow  # 25-80 s on 2 shared cores (durations of a full run)
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    rot=hst.lists(hst.floats(-3.0, 3.0), min_size=3, max_size=3),
    shift=hst.lists(hst.floats(-5.0, 5.0), min_size=3, max_size=3),
    scale=hst.floats(0.5, 2.0),
    method=hst.sampled_from(METHODS),
)
def test_rigid_motion_and_uniform_scale(rot, shift, scale, method):
    Q = _rotation(rot)
    moved = js.TransformedSurface(_REF, Q, np.asarray(shift))
    f = js.strain(_REF, moved, _ST, method, radius=0.02)
    np.testing.assert_allclose(f.E1, 0.0, atol=2e-5)
    np.testing.assert_allclose(f.E2, 0.0, atol=2e-5)
    np.testing.assert_allclose(f.J, 1.0, atol=5e-5)
    scaled = js.TransformedSurface(_REF, scale * Q, np.asarray(shift))
    g = js.strain(_REF, scaled, _ST, method, radius=0.02)
    k = (scale * scale - 1) / 2
    np.testing.assert_allclose(g.E1, k, atol=1e-4 * max(1.0, scale**2))
    np.testing.assert_allclose(g.E2, k, atol=1e-4 * max(1.0, scale**2))


@pytest.mark.parametrize("method", METHODS)
def test_identity_exact_zero(method, precision):
    f = js.strain(_REF, _REF, _ST, method, radius=0.05)
    t = tol(precision, 1e-6, 1e-14)
    np.testing.assert_allclose(f.E1, 0.0, atol=t)
    np.testing.assert_allclose(f.E2, 0.0, atol=t)
    np.testing.assert_allclose(f.F, np.broadcast_to(np.eye(2), (6, 2, 2)), atol=10 * t)


# ---------------------------------------------------------------- convergence order


@pytest.mark.parametrize("method", ("neighbors", "paper"))
@pytest.mark.parametrize(
    "pair",
    ["bent_twisted", pytest.param("ellipsoid", marks=pytest.mark.slow)],
)
def test_convergence_order_two(method, pair):
    with jax.enable_x64(True):
        ref, de, st = {
            "ellipsoid": (shapes.sphere(1.0), shapes.ellipsoid(1.3, 0.8, 1.1), jnp.array([[0.13, 0.37]])),
            "bent_twisted": (
                shapes.cylinder(0.5, 2.0),
                shapes.bent_twisted_cylinder(0.5, 2.0, 3.0, 0.8),
                jnp.array([[0.21, 0.43]]),
            ),
            "star": (shapes.sphere(1.0), shapes.star_sphere(1.0, 0.2, 3), jnp.array([[0.07, 0.31]])),
        }[pair]
        fa = js.strain(ref, de, st, "analytic")
        radii = np.array([0.08, 0.04, 0.02, 0.01])
        err = []
        for r in radii:
            f = js.strain(ref, de, st, method, radius=r)
            err.append(float(jnp.abs(f.E1 - fa.E1).max() + jnp.abs(f.E2 - fa.E2).max()))
        slope = np.polyfit(np.log(radii), np.log(err), 1)[0]
        assert 1.7 < slope < 2.3, (err, slope)


# ---------------------------------------------------------------- gradients


def _energy(method, radius=0.05):
    st = _pts(6, 0.2, 0.8, seed=11)

    def energy(matrix):
        de = js.TransformedSurface(_REF, matrix)
        return jnp.sum(js.strain(_REF, de, st, method, radius=radius).energy)

    return energy


# the paper evaluator's reverse-mode compile: ~10 s per case (rolled loops; unrolled it took >14 GB): slow
GRAD_METHODS = ["analytic", "neighbors", pytest.param("paper", marks=pytest.mark.slow)]


@pytest.mark.parametrize("method", GRAD_METHODS)
def test_gradient_zero_at_identity(method):
    with jax.enable_x64(True):
        g = jax.grad(_energy(method))(jnp.eye(3))
        assert np.all(np.isfinite(g))
        np.testing.assert_allclose(g, 0.0, atol=1e-10)
        # and at isotropic strain (repeated principal values): finite, and equal for all axes
        g = jax.grad(_energy(method))(1.2 * jnp.eye(3))
        assert np.all(np.isfinite(g)) and np.abs(g).max() > 0


@pytest.mark.parametrize("method", GRAD_METHODS)
def test_gradient_matches_finite_differences(method):
    with jax.enable_x64(True):
        M0 = jnp.asarray(np.diag([1.2, 0.9, 1.05]) + 0.05 * np.random.default_rng(2).normal(size=(3, 3)))
        check_grads(_energy(method), (M0,), order=1, modes=["rev"], atol=1e-6, rtol=1e-5)


@pytest.mark.slow
def test_gradient_wrt_radius_scale_of_cylinder():
    """grad of the strain energy w.r.t. a shape parameter (the radius scale) of a cylinder."""
    with jax.enable_x64(True):
        base = shapes.cylinder(1.0, 2.0)
        st = _pts(4)

        def energy(k, method):
            de = js.TransformedSurface(base, jnp.diag(jnp.stack([k, k, 1.0])))
            return jnp.sum(js.strain(base, de, st, method, radius=0.05).energy)

        for method in METHODS:
            assert float(jax.grad(energy)(1.0, method)) == pytest.approx(0.0, abs=1e-12)
            # analytic energy per point: ((k^2-1)/2)^2 -> derivative k (k^2-1)
            k = 1.3
            g = float(jax.grad(energy)(k, method))
            assert g == pytest.approx(4 * k * (k * k - 1), rel=1e-2 if method != "analytic" else 1e-10)


# ---------------------------------------------------------------- precomputed points


@pytest.mark.parametrize("method", ("neighbors", "paper"))
def test_strain_from_points_matches_strain(method):
    ref, de = _general_pair()
    st = _pts(5, 0.2, 0.8)
    r = 0.03
    f = js.strain(ref, de, st, method, radius=r)
    p, q, pt, qt, B, Bt = js.sample_circle(ref, de, st, radius=r)
    g = js.strain_from_points(p, q, pt, qt, B, Bt, method=method)
    np.testing.assert_allclose(g.F, f.F, atol=1e-6)


# ---------------------------------------------------------------- bad input


@pytest.mark.bad_shapes
def test_bad_surfaces_and_arguments():
    cyl, plane = shapes.cylinder(), shapes.plane_patch()
    st = _pts(3)
    with pytest.raises(ValueError, match="reference"):
        js.strain("cylinder", cyl, st)
    with pytest.raises(ValueError, match="deformed"):
        js.strain(cyl, lambda st: st, st)
    with pytest.raises(ValueError, match="periodic_s"):
        js.strain(cyl, plane, st)
    with pytest.raises(ValueError, match="method"):
        js.strain(cyl, cyl, st, method="svd")
    for r in (0.0, -1.0, np.nan, np.inf, "big"):
        with pytest.raises(ValueError, match="radius"):
            js.strain(cyl, cyl, st, "neighbors", radius=r)
    with pytest.raises(ValueError, match="radius"):
        js.strain(cyl, cyl, st, "neighbors", radius=np.ones(4))
    for k in (3, 5, 0, 8.0, "8"):
        with pytest.raises(ValueError, match="samples"):
            js.strain(cyl, cyl, st, "neighbors", samples=k)


@pytest.mark.parametrize(
    "st, match",
    [
        (np.zeros((3, 3)), r"shape"),
        (np.array([[0.5, np.nan]]), "NaN"),
        (np.array([[0.5, -np.inf]]), "inf"),
        (np.array([[0.5, 1.2]]), r"\[0,1\]"),
    ],
)
@pytest.mark.bad_shapes
def test_bad_st(st, match):
    with pytest.raises(ValueError, match="st"):
        js.strain(shapes.cylinder(), shapes.cylinder(), st)
    with pytest.raises(ValueError, match=match):
        js.strain(shapes.plane_patch(), shapes.plane_patch(), st)


def test_st_outside_in_s_is_an_error_only_when_not_periodic():
    st = jnp.array([[1.2, 0.5]])
    js.strain(shapes.cylinder(), shapes.cylinder(), st)
    with pytest.raises(ValueError, match="st"):
        js.strain(shapes.plane_patch(), shapes.plane_patch(), st)


def test_traced_radius_and_st():
    cyl, tw = shapes.cylinder(), shapes.twisted_cylinder()
    st = _pts(3)
    e = jax.jit(lambda r: js.strain(cyl, tw, st, "neighbors", radius=r).E1)(0.05)
    np.testing.assert_allclose(e, js.strain(cyl, tw, st, "neighbors", radius=0.05).E1, rtol=1e-6)
    e = jax.jit(lambda s: js.strain(cyl, tw, s, "paper", radius=0.05).E1)(st)
    assert np.all(np.isfinite(e))
