"""Relaxation on the sphere: the exact map is a fixed point, a reparameterised star relaxes back
to the truth (the sphere's Fig. 8), one ellipsoid meshed two ways, the hierarchy, pins, the
result's map, bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain import shapes
from jaxstrain._surfaces._surface import reparameterize
from tests.sphere_fixtures import icosphere, random_directions, uv_sphere

_twist = shapes.sphere_twist()  # a twist about z by 0.15 z rad, then a 0.05 rad tilt about x
_twist_inverse = shapes.sphere_twist(inverse=True)


STAR = shapes.star_sphere(1.0, 0.2, 6, domain="sphere")


def test_the_exact_map_is_a_fixed_point():
    """Paper Fig. 1's star mapped to itself: the identity has zero strain and does not move."""
    res = js.relax(STAR, STAR, grid=8)
    assert res.converged and res.iterations[0] <= 3
    assert res.st.shape == res.phi.shape == (6 * 64, 3)
    assert np.abs(np.asarray(res.phi - res.st)).max() < 1e-6
    assert np.abs(np.asarray(res.strain_after.E1)).max() < 1e-5
    assert res.alignment is None  # parametric surfaces share the domain as written


def test_fig1_star_is_relaxed_toward_even_strain():
    """Sphere -> star: the radial map's strain varies around the equator; relaxation (minimise the
    change in strain) spreads it, so the exact map is not its fixed point on a closed surface:
    measured at n = 8, energy 0.036 -> 0.019 and variation 0.016 -> 0.0022 in 61 iterations."""
    res = js.relax(shapes.sphere(1.0, domain="sphere"), STAR, grid=8, max_iterations=100, throw=False)
    assert res.result in (0, 4)
    e0, e1 = np.asarray(res.history.energy)[[0, -1]]
    v0 = float(res.history.variation[0])
    assert e1 < 0.7 * e0 and float(res.history.variation.min()) < 0.2 * v0


@pytest.mark.slow
def test_reparameterised_star_relaxes_back_to_the_truth():
    """The sphere's Fig. 8: the star seen through a twist and a tilt relaxes to the true map.
    Measured at n = 12: max error 8e-6 from 0.14. Holding the rotations (`keep_rotation`) keeps
    the tilt instead (max error 0.075): the rotations are neutral only for a symmetric shape."""
    dfm = reparameterize(STAR, _twist)
    res = js.relax(STAR, dfm, grid=12)  # 8 under-resolves the 6 lobes (max error 0.12)
    truth = jax.vmap(_twist_inverse)(res.st)
    err = np.linalg.norm(np.asarray(STAR(res.phi) - STAR(truth)), axis=1)
    err0 = np.linalg.norm(np.asarray(STAR(res.st) - STAR(truth)), axis=1)
    assert err0.max() > 0.1 and err.max() < 1e-4
    assert np.abs(np.asarray(res.strain_after.E1)).max() < 1e-3
    # the map at arbitrary points: the grid points give phi back, others interpolate it
    assert np.abs(np.asarray(res.map(res.st) - res.phi)).max() < 1e-5
    P = jnp.asarray(random_directions(200, seed=1), jnp.float32)
    off = np.linalg.norm(np.asarray(res.map(P) - jax.vmap(_twist_inverse)(P)), axis=1)
    assert off.max() < 5e-3  # piecewise-linear interpolation on a 12 x 12 x 6 grid
    # two levels (n = 6, 12) reach the same map
    res2 = js.relax(STAR, dfm, grid=12, levels=2)
    assert res2.iterations[0] > 0 and np.abs(np.asarray(res2.phi - res.phi)).max() < 1e-4


def test_pins_hold_their_grid_points():
    dfm = reparameterize(STAR, shapes.sphere_twist(0.1, 0.0))
    pins = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    res = js.relax(STAR, dfm, grid=8, pins=pins, throw=False)
    idx = np.argmax(pins @ np.asarray(res.st).T, axis=1)
    assert np.abs(np.asarray(res.phi)[idx] - np.asarray(res.st)[idx]).max() < 1e-6
    assert np.abs(np.asarray(res.phi - res.st)).max() > 1e-3  # the others moved


