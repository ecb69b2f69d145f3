"""`align` and landmarks (issue 16): independently parameterised meshes brought onto one
parameter domain.

Analytic references: cylinders with known material coordinates (an exact shift / reflection /
loop swap to recover); invariants (a rigid motion and a uniform scale of either mesh); the real
LV frames cut into one tube or a wall patch, one frame re-meshed, its vertices permuted and the
mesh moved rigidly (tests/align_cases.py).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import jaxstrain
from jaxstrain import Alignment, MeshSurface, align
from jaxstrain._mesh._align_score import CRITERIA, circ
from jaxstrain._mesh._align_search import AMBIGUOUS_GAP, LANDMARK_TOL
from jaxstrain._mesh._landmarks import landmark_features
from tests.align_cases import (
    cylinder_case,
    cylinder_point,
    lv_disk_case,
    lv_tube_case,
    median_error,
    periodic_grid_mesh,
    random_rigid,
    scramble,
    true_pairs,
)


def _surfaces(case):
    return case, MeshSurface(*case["ref"]), MeshSurface(*case["dfm"])


@pytest.fixture(scope="module")
def lv_tube():
    """LV tube 000 -> 008 (2805 / 2803 faces), the deformed frame re-meshed, permuted, moved."""
    return _surfaces(lv_tube_case(0, 8))


@pytest.fixture(scope="module")
def lv_disk():
    """An LV wall patch (about 265 faces), 000 -> 008, likewise."""
    return _surfaces(lv_disk_case(0, 8))


@pytest.fixture(scope="module")
def cylinder():
    """A chiral cylinder (48x17 regular vs 37x13 jittered), deformed, rotated by 0.3 turns."""
    return _surfaces(cylinder_case())


@pytest.fixture(scope="module")
def round_cylinder():
    """The same with a circular cross-section: every rotation fits as well."""
    return _surfaces(cylinder_case(asym=False))


@pytest.fixture(scope="module")
def lv_tube_aligned(lv_tube):
    c, ref, dfm = lv_tube
    aligned, al = align(ref, dfm)
    return aligned, al


@pytest.fixture(scope="module")
def lv_disk_aligned(lv_disk):
    c, ref, dfm = lv_disk
    return align(ref, dfm)


def _quiet_align(*args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return align(*args, **kw)


def _circ_close(a, b, tol):
    return abs(circ(a - b)) <= tol


# ---------------------------------------------------------------------------------------------
# known transforms on a cylinder (explicit material uv)


def _material_pair(shift, reflected, swapped):
    """Reference: regular mesh with uv = material (s, t). Deformed: another triangulation of the
    same chiral cylinder, scaled and moved, whose uv x satisfies deformed(x) = g(T(x)),
    T(s, t) = (+-s + shift, t or 1 - t). `align` must find T^{-1}."""
    st_r, F_r = periodic_grid_mesh(48, 17)
    ref = MeshSurface(cylinder_point(st_r[:, 0], st_r[:, 1]), F_r, st_r, periodic_s=True)
    st_d, F_d = periodic_grid_mesh(37, 13, jitter=0.3, seed=3)
    ms = (-st_d[:, 0] if reflected else st_d[:, 0]) + shift
    mt = 1.0 - st_d[:, 1] if swapped else st_d[:, 1]
    R, t = random_rigid(np.random.default_rng(1))
    V = 2.5 * cylinder_point(np.mod(ms, 1.0), mt) @ R.T + t
    return ref, MeshSurface(V, F_d, st_d, periodic_s=True)


@pytest.mark.parametrize(
    "shift, reflected, swapped",
    [(0.3, False, False), (0.71, True, False), (0.45, False, True), (0.9, True, True)],
)
def test_recovers_known_tube_transform(shift, reflected, swapped):
    ref, dfm = _material_pair(shift, reflected, swapped)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a chiral cylinder is not ambiguous
        aligned, al = align(ref, dfm)
    expected = np.mod(-shift if not reflected else shift, 1.0)  # T^{-1}(s) = +-(s - shift)
    assert al.domain == "tube" and not al.kept
    assert (al.reflected, al.swapped) == (reflected, swapped)
    assert _circ_close(al.shift, expected, 1e-3), (al.shift, expected)
    assert al.score < 0.02 and not al.ambiguous and al.gap > 0.5  # piecewise-linear meshes: ~0.01
    # the aligned mesh: aligned(st) = deformed(T(st)) ~ the material point st
    st = np.asarray(ref.uv)
    np.testing.assert_allclose(np.asarray(aligned(st)), np.asarray(dfm(al.transform(st))), atol=1e-3)
    np.testing.assert_array_equal(np.asarray(aligned.F), np.asarray(dfm.F))
    np.testing.assert_array_equal(np.asarray(aligned.V), np.asarray(dfm.V))


def test_material_uv_is_kept_exactly():
    """uv that already correspond (material coordinates on both meshes) score as well as the
    best candidate: the deformed mesh comes back unchanged."""
    ref, dfm = _material_pair(0.0, False, False)
    aligned, al = align(ref, dfm)
    assert aligned is dfm and al.kept and al.shift == 0.0 and not al.reflected
    assert "own uv kept" in al.describe()


def test_cylinder_remeshed_permuted_moved_identity_close(cylinder):
    """Harmonic uv on both (no material uv): the aligned identity is near the analytic truth,
    unaligned it is half a tube off; likewise with the deformed mesh's winding reversed."""
    c, ref, dfm = cylinder
    aligned, al = align(ref, dfm)
    assert not al.ambiguous
    assert median_error(c, ref, aligned) < 4.0  # mm, radius 25 mm: measured 2.8
    assert median_error(c, ref, dfm) > 20.0
    c2, ref2, dfm2 = _surfaces(cylinder_case(reflect=True, s_shift=0.55))
    aligned2, al2 = align(ref2, dfm2)
    assert al2.reflected != al.reflected
    assert median_error(c2, ref2, aligned2) < 4.0


