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
from tests.mesh_fixtures import grid_patch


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


# ---------------------------------------------------------------------------------------------
# default calls: relax, strain, similarity (issue 16's targets)


def _default_relax(ref, dfm, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an uneven-cell warning on the patch is expected
        return jaxstrain.relax(ref, dfm, **kw)


@pytest.mark.parametrize(
    "kind", ["lv_tube", pytest.param("lv_disk", marks=pytest.mark.slow), pytest.param("cylinder", marks=pytest.mark.slow)]
)
def test_default_relax_meets_the_issue_target(kind, request):
    """Issue 16: a re-meshed, permuted, moved pair with default calls: median error <= 2.5 mm
    and <= 0.6 x the closest-point baseline. Measured (2 levels on the grid from the meshes):
    LV tube 1.29 mm (closest point 4.28), LV patch 1.01 (3.12), cylinder 1.81 (4.14)."""
    from tests.align_cases import closest_point_error

    c, ref, dfm = request.getfixturevalue(kind)
    res = _default_relax(ref, dfm)
    assert res.converged and res.alignment is not None and res.alignment.domain in ("tube", "disk")
    assert len(res.iterations) == 2  # two levels after a searched alignment
    assert res.deformed is not dfm and np.array_equal(np.asarray(res.deformed.F), np.asarray(dfm.F))
    e, closest = median_error(c, ref, dfm, res), closest_point_error(c)  # dfm: res.deformed is used
    assert e <= 2.5 and e <= 0.6 * closest, (e, closest)


def test_relax_align_none_keeps_the_identity(cylinder):
    c, ref, dfm = cylinder
    res = _default_relax(ref, dfm, align=None, levels=1)
    assert res.alignment is None and res.deformed is dfm
    assert median_error(c, ref, dfm, res) > 20.0  # the rings keep their rotation: half a tube off


def test_relax_landmarks_attract_and_features_follow_the_alignment(cylinder):
    """Landmarks become feature rows: each pulls its grid point to its partner; features the
    caller gives in the deformed mesh's own uv are carried to the aligned uv."""
    from jaxstrain._relax._setup import _snap

    c, ref, dfm = cylinder
    pairs = true_pairs(c, np.array([200, 700]))
    grid = (16, 9)
    res = _default_relax(ref, dfm, grid=grid, levels=1, landmarks=pairs)
    assert res.alignment.n_landmarks == 2
    feats = landmark_features(ref, res.deformed, pairs, grid=grid)
    got = np.asarray(res.def_points).reshape(-1, 3)[_snap(feats[0], *grid, True)]
    want = np.asarray(res.deformed.to_grid_surface()(feats[1]))
    assert np.max(np.linalg.norm(got - want, axis=1)) < 1.0  # mm (radius 25 mm)
    # the same attraction passed as features in the deformed mesh's own uv
    own = np.asarray(dfm.uv)[pairs[:, 1]]
    st_ref = feats[0]
    res2 = _default_relax(ref, dfm, grid=grid, levels=1, features=(st_ref, own, 10.0))
    got2 = np.asarray(res2.def_points).reshape(-1, 3)[_snap(st_ref, *grid, True)]
    target = np.asarray(dfm.V)[pairs[:, 1]]
    assert np.max(np.linalg.norm(got2 - target, axis=1)) < 3.0  # partner vertices, not a rotated point


def test_landmarks_need_meshes_and_valid_modes(cylinder):
    _, ref, dfm = cylinder
    grid_ref = ref.to_grid_surface()
    with pytest.raises(ValueError, match="landmarks need two MeshSurfaces"):
        jaxstrain.relax(grid_ref, dfm.to_grid_surface(), landmarks=[[0, 1]])
    with pytest.raises(ValueError, match="align must be 'auto' or None"):
        jaxstrain.relax(ref, dfm, align="yes")
    with pytest.raises(ValueError, match="landmark 0: deformed vertex 99999"):
        jaxstrain.relax(ref, dfm, align=None, landmarks=[[0, 99999]])


def test_strain_aligns_two_meshes_by_default(cylinder):
    c, ref, dfm = cylinder
    aligned, _ = align(ref, dfm)
    st = np.asarray(ref.uv)[::7]
    auto = jaxstrain.strain(ref, dfm, st)
    manual = jaxstrain.strain(ref, aligned, st, align=None)
    np.testing.assert_allclose(np.asarray(auto.E1), np.asarray(manual.E1), rtol=1e-6, atol=1e-7)
    none = jaxstrain.strain(ref, dfm, st, align=None)
    assert not np.allclose(np.asarray(none.E1), np.asarray(auto.E1), atol=1e-3)


def test_similarity_matrix_aligns_every_mesh_to_the_first(cylinder, round_cylinder):
    from jaxstrain._similarity._pairs import align_to_first

    c, ref, dfm = cylinder
    shapes, targets, als = align_to_first([ref, dfm], [dfm, ref.to_grid_surface()], "auto")
    assert shapes[0] is ref and als[0] is None and als[1].domain == "tube"
    assert als[2].domain == "tube" and als[3] is None and targets[1] is not None
    np.testing.assert_array_equal(np.asarray(shapes[1].uv), np.asarray(align(ref, dfm)[0].uv))
    assert align_to_first([ref, dfm], None, None) == ([ref, dfm], None, None)
    with pytest.raises(ValueError, match="align must be"):
        align_to_first([ref, dfm], None, "none")


@pytest.mark.slow
def test_similarity_and_matrix_align_by_default(cylinder):
    c, ref, dfm = cylinder
    kw = dict(grid=(12, 7), levels=1, throw=False)
    d_auto = float(jaxstrain.similarity(ref, dfm, **kw))
    d_none = float(jaxstrain.similarity(ref, dfm, align=None, **kw))
    aligned, _ = align(ref, dfm)
    d_manual = float(jaxstrain.similarity(ref, aligned, align=None, **kw))
    assert d_auto == pytest.approx(d_manual, rel=1e-6) and d_auto < d_none
    D, info = jaxstrain.similarity_matrix([ref, dfm], return_info=True, **kw)
    assert info["alignment"][0] is None and info["alignment"][1].domain == "tube"
    D0 = jaxstrain.similarity_matrix([ref, aligned], align=None, **kw)
    np.testing.assert_allclose(D, D0, rtol=1e-6, atol=1e-9)
    # a pair is sampled as the matrix samples it (it was 7.7% off the matrix's default samples)
    assert D[0, 1] == pytest.approx(d_auto, rel=1e-3)
    with pytest.raises(ValueError, match="does not take landmarks="):
        jaxstrain.similarity_matrix([ref, dfm], landmarks=[[0, 1]])
    # symmetric similarity with landmarks: reversed for b -> a
    pairs = true_pairs(c, np.array([5, 300, 700]))
    d_sym = float(jaxstrain.similarity(ref, dfm, symmetric=True, landmarks=pairs, **kw))
    assert np.isfinite(d_sym) and d_sym > 0


def _closed_pairs_with_one_contradiction():
    """An ellipsoid meshed two ways, four true vertex pairs and a fifth paired with the far side."""
    from tests.sphere_fixtures import ellipsoid

    V, F = ellipsoid(2, (1.0, 1.5, 2.5))
    W, G = ellipsoid(3, (1.0, 1.5, 2.5))
    nearest = lambda p: int(np.argmin(np.linalg.norm(W - p, axis=1)))  # noqa: E731
    # vertex 14's far side: 55 degrees from any fit of the other four (vertex 4's, the pair used
    # before, is within 27 degrees of one; only the coarser scan of 1200 rotations missed it)
    pairs = np.array([(i, nearest(V[i])) for i in range(4)] + [(14, nearest(-V[14]))])
    return MeshSurface(V, F), MeshSurface(1.1 * W, G), pairs


def test_contradicting_landmarks_on_the_sphere_name_the_pair():
    """Issue 30, case 13: on closed meshes the error named no landmark (so the command line named
    no line of the file). Now the pair without which the others fit."""
    from jaxstrain._mesh._sphere_align import align_sphere

    ref, dfm, pairs = _closed_pairs_with_one_contradiction()
    with pytest.raises(ValueError, match="landmark 4 contradicts the others"):
        align_sphere(ref, dfm, landmarks=pairs)
    _, chosen = align_sphere(ref, dfm, landmarks=pairs[:4])  # the others alone fit
    assert chosen.rotation.shape == (3, 3)


def test_ambiguous_alignment_warning_says_the_runner_up_in_words():
    """The warning names the runner-up's transform in words (no raw `(0.55078125, True, True)`
    tuple, no "within -0.1%"), on one line."""
    import warnings

    from jaxstrain._mesh._align import Alignment, _warn_ambiguous, transform_words

    al = Alignment(
        "tube", 0.0, False, False, "procrustes", 0.01001, 0.01, (0.55078125, True, True), True,
        kept=True,
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _warn_ambiguous(al)
    (w,) = caught
    text = str(w.message)
    assert "\n" not in text and "(0.55078125, True, True)" not in text and "-0." not in text
    assert "s shifted by 0.5508, s reflected (s -> -s), loops swapped (t -> 1 - t)" in text
    assert "scores 0.1% better (the deformed mesh's own uv were kept)" in text
    assert "procrustes 0.01001 vs 0.01" in text
    assert transform_words("disk", (0.25, False, False)) == (
        "boundary offset 0.2500, boundary in the same direction"
    )
    assert transform_words("tube", (0.5, False, False)) == (
        "s shifted by 0.5000, s not reflected, loops not swapped"
    )


def _height_grid(n, flip):
    return grid_patch(n, lambda x, y: 0.2 * np.sin(3 * x) * y, flip)


def test_disk_landmarks_that_move_the_corners_off_the_ears():
    """Issue 30 item 9: point landmarks that choose a boundary offset between the deformed
    mesh's corners put its corner ears on a straight side of the square (zero-area uv
    triangles: "uv gives 2 zero-area (degenerate) triangles"). The ear tips become corners."""
    V, F = _height_grid(12, False)
    Vd, Fd = _height_grid(9, True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref, dfm = MeshSurface(V, F), MeshSurface(Vd, Fd)
    a = np.deg2rad(45.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    P = np.array([[0.3, 0.3], [0.7, 0.4], [0.5, 0.75], [0.35, 0.6]])
    Q = (P - 0.5) @ R.T + 0.5  # within the landmark tolerance of offsets between the corners
    lift = lambda X: np.c_[X, 0.2 * np.sin(3 * X[:, 0]) * X[:, 1]]  # noqa: E731
    aligned, al = align(ref, dfm, (lift(P), lift(Q)))
    assert al.n_landmarks == 4 and al.landmark_max <= 0.25
    tri = np.asarray(aligned.uv)[np.asarray(aligned.F)]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    assert np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).min() > 1e-6
