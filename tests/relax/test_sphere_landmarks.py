"""Landmarks on closed meshes (issue 30, items 1-3 and 6; issue 26, item 4): 3D points snapped to
each mesh, vertex pairs in the input's numbering, attraction during the relaxation, frames of one
connectivity paired vertex i with vertex i, and symmetric copies decided by landmarks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import jaxstrain as js
from tests.sphere_fixtures import chiral_pair, icosphere, uv_sphere

AXES = np.array([1.0, 2.0, 3.0])  # three distinct axes: symmetric under diag(+-1, +-1, +-1)
STRETCH = 1.2  # the deformed copy is stretched uniformly: E1 = E2 = (1.2^2 - 1) / 2 = 0.22
TRUE_E = (STRETCH**2 - 1) / 2
# reference directions of four landmarks, spread so that no symmetry of the ellipsoid keeps them
DIRS = np.array([[0.6, 0.5, 0.62], [-0.3, 0.8, -0.5], [0.2, -0.7, 0.68], [-0.9, -0.2, 0.3]])
FLIP = np.diag([-1.0, -1.0, 1.0])  # a symmetry of the ellipsoid (the 180-degree turn about z)


def _ellipsoid_case(seed=0):
    """The ellipsoid as an icosphere (reference) and as a UV sphere (deformed: vertices permuted,
    rotated by Q, stretched by STRETCH, moved by t)."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    t = np.array([3.0, -1.0, 2.0])
    Vi, Fi = icosphere(3)
    Vu, Fu = uv_sphere((32, 24))
    A = Vi / np.linalg.norm(Vi, axis=1, keepdims=True) * AXES
    B = Vu / np.linalg.norm(Vu, axis=1, keepdims=True) * AXES
    perm = rng.permutation(len(B))
    B = STRETCH * B[perm] @ Q.T + t
    Fu = np.argsort(perm)[Fu]
    move = lambda X, S=np.eye(3): STRETCH * (np.asarray(X) @ S.T) @ Q.T + t  # noqa: E731, B008
    return (A, Fi), (B, Fu), move, float(np.ptp(A, axis=0).max())


def _map_error(res, move, S, diam):
    """Distance (fraction of the diameter) of the relaxed map from the copy `x -> move(S x)`."""
    P, D = np.asarray(res.ref_points, np.float64), np.asarray(res.def_points, np.float64)
    return np.linalg.norm(D - move(P, S), axis=1) / diam


def test_point_landmarks_on_closed_meshes_are_snapped_and_decide_the_copy():
    """Issue 30, item 1; issue 26, item 4. Four true point pairs that choose the symmetric copy
    `x -> move(FLIP x)`: the points are snapped to each mesh. Before, they were read as directions
    on the parameter sphere ("no rotation or reflection brings every landmark within 30 degrees")."""
    (A, Fa), (B, Fb), move, diam = _ellipsoid_case()
    ref, dfm = js.MeshSurface(A, Fa), js.MeshSurface(B, Fb)
    P = DIRS / np.linalg.norm(DIRS, axis=1, keepdims=True) * AXES
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # landmarks decide: no ambiguity warning
        res = js.relax(ref, dfm, landmarks=(P, move(P, FLIP)), grid=8, throw=False)
    assert res.alignment.n_landmarks == 4 and not res.alignment.ambiguous
    err = _map_error(res, move, FLIP, diam)
    other = min(np.median(_map_error(res, move, S, diam)) for S in (np.eye(3), np.diag([1.0, -1, -1])))
    assert np.median(err) < 0.01, np.median(err)
    assert other > 0.1  # far from the other copies
    E1, E2 = np.asarray(res.strain_after.E1), np.asarray(res.strain_after.E2)
    assert abs(np.median(E1) - TRUE_E) < 0.01 and abs(np.median(E2) - TRUE_E) < 0.01
    # a point far from its mesh is refused, naming the landmark
    far = move(P, FLIP)
    far[2] += 2.0 * diam
    with pytest.raises(ValueError, match="landmark 2: the deformed point lies .* from its mesh"):
        js.relax(ref, dfm, landmarks=(P, far), grid=8)