# ---------------------------------------------------------------------------------------------
# invariance


def _transformed(mesh, seed, scale):
    R, t = random_rigid(np.random.default_rng(seed), 300.0)
    return MeshSurface(scale * np.asarray(mesh.V, float) @ R.T + t, np.asarray(mesh.F))


@pytest.mark.parametrize("kind", ["tube", "disk"])
@pytest.mark.parametrize("criterion", CRITERIA)
def test_invariant_to_rigid_motion_and_scale(kind, criterion, lv_tube, lv_disk):
    _, ref, dfm = lv_tube if kind == "tube" else lv_disk
    _, base = _quiet_align(ref, dfm, criterion=criterion)
    for r, d in ((_transformed(ref, 5, 3.7), dfm), (ref, _transformed(dfm, 6, 0.21))):
        _, al = _quiet_align(r, d, criterion=criterion)
        assert (al.reflected, al.swapped) == (base.reflected, base.swapped)
        assert _circ_close(al.shift, base.shift, 2e-3), (al.shift, base.shift)
        assert al.score == pytest.approx(base.score, rel=2e-3)
        assert al.runner_up == pytest.approx(base.runner_up, rel=2e-3)


# ---------------------------------------------------------------------------------------------
# the real heart: LV tube and LV wall patch


def test_lv_tube_alignment(lv_tube, lv_tube_aligned):
    c, ref, dfm = lv_tube
    aligned, al = lv_tube_aligned
    assert al.domain == "tube" and not al.ambiguous and al.gap > 0.2
    e = median_error(c, ref, aligned)
    assert e < 6.0, e  # measured 5.3; unaligned 33 mm
    assert median_error(c, ref, dfm) > 20.0


@pytest.mark.slow
def test_lv_tube_alignment_other_frame():
    c, ref, dfm = _surfaces(lv_tube_case(0, 4))
    aligned, al = align(ref, dfm)
    assert not al.ambiguous and al.gap > 0.2
    assert median_error(c, ref, aligned) < 6.0  # measured 4.6


def test_lv_disk_alignment(lv_disk, lv_disk_aligned):
    c, ref, dfm = lv_disk
    aligned, al = lv_disk_aligned
    assert al.domain == "disk" and not al.ambiguous
    assert median_error(c, ref, aligned) < 3.0  # measured 1.9; unaligned ~10
    assert median_error(c, ref, dfm) > 5.0


@pytest.mark.parametrize("flip", [False, True])
@pytest.mark.parametrize("seed", [0, 1])
def test_disk_symmetry_recovery(flip, seed, lv_disk):
    """The same LV patch with its vertices permuted (the boundary starts elsewhere) and, with
    `flip`, its faces reversed (the boundary runs the other way): the aligned identity recovers
    the vertex correspondence and `reflected == flip`."""
    c, ref, _ = lv_disk
    V, F = c["ref"]
    Vm, Fm, _, home = scramble(V, F[:, ::-1] if flip else F, np.random.default_rng(seed))
    aligned, al = align(ref, MeshSurface(Vm, Fm))
    assert al.reflected == flip and not al.ambiguous
    err = np.linalg.norm(home(np.asarray(jaxstrain.transfer_correspondence(ref, aligned).xyz)) - V, axis=1)
    assert np.median(err) < 0.3 and err.max() < 2.0, (np.median(err), err.max())  # mm


