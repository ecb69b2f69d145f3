"""The paper's shapes: dimensions, periodicity, regularity where promised."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxstrain import shapes


def _grid(n=7, lo=0.0, hi=1.0):
    s, t = np.meshgrid(np.linspace(lo, hi, n), np.linspace(lo, hi, n), indexing="ij")
    return jnp.asarray(np.stack([s, t], -1))


def test_cylinder_dimensions_and_periodicity():
    cyl = shapes.cylinder(1.5, 4.0)
    p = np.asarray(cyl(_grid()))
    np.testing.assert_allclose(np.hypot(p[..., 0], p[..., 1]), 1.5, rtol=1e-5)
    assert p[..., 2].min() == pytest.approx(0.0) and p[..., 2].max() == pytest.approx(4.0)
    np.testing.assert_allclose(cyl(jnp.array([0.0, 0.3])), cyl(jnp.array([1.0, 0.3])), atol=1e-5)


def test_bent_cylinder_is_torus_section():
    r, L, Rb = 0.5, 2.0, 3.0
    p = np.asarray(shapes.bent_cylinder(r, L, Rb)(_grid()))
    # distance from the bend's centreline circle (centre (-Rb, ., 0), in the x-z plane) is r
    rho = np.hypot(p[..., 0] + Rb, p[..., 2])
    np.testing.assert_allclose(np.hypot(rho - Rb, p[..., 1]), r, rtol=1e-5)
    np.testing.assert_allclose(
        shapes.bent_cylinder(r, L, Rb)(_grid()[:, :1]), shapes.cylinder(r, L)(_grid()[:, :1]), atol=1e-5
    )


def test_twisted_cylinder_turns_rings():
    p = np.asarray(shapes.twisted_cylinder(1.0, 2.0, 0.7)(jnp.array([[0.0, 1.0]])))
    np.testing.assert_allclose(p[0, :2], [np.cos(0.7), np.sin(0.7)], atol=1e-6)
    bt = shapes.bent_twisted_cylinder(1.0, 2.0, 3.0, 0.0)(_grid())
    np.testing.assert_allclose(bt, shapes.bent_cylinder(1.0, 2.0, 3.0)(_grid()), atol=1e-5)


def test_spheres_and_ellipsoids():
    g = _grid()
    np.testing.assert_allclose(np.linalg.norm(shapes.sphere(2.0)(g), axis=-1), 2.0, rtol=1e-5)
    e = np.asarray(shapes.ellipsoid(1.0, 2.0, 3.0)(g))
    np.testing.assert_allclose(np.sum((e / [1.0, 2.0, 3.0]) ** 2, -1), 1.0, rtol=1e-5)
    cap = np.asarray(shapes.sphere_patch(2.0, 0.5)(g))
    np.testing.assert_allclose(np.linalg.norm(cap, axis=-1), 2.0, rtol=1e-5)
    np.testing.assert_allclose(shapes.sphere_patch(2.0)(jnp.array([0.5, 0.5])), [0, 0, 2.0], atol=1e-6)
    ecap = np.asarray(shapes.ellipsoid_patch(1.0, 2.0, 3.0)(g))
    np.testing.assert_allclose(np.sum((ecap / [1.0, 2.0, 3.0]) ** 2, -1), 1.0, rtol=1e-5)
    # the patch is regular at the pole: a non-degenerate Jacobian
    J = np.asarray(shapes.sphere_patch(1.0).jacobian(jnp.array([0.5, 0.5])))
    assert abs(np.linalg.det(J.T @ J)) > 1e-3


def test_star_sphere_radius():
    g = _grid(9, 0.1, 0.9)
    p = np.asarray(shapes.star_sphere(1.0, 0.2, 6)(g))
    r = np.linalg.norm(p, axis=-1)
    s, t = np.asarray(g[..., 0]), np.asarray(g[..., 1])
    np.testing.assert_allclose(r, 1 + 0.2 * np.cos(12 * np.pi * s) * np.sin(np.pi * t) ** 2, rtol=1e-5)


def test_skew_fixes_rings_and_moves_interior():
    phi = shapes.skew(0.08, 0.05, periodic_s=True)
    for s in (0.1, 0.6):
        np.testing.assert_allclose(phi(jnp.array([s, 0.0])), [s, 0.0], atol=1e-7)
        np.testing.assert_allclose(phi(jnp.array([s, 1.0])), [s, 1.0], atol=1e-6)
    assert np.abs(np.asarray(phi(jnp.array([0.25, 0.5]))) - [0.25, 0.5]).max() > 0.04
    cyl = shapes.cylinder()
    sk = shapes.skewed(cyl)
    g = _grid()
    np.testing.assert_allclose(np.hypot(*np.asarray(sk(g))[..., :2].transpose(2, 0, 1)), 1.0, rtol=1e-5)
    # non-periodic skew keeps the whole boundary of the square
    phi2 = shapes.skew(0.05, 0.05, periodic_s=False)
    np.testing.assert_allclose(phi2(jnp.array([0.0, 0.5])), [0.0, 0.5], atol=1e-7)
    np.testing.assert_allclose(phi2(jnp.array([1.0, 0.5])), [1.0, 0.5], atol=1e-6)