def _two_meshings(shape_fn, seed=0):
    """An icosphere and a UV sphere of one shape, the second permuted and moved rigidly."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    t = np.array([3.0, -1.0, 2.0])
    Vi, Fi = icosphere(4)
    Vu, Fu = uv_sphere((48, 32))
    A = shape_fn(Vi / np.linalg.norm(Vi, axis=1, keepdims=True))
    B = shape_fn(Vu / np.linalg.norm(Vu, axis=1, keepdims=True))
    perm = rng.permutation(len(B))
    B = B[perm] @ Q.T + t
    Fu = np.argsort(perm)[Fu]
    return js.MeshSurface(A, Fi), js.MeshSurface(B, Fu), Q, t, float(np.ptp(A, axis=0).max())


@pytest.mark.slow
def test_one_ellipsoid_meshed_two_ways():
    """Default calls. The ellipsoid (1, 2, 4) is symmetric under diag(+-1, +-1, +-1), so the truth
    is the rigid motion up to those 8 maps (all strain-free; without landmarks nothing can choose).
    Measured: error 0.12% (median) / 0.42% (max) of the diameter, median |E1|, |E2| 0.0031, 0.0027
    (before: 0.025), 78 iterations; 4 alternative alignments relaxed on n = 8 to 1.3e-5, 1.4e-5,
    1.4e-5, 4.4e-6."""
    ref, dfm, Q, t, diam = _two_meshings(lambda U: U * [1.0, 2.0, 4.0])
    res = js.relax(ref, dfm)  # may warn that the alignment is ambiguous: the shape is symmetric
    assert res.alignment.decided_by == "relaxation"  # the Procrustes alternatives were close
    P, D = np.asarray(res.ref_points), np.asarray(res.def_points)
    signs = np.array(np.meshgrid([1, -1], [1, -1], [1, -1])).T.reshape(-1, 3)
    err = min((np.linalg.norm(D - (P * s) @ Q.T - t, axis=1) / diam for s in signs), key=np.median)
    assert np.median(err) < 0.01 and err.max() < 0.01
    assert np.median(np.abs(np.asarray(res.strain_after.E1))) <= 0.01
    assert np.median(np.abs(np.asarray(res.strain_after.E2))) <= 0.01
    # the correspondence carries the reference vertices onto the deformed mesh
    c = js.transfer_correspondence(ref, dfm, res)
    assert bool(np.all(np.asarray(c.inside)))
    # through the map alone (what the transfer compiles: keyed by the grid, not by the run)
    x = random_directions(50)
    np.testing.assert_array_equal(np.asarray(res.map_only().map(x)), np.asarray(res.map(x)))
    lean = js.transfer_correspondence(ref, dfm, res.map_only().map)
    np.testing.assert_array_equal(np.asarray(lean.xyz), np.asarray(c.xyz))


@pytest.mark.slow
def test_an_asymmetric_shape_meshed_two_ways_relaxes_to_the_truth():
    """No symmetry to hide behind (the xy and z^3 terms alone keep a 180-degree turn about z;
    the x term breaks it): the rigid motion itself. Measured: 0.029% / 0.069% of the diameter,
    median |E1|, |E2| 0.00045, 0.00062 (before: 0.013), 87 iterations."""
    ref, dfm, Q, t, diam = _two_meshings(
        lambda U: U * [1.0, 1.5, 2.5] * (1 + 0.15 * U[:, [0]] * U[:, [1]] + 0.1 * U[:, [2]] ** 3 + 0.1 * U[:, [0]])
    )
    res = js.relax(ref, dfm)
    assert not res.alignment.ambiguous
    P, D = np.asarray(res.ref_points), np.asarray(res.def_points)
    err = np.linalg.norm(D - P @ Q.T - t, axis=1) / diam
    assert err.max() < 0.01
    assert np.median(np.abs(np.asarray(res.strain_after.E1))) <= 0.01
    # the map at the reference vertices (in the deformed mesh's own parameters)
    c = js.transfer_correspondence(ref, dfm, res)
    V = np.asarray(ref.V)
    assert np.median(np.linalg.norm(np.asarray(c.xyz) - V @ Q.T - t, axis=1)) / diam < 0.01


def test_similarity_on_the_sphere():
    """A uniform scale by k: the distance is the energy `2 ((k^2 - 1) / 2)^2` (measured 0.022050
    against 0.022050 at n = 8)."""
    a, b = shapes.sphere(1.0, domain="sphere"), shapes.sphere(1.1, domain="sphere")
    assert float(js.similarity(a, b, grid=8)) == pytest.approx(2 * ((1.1**2 - 1) / 2) ** 2, rel=1e-3)
    # relaxed_energy runs on the sphere too (issue 27): the same number
    assert float(js.relaxed_energy(a, b, grid=8)) == pytest.approx(float(js.similarity(a, b, grid=8)), rel=1e-4)


def test_bad_input_on_the_sphere():
    sph = shapes.sphere(domain="sphere")
    with pytest.raises(ValueError, match="share the parameter domain"):
        js.relax(sph, shapes.sphere())
    with pytest.raises(ValueError, match="cells per face side"):
        js.relax(sph, sph, grid=(16, 16))
    with pytest.raises(ValueError, match="no boundary"):
        js.relax(sph, sph, boundary="fixed")
    with pytest.raises(ValueError, match="solver must be"):
        js.relax(sph, sph, solver="newton")
    with pytest.raises(ValueError, match="unit 3-vectors"):
        js.relax(sph, sph, grid=8, pins=np.array([[0.5, 0.5]]))
    with pytest.raises(ValueError, match="too many"):
        js.relax(sph, sph, grid=8, levels=3)


def _remeshed(V, F, seed=0):
    """Another triangulation of the same surface (Loop-upsampled, then decimated back to about the
    face count), its vertices permuted."""
    import igl

    Vu, Fu = igl.upsample(V, F, 1)
    out = igl.decimate(Vu, Fu, int(len(F) * 1.1))
    Vd, Fd = np.asarray(out[0]), np.asarray(out[1])
    perm = np.random.default_rng(seed).permutation(len(Vd))
    return Vd[perm], np.argsort(perm)[Fd]


@pytest.mark.slow
def test_capped_lv_between_two_frames_beats_closest_point():
    """The LV endocardium (valve holes capped) at frames 000 and 004, frame 004 re-meshed and
    permuted. The template correspondence (vertex i <-> vertex i of the original frames) is the
    truth. Measured (default grid n = 8, 69 iterations): median distance from it 1.21 mm after
    relax (aligned start 1.24 mm) against 3.02 mm for the closest point; 90th percentile 3.9
    against 7.1 mm. (Frames 000 -> 008, the larger deformation: relax 4.87 mm, start 5.79 mm,
    closest point 4.36 mm: the median does not beat the closest point there; the 90th
    percentile does, 7.6 against 9.4 mm.)"""
    import igl

    from tests.sphere_fixtures import capped_lv, load_lv

    V0, F0 = capped_lv(0, frame=0)
    V4, F4 = capped_lv(0, frame=4)
    Vd, Fd = _remeshed(V4, F4)
    nv = len(load_lv(0)[0])  # the original vertices (the cap centres come after them)
    truth = V4[:nv]
    _, _, C = igl.point_mesh_squared_distance(V0[:nv], Vd, Fd)
    closest = np.median(np.linalg.norm(C - truth, axis=1))
    ref, dfm = js.MeshSurface(V0, F0), js.MeshSurface(Vd, Fd)
    res = js.relax(ref, dfm)
    xyz = np.asarray(js.transfer_correspondence(ref, dfm, res).xyz)[:nv]
    relaxed = np.median(np.linalg.norm(xyz - truth, axis=1))
    assert relaxed < closest
