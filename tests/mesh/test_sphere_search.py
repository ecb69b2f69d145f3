"""The sphere alignment's batched search (issue 26): the scan's shortcut through the sample grid's
symmetry gives the scores that direct evaluation gives, and the batched refinement finds a known
rotation from a start that is off."""

import numpy as np

import jaxstrain
from jaxstrain._mesh._sphere_refine import refine
from jaxstrain._mesh._sphere_search import (
    OCTAHEDRAL,
    SphereScorer,
    procrustes_distance,
    rotvec_exp,
    scan_rotations,
)
from jaxstrain._surfaces._rotated import RotatedSphereSurface
from tests.sphere_fixtures import chiral, icosphere, uv_sphere


def _pair():
    """A chiral shape meshed two ways (no symmetry: one best rotation)."""
    Vi, Fi = icosphere(2)
    Vu, Fu = uv_sphere((16, 12))
    A = chiral(Vi / np.linalg.norm(Vi, axis=1, keepdims=True))
    B = chiral(Vu / np.linalg.norm(Vu, axis=1, keepdims=True))
    return jaxstrain.MeshSurface(A, Fi), jaxstrain.MeshSurface(B, Fu)


def test_scan_scores_equal_the_direct_scores_of_its_candidates():
    ref, dfm = _pair()
    reps, cands = scan_rotations(2400)
    assert len(cands) == 48 * len(reps) and 90 < len(reps) < 110
    np.testing.assert_allclose(cands[::48], reps)  # the identity first in OCTAHEDRAL
    np.testing.assert_allclose(OCTAHEDRAL[0], np.eye(3))
    scorer = SphereScorer(ref, dfm, 6)
    proper, improper = scorer.scan(reps)
    pick = np.random.default_rng(0).choice(len(cands), 150, replace=False)
    np.testing.assert_allclose(proper[pick], scorer.score(cands[pick]), atol=1e-12)
    np.testing.assert_allclose(improper[pick], scorer.score(cands[pick], True), atol=1e-12)
    # the rotations among the candidates cover SO(3): none of 500 random ones is far from all
    Q = np.linalg.qr(np.random.default_rng(1).normal(size=(500, 3, 3)))[0]
    Q *= np.sign(np.linalg.det(Q))[:, None, None]
    rot = cands[np.linalg.det(cands) > 0]
    tr = np.einsum("qij,cij->qc", Q, rot).max(axis=1)
    assert np.degrees(np.arccos(np.clip((tr - 1) / 2, -1, 1))).max() < 20.0


def test_refine_finds_a_known_rotation_from_an_offset_start():
    """The deformed surface is the reference seen through a rotation `Q` of its parameters:
    the score is 0 at `Q^T` (and the same mesh's bumps), each start 0.15 rad off."""
    ref, _ = _pair()
    Q = rotvec_exp(np.array([0.4, -0.9, 0.3]))
    dfm = RotatedSphereSurface(ref, Q)
    scorer = SphereScorer(ref, dfm, 10)
    rng = np.random.default_rng(2)
    starts = []
    for _ in range(2):
        v = rng.normal(size=3)
        starts.append(Q.T @ rotvec_exp(0.15 * v / np.linalg.norm(v)))
    far = Q.T @ rotvec_exp(np.array([np.pi * 0.9, 0.0, 0.0]))  # another basin (or none)
    out = refine(scorer, starts + [far], np.zeros(3, bool), lambda R: True)
    best = min((r for r in out if r is not None), key=lambda r: r[1])
    R, score = best
    angle = np.degrees(np.arccos(np.clip((np.trace(Q @ R) - 1) / 2, -1, 1)))
    assert score < 1e-3 and angle < 0.5, (score, angle)
    assert out[1] is None or np.isclose(out[1][1], score, atol=1e-4)  # merged, or the same minimum
    start_scores = procrustes_distance(scorer.A, scorer._points(np.stack(starts)), scorer.w)
    assert np.all(start_scores > 10 * score)