def _soup(V, F):
    """The mesh as a triangle soup: three vertices of its own per face (as some exporters write)."""
    return np.asarray(V)[np.asarray(F)].reshape(-1, 3), np.arange(3 * len(F)).reshape(-1, 3)


def test_vertex_landmarks_on_a_repaired_closed_mesh_use_the_input_numbering():
    """Issue 30, item 2. A triangle soup (3 x 1280 vertices, merged to 642): vertex pairs in the
    soup's numbering. Before: 'reference vertex indices out of range' for an index >= 642, and
    another vertex read for the others."""
    from jaxstrain._mesh._sphere_align import align_sphere

    (A, Fa), (B, Fb), move, diam = _ellipsoid_case()
    Vs, Fs = _soup(A, Fa)
    ref, dfm = js.MeshSurface(Vs, Fs), js.MeshSurface(B, Fb)
    assert ref.V.shape[0] == len(A) < len(Vs)
    P = DIRS / np.linalg.norm(DIRS, axis=1, keepdims=True) * AXES
    near = lambda V, X: np.argmin(np.linalg.norm(V[None] - X[:, None], axis=2), axis=1)  # noqa: E731
    iv = near(A, P)  # reference vertices; in the soup, the last corner that is each of them
    soup_idx = np.array([np.flatnonzero(np.all(Vs == A[i], axis=1)).max() for i in iv])
    assert soup_idx.max() >= len(A)
    pairs = np.stack([soup_idx, near(B, move(A[iv], FLIP))], 1)
    _, al = align_sphere(ref, dfm, pairs, warn=False)
    assert al.n_landmarks == 4 and np.degrees(al.landmark_max) < 10, np.degrees(al.landmark_max)


def test_landmarks_attract_on_the_sphere_without_a_rotation_search_on_one_template():
    """Issue 30, item 3. Frames of one parameterisation (`with_vertices`): not aligned, with
    landmarks or without (before, landmarks forced a rotation search), and the landmarks attract:
    three pairs whose partner is another vertex 3% of the diameter away. Measured at n = 8: the
    map at each landmark ends 0.07-0.26 of that offset from its partner; before (landmarks only
    choosing the alignment) 1.1-1.3."""
    V, F = icosphere(3)
    A = V * AXES
    Vd = A * [1.2, 1.0, 0.9] * (1 + 0.1 * V[:, [0]] * V[:, [2]])
    ref = js.MeshSurface(A, F)
    dfm = ref.with_vertices(Vd)
    idx = np.array([10, 200, 400])
    diam = float(np.ptp(A, axis=0).max())
    partner = np.array([np.argmin(np.abs(np.linalg.norm(Vd - Vd[i], axis=1) - 0.03 * diam)) for i in idx])
    res = js.relax(ref, dfm, landmarks=np.stack([idx, partner], 1), grid=8, throw=False)
    assert res.alignment is None and res.converged
    x = np.asarray(js.transfer_correspondence(ref, dfm, res).xyz)
    pulled = np.linalg.norm(x[idx] - Vd[partner], axis=1) / np.linalg.norm(Vd[idx] - Vd[partner], axis=1)
    assert pulled.max() < 0.5, pulled


