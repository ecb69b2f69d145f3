"""`jaxstrain.align` on two closed meshes (the sphere branch, issue 27), and `strain(...,
align="auto")` through it: a uniform stretch of a re-meshed, moved ellipsoid gives its analytic
strain."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

import jaxstrain as js
from jaxstrain._mesh._alignment import transform_words
from tests.relax.domain_cases import case
from tests.sphere_fixtures import ellipsoid, fibonacci_sphere, random_directions

AXES = np.array([1.0, 1.5, 2.0])
SCALE = 1.2  # Green-Lagrange (SCALE^2 - 1) / 2 = 0.22 in every direction
E_STRETCH = (SCALE**2 - 1) / 2


def _rotation(seed):
    Q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return Q * np.sign(np.linalg.det(Q))


def _unit(X):
    X = np.asarray(X, np.float64)
    return X / np.linalg.norm(X, axis=1, keepdims=True)


@functools.cache
def _chiral():
    """The parity suite's closed mesh (no symmetry, no mirror symmetry) and its diameter."""
    M = case("sphere").mesh
    return M, float(np.ptp(np.asarray(M.V), axis=0).max())


def _error(aligned, reference, diam):
    """Largest distance (relative to the diameter) between `aligned(uv)` and the reference's
    vertices, at the reference's vertex parameters `uv`."""
    P = np.asarray(aligned(reference.uv), np.float64)
    return float(np.linalg.norm(P - np.asarray(reference.V, np.float64), axis=1).max()) / diam


def test_an_inside_out_copy_is_aligned_through_a_reflection():
    """The faces reversed: the copy's spherical map is the reference's mirror image (measured:
    1.7 apart), so only a reflection of the sphere aligns it; the aligned mesh has the
    reference's face orientation again and `aligned(p) = deformed(R p)`."""
    M, diam = _chiral()
    inside_out = js.MeshSurface(np.asarray(M.V), np.asarray(M.F)[:, ::-1])
    assert _error(inside_out, M, diam) > 0.1
    aligned, al = js.align(M, inside_out)
    assert al.domain == "sphere" and al.reflected and not al.ambiguous and not al.mirror_3d
    assert np.linalg.det(np.asarray(al.rotation)) == pytest.approx(-1.0)
    assert _error(aligned, M, diam) < 1e-4  # measured 3.1e-6 (float32 uv)
    np.testing.assert_array_equal(np.asarray(aligned.F), np.asarray(M.F))
    p = random_directions(50, 1)
    np.testing.assert_allclose(aligned(p), inside_out(al.transform(p)), atol=1e-5 * diam)
    assert "with a reflection" in al.describe()
    d = json.loads(json.dumps(al.as_dict()))
    assert d["domain"] == "sphere" and d["reflected"] and np.asarray(d["rotation"]).shape == (3, 3)


def test_landmarks_decide_on_the_sphere_and_are_reported():
    """A renumbered copy with its map turned: vertex pairs (in each mesh's numbering) are counted
    and fit after the alignment (mismatch in radians on the sphere)."""
    M, diam = _chiral()
    V, F = np.asarray(M.V, np.float64), np.asarray(M.F)
    perm = np.random.default_rng(5).permutation(len(V))
    X = _unit(np.asarray(M.uv, np.float64) @ _rotation(6))[perm]
    moved = js.MeshSurface(V[perm] @ _rotation(7).T, np.argsort(perm)[F], X)
    ref_vertices = np.array([3, 40, 90, 150])
    pairs = np.stack([ref_vertices, np.argsort(perm)[ref_vertices]], axis=1)
    aligned, al = js.align(M, moved, landmarks=pairs)
    assert al.n_landmarks == 4 and al.landmark_max < 1e-3  # measured 8e-6 rad
    p = random_directions(50, 2)
    truth = np.asarray(M(p), np.float64) @ _rotation(7).T
    assert float(np.abs(np.asarray(aligned(p), np.float64) - truth).max()) < 1e-4 * diam


def test_sphere_alignment_arguments_are_checked():
    M, _ = _chiral()
    with pytest.raises(ValueError, match=r"criterion must be one of \('procrustes',\)"):
        js.align(M, M.with_vertices(2 * np.asarray(M.V)), criterion="affine")
    disk = case("square").mesh
    with pytest.raises(ValueError, match="share the parameter domain: it is 'sphere'"):
        js.align(M, disk)
    assert transform_words("sphere", (180.0, True, False)) == "rotation by 180.0 degrees, with a reflection"


def _green(reference, deformed, p, align="auto"):
    """`|E - E_STRETCH|` (2, n) of both principal strains at `p` (the analytic evaluator)."""
    f = js.strain(reference, deformed, p, align=align)
    return np.abs(np.stack([np.asarray(f.E1), np.asarray(f.E2)]) - E_STRETCH)


def test_strain_aligns_a_stretched_renumbered_copy_exactly():
    """The ellipsoid stretched by 1.2, rotated, moved and renumbered, its spherical map turned (a
    map follows its mesh, so without the turn the copy would need no alignment): with
    `align="auto"` the strain is the uniform stretch's to float32 rounding. The points are
    random (inside faces: at a vertex each mesh may pick another face of its ring)."""
    V, F = ellipsoid(3, AXES)
    ref = js.MeshSurface(V, F)
    perm = np.random.default_rng(0).permutation(len(V))
    Vd, Fd = SCALE * V[perm] @ _rotation(1).T + 1.0, np.argsort(perm)[F]
    turned = js.MeshSurface(Vd, Fd, _unit(np.asarray(js.MeshSurface(Vd, Fd).uv, np.float64) @ _rotation(2)))
    p = random_directions(2000, 3)
    assert np.median(_green(ref, turned, p, align=None)) > 0.1  # the identity is far off
    assert _green(ref, turned, p).max() < 1e-4  # measured 1.1e-5


def test_strain_aligns_a_stretched_remeshed_ellipsoid_to_the_uniform_stretch():
    """Another triangulation (the hull of 1000 Fibonacci points on the ellipsoid, against a
    642-vertex icosphere), stretched by 1.2, rotated, moved. The two spherical maps are
    discretised each on its own mesh, so their composition is the stretch only up to that
    discretisation: measured median |E - 0.22| 0.021 (E1) and 0.017 (E2), 90th percentile 0.040
    and 0.039, max 0.084; at 2562 against 4000 vertices median 0.013, p90 0.026 (it falls with
    the mesh size). Without alignment the median is 0.29 (E1) and 0.23 (E2)."""
    V, F = ellipsoid(3, AXES)
    ref = js.MeshSurface(V, F)
    U, F2 = fibonacci_sphere(1000)
    remeshed = js.MeshSurface(SCALE * (U * AXES) @ _rotation(1).T + np.array([2.0, -1.0, 0.5]), F2)
    p = random_directions(2000, 3)
    assert np.all(np.median(_green(ref, remeshed, p, align=None), axis=1) > 0.1)
    e = _green(ref, remeshed, p)
    assert np.all(np.median(e, axis=1) < 0.03) and np.all(np.quantile(e, 0.9, axis=1) < 0.06)
