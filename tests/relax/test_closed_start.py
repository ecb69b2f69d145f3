"""Two independently parameterised closed meshes of an elongated shape: their spherical maps are
far from a rotation of each other, so the relaxation starts from the closest points where those
strain less than the rotation start (`_sphere_start._less_strained_start`)."""

import warnings

import numpy as np
import pytest

import jaxstrain
from tests.align_cases import remesh, scramble


def _capsule():
    import trimesh

    m = trimesh.creation.capsule(height=3.0, radius=1.0, count=[24, 24])
    V = np.asarray(m.vertices, float)
    x, y, z = V.T
    bump = 1 + 0.3 * np.exp(-((z - 1.0) ** 2 + (x - 1.0) ** 2 + y**2) / 0.3)  # no symmetry left
    return V * bump[:, None], np.asarray(m.faces, np.int64)


def _pair():
    """The capsule and a re-meshed, permuted, moved copy: `(V, ref, dfm, home)`."""
    V, F = _capsule()
    W, G = remesh(V, F)
    Wm, Gm, _, home = scramble(W, G, np.random.default_rng(1), translation=10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return V, jaxstrain.MeshSurface(V, F), jaxstrain.MeshSurface(Wm, Gm), home


def test_closest_point_params_of_an_overlaid_copy_are_the_copy():
    from jaxstrain._mesh._closest_start import closest_point_params, orthogonal_fit
    from jaxstrain._mesh._sphere_align import align_sphere

    V, ref, dfm, home = _pair()
    _, al = align_sphere(ref, dfm, None, warn=False)
    x = np.asarray(ref.uv, float)
    phi = closest_point_params(ref, dfm, al.rotation, x)
    err = np.linalg.norm(home(np.asarray(dfm(phi), float)) - V, axis=1)
    assert np.median(err) < 0.1  # of a length of 5 (the best rotation of the maps: 0.34 rad)
    Q = orthogonal_fit(x, phi)
    np.testing.assert_allclose(Q @ Q.T, np.eye(3), atol=1e-9)


def test_rigid_fit_finds_a_rigid_motion_in_few_batched_queries():
    """The capsule and a copy of it turned by 100 degrees about its long axis and moved: the fit
    (from the principal axes; the alignment's start given as the identity, far off) recovers
    the motion, asking the mesh's closest points 22 times (one query per round for all starts;
    440 before, one per start and round)."""
    from jaxstrain._mesh._closest_start import _closest_points, rigid_fit

    V, F = _capsule()
    a = np.radians(100.0)
    Q = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    W = V @ Q.T + [2.0, -1.0, 0.5]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref, dfm = jaxstrain.MeshSurface(V, F), jaxstrain.MeshSurface(W, F)
    Vd, Fd = np.asarray(dfm.V, float), np.asarray(dfm.F, np.int64)  # dfm.V: centred (dfm.origin)
    closest, calls = _closest_points(Vd, Fd), []

    def counted(X):
        calls.append(len(X))
        return closest(X)

    A, b = rigid_fit(ref, dfm, np.eye(3), counted)
    P = np.asarray(ref.V, float)
    moved = P @ A.T + b + (0.0 if dfm.origin is None else np.asarray(dfm.origin))
    truth = (P + (0.0 if ref.origin is None else np.asarray(ref.origin))) @ Q.T + [2.0, -1.0, 0.5]
    assert np.abs(moved - truth).max() < 1e-3  # of a length of 5
    assert len(calls) == 22 and max(calls) == 25 * 128


@pytest.mark.slow
def test_remeshed_moved_capsule_relaxes_near_the_truth():
    """Measured: from the rotation start the relaxation ended a median 4.46 (of a length of 5) from
    the truth, with E1 median 0.15 on an isometric copy; from the closest points 0.28 (0.24 with
    the unbatched rigid fit before)."""
    V, ref, dfm, home = _pair()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = jaxstrain.relax(ref, dfm, throw=False)
    assert result.converged
    xyz = home(np.asarray(jaxstrain.transfer_correspondence(ref, dfm, result).xyz, float))
    assert np.median(np.linalg.norm(xyz - V, axis=1)) < 0.5


def _bend(V, kappa=0.2, bulge=0.1):
    """The capsule bent about an axis parallel to y at radius 1 / kappa, and bulged around z = 0."""
    x, y, z = V.T
    r = 1 + bulge * np.exp(-(z**2) / 0.8)
    x, y = x * r, y * r
    R = 1 / kappa
    th = z / R
    return np.stack([-((R - x) * np.cos(th) - R), y, (R - x) * np.sin(th)], 1)


@pytest.mark.slow
def test_bent_capsule_remeshed_is_said_to_be_ambiguous_and_landmarks_decide():
    """Issue 26: a closed non-convex surface that deforms (the capsule bent and bulged, re-meshed,
    permuted, moved). Four alignments have close Procrustes scores (0.273 .. 0.279). Relaxed
    coarsely, each from the start `relax` would take from it (its closest points), they reach
    0.031 (the true one), 0.039, 0.034 and 0.028 (an end-to-end copy): a near tie, and the
    result must say so (before: from the rotations alone, 0.069, 0.063, 0.078, 0.048, the copy
    kept 4.4 of a length of 5 from the truth, no warning). The tie is real by the method's
    measure: on the n = 8 grid the true map has energy 0.040 and variation 5.9e-3, the maps
    relaxed from the true candidate and from the copy 0.031 / 1.9e-3 and 0.030 / 1.8e-3. Two
    landmark pairs (the capsule's ends) decide: a median 0.34 from the truth."""
    V, F = _capsule()
    W = _bend(V)
    Wr, Gr = remesh(W, F)
    Wm, Gm, _, home = scramble(Wr, Gr, np.random.default_rng(1), translation=5.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref, dfm = jaxstrain.MeshSurface(V, F), jaxstrain.MeshSurface(Wm, Gm)
    with pytest.warns(UserWarning, match="ambiguous"):
        result = jaxstrain.relax(ref, dfm, throw=False)
    assert result.converged and result.alignment.ambiguous
    err = np.linalg.norm(home(np.asarray(jaxstrain.transfer_correspondence(ref, dfm, result).xyz, float)) - W, axis=1)
    assert np.median(err) > 1.0  # the copy (were it near the truth, the warning would be noise)
    Wh = home(Wm)
    ends = [int(np.argmax(V[:, 2])), int(np.argmin(V[:, 2]))]
    pairs = np.array([[i, int(np.argmin(np.linalg.norm(Wh - W[i], axis=1)))] for i in ends])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = jaxstrain.relax(ref, dfm, landmarks=pairs, throw=False)
    assert result.converged
    xyz = home(np.asarray(jaxstrain.transfer_correspondence(ref, dfm, result).xyz, float))
    assert np.median(np.linalg.norm(xyz - W, axis=1)) < 0.5