def test_closed_frames_of_one_connectivity_built_separately_pair_vertex_i_with_vertex_i():
    """Issue 30, item 6: `MeshSurface(V0, F)` and `MeshSurface(V1, F)` built each on its own (two
    spherical maps) pair vertex i with vertex i, as `with_vertices` does and as on disks and tubes.
    Before: a rotation search over the two maps. `phi` stays in the deformed mesh's own
    parameters (the transfer to the reference vertices lands on the partner vertices)."""
    V, F = icosphere(3)
    A = V * AXES
    Vd = A * [1.2, 1.0, 0.9] * (1 + 0.1 * V[:, [0]] * V[:, [2]]) + [10.0, 0.0, 0.0]
    ref = js.MeshSurface(A, F)
    apart, shared = js.MeshSurface(Vd, F), ref.with_vertices(Vd)
    assert not np.allclose(np.asarray(apart.uv), np.asarray(ref.uv), atol=1e-3)  # two maps
    res = js.relax(ref, apart, grid=8, throw=False)
    assert res.alignment is None and res.converged
    base = js.relax(ref, shared, grid=8, throw=False)
    np.testing.assert_allclose(np.asarray(res.def_points), np.asarray(base.def_points), atol=1e-4)
    x = np.asarray(js.transfer_correspondence(ref, apart, res).xyz)
    x0 = np.asarray(js.transfer_correspondence(ref, shared, base).xyz)
    diam = float(np.ptp(A, axis=0).max())
    assert np.median(np.linalg.norm(x - x0, axis=1)) < 1e-3 * diam


def test_relax_warns_in_one_line_that_a_symmetric_shape_is_ambiguous():
    """Issue 26, item 4 (library): without landmarks the ellipsoid's symmetric copies relax to the
    same strain energy: one warning, one line, in words (with landmarks: none, see above)."""
    (A, Fa), (B, Fb), _, _ = _ellipsoid_case()
    with pytest.warns(UserWarning, match="ambiguous") as record:
        js.relax(js.MeshSurface(A, Fa), js.MeshSurface(B, Fb), grid=8, throw=False)
    msgs = [str(w.message) for w in record if "ambiguous" in str(w.message)]
    assert len(msgs) == 1 and "\n" not in msgs[0] and "symmetric" in msgs[0] and "landmarks" in msgs[0]


def test_align_sphere_finds_the_reflection_of_3d_space_of_a_mirror_image():
    """Issue 30, item 5: the Procrustes fit tried only rotations of R^3, so a mirror image of a
    chiral shape had no good fit; a reflection of R^3 is now refined too and wins, said in one
    line. The same shape unmirrored is not called a mirror image."""
    from jaxstrain._mesh._sphere_align import align_sphere

    (A, Fi), (B, Fu) = chiral_pair()
    ref = js.MeshSurface(A, Fi)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, al = align_sphere(ref, js.MeshSurface(B, Fu))
    assert not al.mirror_3d
    with pytest.warns(UserWarning, match="is a mirror image of the reference") as record:
        _, mirrored = align_sphere(ref, js.MeshSurface(B * [-1.0, 1.0, 1.0], Fu))
    assert mirrored.mirror_3d and len(record) == 1 and mirrored.score < 0.5 * mirrored.runner_up


def test_a_mirror_image_of_an_asymmetric_closed_shape_relaxes_to_zero_strain():
    """Issue 30, item 5: the deformed surface is an isometric reflection (E = 0) of a chiral
    shape, meshed another way. Measured before: Procrustes 0.153, |E| 95th percentile 0.124, the
    map 0.26 of the length off, and a warning calling it "a symmetric shape"."""
    (A, Fi), (B, Fu) = chiral_pair()
    ref = js.MeshSurface(A, Fi)
    with pytest.warns(UserWarning, match="mirror image") as record:
        res = js.relax(ref, js.MeshSurface(B * [-1.0, 1.0, 1.0], Fu), grid=8, throw=False)
    assert len([w for w in record if "mirror" in str(w.message)]) == 1
    assert not [w for w in record if "symmetric" in str(w.message)]
    assert res.alignment.mirror_3d
    E = np.abs(np.r_[np.asarray(res.strain_after.E1), np.asarray(res.strain_after.E2)])
    assert np.percentile(E, 95) < 0.02
    P, D = np.asarray(res.ref_points), np.asarray(res.def_points)
    err = np.linalg.norm(D - P * [-1.0, 1.0, 1.0], axis=1) / float(np.ptp(A, axis=0).max())
    assert np.median(err) < 0.01, np.median(err)