def test_same_faces_share_the_reference_uv(lv_tube, cylinder):
    """Frames of one template: `with_vertices` keeps the uv (returned as it is); two meshes
    built on their own from the same faces take the reference's uv (vertex i <-> vertex i)."""
    _, ref, _ = lv_tube
    other = ref.with_vertices(np.asarray(ref.V) * 1.1)
    same, al = align(ref, other)
    assert same is other and al.domain == "shared"
    c, cref, _ = cylinder
    own = MeshSurface(c["truth"], c["ref"][1])  # the deformed cylinder on the reference's faces
    assert np.abs(circ(np.asarray(own.uv) - np.asarray(cref.uv))).max() > 1e-3
    shared, al = align(cref, own)
    assert al.domain == "shared" and "vertex i <-> vertex i" in al.describe()
    np.testing.assert_array_equal(np.asarray(shared.uv), np.asarray(cref.uv))
    np.testing.assert_array_equal(np.asarray(shared.V), np.asarray(own.V))


# ---------------------------------------------------------------------------------------------
# ambiguity and landmarks


def test_ambiguity_warning_on_symmetric_cylinder(round_cylinder):
    _, ref, dfm = round_cylinder
    with pytest.warns(UserWarning, match="ambiguous.*landmarks"):
        _, al = align(ref, dfm)
    assert al.ambiguous and al.gap < AMBIGUOUS_GAP and "AMBIGUOUS" in al.describe()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, al = align(ref, dfm, warn=False)
    assert al.ambiguous


