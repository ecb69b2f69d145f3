"""Strain on the sphere domain: paper Fig. 1 (sphere -> star) against its closed form, the three
evaluators, meshes parameterised on the sphere, face_to_vertex on a closed mesh, bad input."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain import shapes
from jaxstrain._mesh._closed import SUPPORTED_CLOSED
from jaxstrain._surfaces._sphere import chart, tangent_frame
from tests.sphere_fixtures import icosphere, random_directions, torus

R, A, K = 1.5, 0.2, 6  # radius, star amplitude, lobes


def star_strain(P, a=A, k=K):
    """Closed form of sphere(R) -> star_sphere(R, a, k) (`shapes.star_sphere_strain`): the radial
    map `p -> h(p) p` has `C = h^2 I + grad h grad h^T`, so `E = (h^2 + |grad h|^2 - 1) / 2` and
    `(h^2 - 1) / 2`, with `h = 1 + a cos(k lon) sin^2(colat)`."""
    return tuple(np.asarray(x) for x in shapes.star_sphere_strain(P, a, k))


@pytest.fixture(scope="module")
def points():
    P = random_directions(3000, seed=11)
    return np.vstack([P, [[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0, 1.0, 0]]])  # poles, cube-face centres


def test_fig1_analytic_matches_the_closed_form(points):
    ref = shapes.sphere(R, domain="sphere")
    dfm = shapes.star_sphere(R, A, K, domain="sphere")
    assert ref.domain == dfm.domain == "sphere"
    f = js.strain(ref, dfm, points)
    E1, E2 = star_strain(points)
    # measured (float32): 1.8e-6, 5e-7
    assert np.abs(np.asarray(f.E1) - E1).max() < 2e-5
    assert np.abs(np.asarray(f.E2) - E2).max() < 2e-5
    # ridges stretch, creases compress (paper Fig. 1)
    eq = np.abs(points[:, 2]) < 0.2
    assert np.asarray(f.E2)[eq].min() < -0.1 and np.asarray(f.E1)[eq].max() > 0.2


@pytest.mark.parametrize("method", ["neighbors", "paper"])
def test_fig1_sampled_evaluators_match_analytic(points, method):
    ref = shapes.sphere(R, domain="sphere")
    dfm = shapes.star_sphere(R, A, K, domain="sphere")
    points = points[-500:]
    exact = js.strain(ref, dfm, points)
    f = js.strain(ref, dfm, points, method=method)
    # O(radius^2) with the default radius (1% of the local scale); measured 7.7e-4 / 7.1e-4
    assert np.abs(np.asarray(f.E1 - exact.E1)).max() < 3e-3
    assert np.abs(np.asarray(f.E2 - exact.E2)).max() < 3e-3
    if method == "paper":
        return  # in float32 a smaller circle gains nothing there (rounding of short edges)
    # a smaller circle converges to the analytic strain
    g = js.strain(ref, dfm, points, method=method, radius=0.002 * R)
    assert np.abs(np.asarray(g.E1 - exact.E1)).max() < 0.2 * np.abs(np.asarray(f.E1 - exact.E1)).max()


def test_ellipsoid_forms_agree_with_the_strip_forms():
    """The sphere-domain ellipsoid is the strip-domain one at the same points."""
    st = np.random.default_rng(0).uniform([0, 0.1], [1, 0.9], size=(200, 2))
    lon, colat = 2 * np.pi * st[:, 0], np.pi * st[:, 1]
    P = np.stack([np.sin(colat) * np.cos(lon), np.sin(colat) * np.sin(lon), np.cos(colat)], 1)
    for make in (lambda d: shapes.ellipsoid(1.0, 2.0, 3.0, domain=d), lambda d: shapes.star_sphere(domain=d)):
        a = np.asarray(make("strip")(st))
        b = np.asarray(make("sphere")(P))
        assert np.abs(a - b).max() < 1e-5
    with pytest.raises(ValueError, match="domain"):
        shapes.sphere(domain="square")


def test_parametric_jacobian_is_along_the_canonical_frame():
    P = jnp.asarray(random_directions(50, seed=3), jnp.float32)
    surf = shapes.ellipsoid(1.0, 2.0, 3.0, domain="sphere")
    J = surf.jacobian(P)
    T = tangent_frame(P)
    assert np.allclose(np.asarray(J), np.asarray(jnp.array([1.0, 2.0, 3.0])[:, None] * T), atol=1e-5)
    # chart_points: to first order along the Jacobian
    d = 1e-3 * jnp.ones((50, 1, 2))
    q = surf(surf.chart_points(P, d))[:, 0]
    lin = surf(P) + jnp.einsum("nij,nj->ni", J, d[:, 0])
    assert np.abs(np.asarray(q - lin)).max() < 1e-5


def test_jit_grad_vmap_on_the_sphere():
    P = jnp.asarray(random_directions(20, seed=4), jnp.float32)

    def mean_e1(a):
        dfm = js.ParametricSurface(lambda p: shapes._star_factor(p, a, 4) * p, domain="sphere")
        return jnp.mean(js.strain(shapes.sphere(domain="sphere"), dfm, P).E1)

    g = jax.grad(mean_e1)(0.1)
    h = 1e-3
    fd = (mean_e1(0.1 + h) - mean_e1(0.1 - h)) / (2 * h)
    assert np.isfinite(g) and abs(g - fd) < 2e-3 * max(1.0, abs(fd))
    v = jax.vmap(lambda p: js.strain(shapes.sphere(domain="sphere"), shapes.star_sphere(domain="sphere"), p).E1)(P)
    assert v.shape == (20,)


# -------------------------------------------------------------------------------------------------
# meshes on the sphere


@pytest.fixture(scope="module")
def sphere_meshes():
    V, F = icosphere(4)
    ref = js.MeshSurface(V, F)
    th = np.arctan2(V[:, 1], V[:, 0])
    h = 1 + A * np.cos(K * th) * (1 - V[:, 2] ** 2)
    return V, F, ref, ref.with_vertices(V * h[:, None])


def test_mesh_on_the_sphere(sphere_meshes):
    V, F, ref, _ = sphere_meshes
    assert ref.domain == "sphere" and ref.uv.shape == (len(V), 3)
    assert np.allclose(np.linalg.norm(np.asarray(ref.uv), axis=1), 1.0, atol=1e-6)
    # the vertices' own parameters give the vertices back
    assert np.abs(np.asarray(ref(ref.uv)) - V).max() < 1e-5
    face, bary, inside = ref.locate(ref.uv[F[:, 0]] * 0.5 + ref.uv[F[:, 1]] * 0.3 + ref.uv[F[:, 2]] * 0.2)
    assert np.asarray(inside).all() and np.array_equal(np.asarray(face), np.arange(len(F)))
    smooth = ref.to_grid_surface()  # one bicubic patch per cube face, through the mesh's samples
    assert smooth.domain == "sphere"
    assert np.abs(np.asarray(smooth(ref.uv)) - V).max() < 0.01


def test_mesh_jacobian_matches_finite_differences(sphere_meshes):
    _, F, ref, dfm = sphere_meshes
    X = np.asarray(ref.uv)
    c = X[F].mean(axis=1)
    P = jnp.asarray(c / np.linalg.norm(c, axis=1, keepdims=True), jnp.float32)  # face centres
    J = np.asarray(dfm.jacobian(P))
    h = 1e-4
    for k in range(2):
        y = np.zeros((len(F), 2), np.float32)
        y[:, k] = h
        fd = (np.asarray(dfm(chart(P, y))) - np.asarray(dfm(chart(P, -y)))) / (2 * h)
        err = np.linalg.norm(fd - J[:, :, k], axis=1) / np.linalg.norm(fd, axis=1)
        assert np.median(err) < 2e-3  # measured 3e-5 (float32 differences of a small step)


def test_mesh_strain_on_the_sphere_is_the_per_face_strain(sphere_meshes):
    V, F, ref, dfm = sphere_meshes
    X = np.asarray(ref.uv)
    c = X[F].mean(axis=1)
    P = c / np.linalg.norm(c, axis=1, keepdims=True)
    f = js.strain(ref, dfm, P)
    g = js.mesh_strain(V, np.asarray(dfm.V), F)
    assert np.abs(np.asarray(f.E1 - g.E1)).max() < 1e-4
    assert np.abs(np.asarray(f.E2 - g.E2)).max() < 1e-4
    # and near the closed form of the smooth star (discretisation error of a 5120-face mesh)
    E1, E2 = star_strain(np.asarray(V)[F].mean(axis=1) / np.linalg.norm(np.asarray(V)[F].mean(axis=1), axis=1)[:, None])
    assert np.median(np.abs(np.asarray(g.E1) - E1)) < 0.02
    # face_to_vertex on a closed mesh
    e1v = np.asarray(js.face_to_vertex(g.E1, V, F))
    assert e1v.shape == (len(V),) and np.isfinite(e1v).all()
    # the sampled evaluators run on meshes on the sphere too
    for method in ("neighbors", "paper"):
        h = js.strain(ref, dfm, P, method=method, radius=0.002)
        assert np.median(np.abs(np.asarray(h.E1 - f.E1))) < 1e-3


def test_two_meshings_of_the_sphere_domain_compose_with_parametric(sphere_meshes):
    """A mesh on the sphere and a parametric surface on the sphere share the domain."""
    V, F, ref, _ = sphere_meshes
    dfm = shapes.sphere(2.0, domain="sphere")
    X = np.asarray(ref.uv)
    f = js.strain(ref, dfm, X[:100])
    assert np.isfinite(np.asarray(f.E1)).all()


# -------------------------------------------------------------------------------------------------
# bad input


def test_domains_must_match_and_points_must_be_unit_vectors(sphere_meshes):
    ref = shapes.sphere(domain="sphere")
    with pytest.raises(ValueError, match="'sphere' for reference and 'strip' for deformed"):
        js.strain(ref, shapes.sphere(), np.array([[0.0, 0.0, 1.0]]))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        js.strain(ref, ref, np.array([[0.5, 0.5]]))
    with pytest.raises(ValueError, match="unit 3-vectors"):
        js.strain(ref, ref, np.array([[0.0, 0.0, 2.0]]))
    with pytest.raises(ValueError, match="domain"):
        js.ParametricSurface(lambda p: p, domain="torus")
    with pytest.raises(ValueError, match="shape \\(3,\\)"):
        js.ParametricSurface(lambda p: p[:2], domain="sphere")


def test_closed_meshes_that_are_not_spheres_are_refused():
    V, F = torus()
    with pytest.raises(ValueError, match=r"genus 1.*" + re.escape(SUPPORTED_CLOSED)):
        js.MeshSurface(V, F)
    V, F = icosphere(1)
    with pytest.raises(ValueError, match=r"2 connected components.*" + re.escape(SUPPORTED_CLOSED)):
        js.MeshSurface(np.vstack([V, V + 3.0]), np.vstack([F, F + len(V)]))
    fin = np.vstack([F, [[F[0, 0], F[0, 1], len(V)]]])
    with pytest.raises(ValueError, match=r"non-manifold"):
        js.MeshSurface(np.vstack([V, [[3.0, 3.0, 3.0]]]), fin)
    with pytest.raises(ValueError, match="open meshes"):
        js.MeshSurface(V, F, periodic_s=True)
    X = V / np.linalg.norm(V, axis=1, keepdims=True)
    X[0] = -X[0]
    with pytest.raises(ValueError, match="not a bijective map onto the sphere"):
        js.MeshSurface(V, F, uv=X)