@pytest.mark.parametrize("as_points", [False, True])
def test_landmarks_settle_an_ambiguous_alignment(as_points, round_cylinder):
    c, ref, dfm = round_cylinder
    uv = np.asarray(ref.uv)
    pick = [int(np.argmin(np.hypot(uv[:, 0] - s, uv[:, 1] - t))) for s, t in ((0.1, 0.2), (0.45, 0.5), (0.75, 0.8))]
    pairs = true_pairs(c, np.array(pick))
    lms = pairs
    if as_points:
        lms = (np.asarray(c["ref"][0])[pairs[:, 0]], c["home"].away(c["truth"][pairs[:, 0]]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        aligned, al = align(ref, dfm, landmarks=lms)
    assert al.n_landmarks == 3 and not al.ambiguous and al.landmark_max < 0.1
    assert median_error(c, ref, aligned) < 4.0  # without landmarks: a random rotation, ~50 mm


def test_single_landmark_leaves_reflection_to_the_criterion(lv_tube, lv_tube_aligned):
    c, ref, dfm = lv_tube
    _, free = lv_tube_aligned
    aligned, al = align(ref, dfm, landmarks=true_pairs(c, np.array([100])))
    assert (al.reflected, al.swapped) == (free.reflected, free.swapped)
    assert median_error(c, ref, aligned) < 8.0


def test_landmarks_decide_shift_on_lv(lv_tube):
    c, ref, dfm = lv_tube
    aligned, al = align(ref, dfm, landmarks=true_pairs(c, np.array([10, 400, 800, 1200])))
    assert al.n_landmarks == 4 and al.landmark_max < LANDMARK_TOL
    assert median_error(c, ref, aligned) < 7.0


@pytest.mark.parametrize(
    "landmarks, match",
    [
        (np.array([[0, 1], [5000, 2]]), "landmark 1: reference vertex 5000 is out of range"),
        (np.array([[0, 1], [2, -1]]), "landmark 1: deformed vertex -1 is out of range"),
        (np.array([[0.0, 1.0], [np.nan, 2.0]]), "landmark 1 has NaN"),
        (np.array([[0.5, 1.0]]), "landmark 0: vertex indices must be integers"),
        (np.array([[0, 1, 2]]), "must be an integer array"),
        (np.array(["a", "b"])[None], "must be vertex indices"),
    ],
)
def test_landmark_index_errors(landmarks, match, lv_tube):
    _, ref, dfm = lv_tube
    with pytest.raises(ValueError, match=match):
        align(ref, dfm, landmarks=landmarks)


def test_landmark_point_errors(lv_tube):
    c, ref, dfm = lv_tube
    P = np.asarray(c["ref"][0])[[3, 50]]
    Q = np.asarray(c["dfm"][0])[[3, 50]]
    bad = P.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="landmark 1: the reference point has NaN"):
        align(ref, dfm, landmarks=(bad, Q))
    far = Q.copy()
    far[0] += 1000.0
    with pytest.raises(ValueError, match="landmark 0: the deformed point lies .* from its mesh"):
        align(ref, dfm, landmarks=(P, far))
    with pytest.raises(ValueError, match="must both be"):
        align(ref, dfm, landmarks=(P, Q[:1]))


def test_contradictory_landmarks_name_the_landmark(lv_tube):
    c, ref, dfm = lv_tube
    pairs = true_pairs(c, np.array([10, 400, 800, 1200]))
    # landmark 3 paired with the deformed vertex of a point on the far side of the tube
    uv = np.asarray(ref.uv)
    target = uv[pairs[3, 0]] + [0.5, 0.0]
    far = int(np.argmin(np.hypot(circ(uv[:, 0] - target[0]), uv[:, 1] - target[1])))
    pairs[3, 1] = true_pairs(c, np.array([far]))[0, 1]
    with pytest.raises(ValueError, match="contradict every candidate.*landmark 3"):
        align(ref, dfm, landmarks=pairs)


def test_disk_contradictory_landmarks(lv_disk):
    c, ref, dfm = lv_disk
    n = len(c["ref"][0])
    pairs = true_pairs(c, np.array([0, n // 3, 2 * n // 3]))
    pairs[:, 1] = pairs[::-1, 1]  # partners swapped: 0 <-> 2
    pairs = np.vstack([pairs, true_pairs(c, np.array([n // 2]))])
    with pytest.raises(ValueError, match="contradict every candidate"):
        align(ref, dfm, landmarks=pairs)


def test_disk_landmarks_agree_with_free_alignment(lv_disk, lv_disk_aligned):
    c, ref, dfm = lv_disk
    _, free = lv_disk_aligned
    n = len(c["ref"][0])
    aligned, al = align(ref, dfm, landmarks=true_pairs(c, np.array([5, n // 3, 2 * n // 3])))
    assert al.reflected == free.reflected and _circ_close(al.shift, free.shift, 0.03)
    assert median_error(c, ref, aligned) < 3.0


@pytest.mark.bad_shapes
def test_bad_arguments(lv_tube, lv_disk):
    _, ref, dfm = lv_tube
    _, dref, _ = lv_disk
    with pytest.raises(ValueError, match="criterion must be one of"):
        align(ref, dfm, criterion="icp")
    with pytest.raises(ValueError, match="share the parameter domain"):
        align(dref, dfm)
    with pytest.raises(ValueError, match="must be a MeshSurface"):
        align(ref, 3)


# ---------------------------------------------------------------------------------------------
# landmark features for relax


def test_landmark_features_shapes_and_grid_snap(cylinder):
    c, ref, dfm = cylinder
    aligned, _ = align(ref, dfm)
    pairs = true_pairs(c, np.array([5, 300, 700]))
    st_ref, st_def, w = landmark_features(ref, aligned, pairs, weight=4.0)
    assert st_ref.shape == st_def.shape == (3, 2) and np.all(w == 4.0)
    np.testing.assert_allclose(st_ref, np.asarray(ref.uv)[pairs[:, 0]])
    # after alignment the partners are close in D
    assert np.max(np.hypot(circ(st_def[:, 0] - st_ref[:, 0]), st_def[:, 1] - st_ref[:, 1])) < 0.1
    g_ref, g_def, _ = landmark_features(ref, aligned, pairs, grid=(24, 16))
    np.testing.assert_allclose(g_ref[:, 0] * 24, np.round(g_ref[:, 0] * 24), atol=1e-9)
    np.testing.assert_allclose(g_ref[:, 1] * 15, np.round(g_ref[:, 1] * 15), atol=1e-9)
    np.testing.assert_allclose(circ(g_def[:, 0] - st_def[:, 0]), circ(g_ref[:, 0] - st_ref[:, 0]), atol=1e-12)
    with pytest.raises(ValueError, match="weight"):
        landmark_features(ref, aligned, pairs, weight=-1.0)
    with pytest.raises(ValueError, match="needs landmarks"):
        landmark_features(ref, aligned, None)


def test_alignment_record():
    al = Alignment("tube", 0.25, True, False, "procrustes", 0.1, 0.2, (0.5, False, False), False)
    assert al.gap == pytest.approx(0.5)
    np.testing.assert_allclose(al.transform(np.array([[0.1, 0.3]])), [[0.15, 0.3]])
    with pytest.raises(dataclasses.FrozenInstanceError):
        al.shift = 0.3
    assert "s reflected" in al.describe()
    d = al.as_dict()
    assert d["domain"] == "tube" and d["gap"] == pytest.approx(0.5) and d["describe"] == al.describe()
    with pytest.raises(ValueError, match="only for a tube"):
        dataclasses.replace(al, domain="disk").transform(np.zeros((1, 2)))
