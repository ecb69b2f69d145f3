"""similarity_matrix of closed surfaces (the sphere domain): every entry the pair `similarity`,
symmetric, against targets, on Dask, and the refusals (a mix of closed and open shapes, ...)."""

import equinox as eqx
import numpy as np
import pytest

import jaxstrain
from jaxstrain import AbstractSurface, shapes
from jaxstrain._relax._results import ACCEPTED
from jaxstrain._similarity._plan import DEFAULT_GRID
from jaxstrain._similarity._sphere import sphere_grid_n
from tests.similarity._dask import local_client
from tests.sphere_fixtures import icosphere

N = 4  # the smallest cubed sphere: 96 points
KW = dict(grid=N, max_iterations=300)  # star -> sphere stagnates after about 100 iterations


@pytest.fixture(scope="module")
def family():
    """One 162-vertex icosphere, a mild and a strong ellipsoid and a three-lobed star with its
    vertices moved: one parameterisation (nothing to align), one compiled relaxation for all."""
    V, F = icosphere(2)
    base = jaxstrain.MeshSurface(V, F)
    lon = np.arctan2(V[:, 1], V[:, 0])
    star = V * (1 + 0.1 * np.cos(3 * lon) * (1 - V[:, 2] ** 2))[:, None]
    return [base] + [base.with_vertices(W) for W in (V * [1, 1, 1.2], V * [1, 1.4, 2], star)]


@pytest.fixture(scope="module")
def matrix(family):
    return jaxstrain.similarity_matrix(family, **KW, return_info=True)


def test_entries_are_the_pair_similarities(family, matrix):
    D, info = matrix
    k = len(family)
    assert D.shape == (k, k) and np.all(np.diag(D) == 0) and np.all(D[~np.eye(k, dtype=bool)] > 0)
    off = ~np.eye(k, dtype=bool)
    assert np.all(np.isin(info["result"][off], ACCEPTED)) and np.all(info["iterations"][off] > 0)
    assert np.all(info["result"][~off] == -1) and info["grid"] == N
    assert info["alignment"].shape == (k, k) and all(a is None for a in info["alignment"].ravel())
    for i, j in zip(*np.nonzero(off), strict=True):
        pair = float(jaxstrain.similarity(family[i], family[j], **KW))
        assert D[i, j] == pytest.approx(pair, rel=1e-6, abs=1e-12)
    # the sphere is closer to the mild ellipsoid (measured 0.0122) than to the strong one (0.65)
    assert D[0, 1] < 0.05 < 0.3 < D[0, 2] and D[0, 3] < D[0, 2] and D[1, 2] < D[0, 2]


def test_symmetric_and_targets(family, matrix):
    D = matrix[0]
    S = jaxstrain.similarity_matrix(family, symmetric=True, **KW)
    np.testing.assert_array_equal(S, S.T)
    np.testing.assert_allclose(S, 0.5 * (D + D.T), rtol=1e-6)
    T, info = jaxstrain.similarity_matrix(
        family[:1], targets=family[1:3], symmetric=True, return_info=True, **KW
    )
    assert T.shape == (1, 2) and info["alignment_reverse"].shape == (1, 2)
    np.testing.assert_allclose(T, S[:1, 1:3], rtol=1e-6)
    one_way = jaxstrain.similarity_matrix(family[1:2], targets=family[:1], **KW)
    np.testing.assert_allclose(one_way, D[1:2, :1], rtol=1e-6)


def test_dask_equals_local(family, matrix):
    D, info = matrix
    with local_client(processes=False) as client:
        remote, info_remote = jaxstrain.similarity_matrix(
            family, client=client, chunk_size=5, return_info=True, progress=True, **KW
        )
    np.testing.assert_array_equal(remote, D)
    np.testing.assert_array_equal(info_remote["iterations"], info["iterations"])
    np.testing.assert_array_equal(info_remote["result"], info["result"])


def test_default_grid_is_one_n_from_all_the_meshes(family):
    # 162 vertices: 6 n^2 near 162 / 4 gives n = 3, held at 8 (relax's rule, 8 to 32)
    assert sphere_grid_n(DEFAULT_GRID, family) == sphere_grid_n(None, family) == 8
    assert sphere_grid_n(6, family) == 6
    assert sphere_grid_n(DEFAULT_GRID, [shapes.sphere(domain="sphere")]) == 16


def test_refusals(family):
    tube = shapes.cylinder()
    with pytest.raises(ValueError, match=r"closed \(the sphere domain\): shapes\[0\], shapes\[2\]; "
                       r"not closed: shapes\[1\]"):
        jaxstrain.similarity_matrix([family[0], tube, family[1]], grid=N)
    with pytest.raises(ValueError, match=r"closed \(the sphere domain\): targets\[0\]; not closed: shapes\[0\]"):
        jaxstrain.similarity_matrix([tube], targets=[family[0]])
    with pytest.raises(ValueError, match="samples= does not apply"):
        jaxstrain.similarity_matrix(family[:2], grid=N, samples=(9, 9))
    with pytest.raises(ValueError, match="devices= does not apply"):
        jaxstrain.similarity_matrix(family[:2], grid=N, devices=[])
    with pytest.raises(ValueError, match="cells per face side"):
        jaxstrain.similarity_matrix(family[:2], grid=(8, 8))
    with pytest.raises(ValueError, match="align must be"):
        jaxstrain.similarity_matrix(family[:2], grid=N, align="yes")
    with pytest.raises(ValueError, match="does not take landmarks"):
        jaxstrain.similarity_matrix(family[:2], grid=N, landmarks=np.array([[0, 0]]))


def test_independently_meshed_shapes_are_aligned_per_pair():
    """A rotated, renumbered ellipsoid: every pair is aligned on its own (a `SphereAlignment` in
    each off-diagonal entry) and equals the pair `similarity`."""
    from scipy.spatial.transform import Rotation

    V, F = icosphere(2)
    R = Rotation.from_euler("xyz", [0.3, -0.5, 0.8]).as_matrix()
    perm = np.random.default_rng(0).permutation(len(V))
    a = jaxstrain.MeshSurface(V, F)
    b = jaxstrain.MeshSurface((V * [1, 1, 1.2])[perm] @ R.T, np.argsort(perm)[F])
    with pytest.warns(UserWarning, match="ambiguous"):  # an ellipsoid of revolution
        D, info = jaxstrain.similarity_matrix([a, b], grid=N, return_info=True)
        pair = float(jaxstrain.similarity(a, b, grid=N))
    assert info["alignment"][0, 1] is not None and info["alignment"][1, 0] is not None
    # the matrix's batched program rounds otherwise than the pair's: measured 1.7e-5 apart
    # (3e-7 in other runs, with other programs compiled before)
    assert D[0, 1] == pytest.approx(pair, rel=1e-4)
    # about the 20% stretch along one axis seen through the shared map (measured 0.0124)
    assert 0.005 < D[0, 1] < 0.03


def test_closed_similarity_runs_to_relax_tolerance():
    """Issue 30, item 7: on the sphere similarity stopped at its own tol=1e-5 (measured here: 20
    iterations where relax ran 23, or 57 at XLA's default optimisation), so the distance depended on where a start happened to stop
    (vertex numbering, pose). Now relax's defaults: the same distance as the relaxation. (A
    renumbered, moved copy still gave 0.910 against 0.831: the patience stop returned an early
    map, see `test_closed_similarity_does_not_depend_on_numbering_and_pose`.)"""
    from jaxstrain._similarity._plan import _weighted_energy
    from jaxstrain._similarity._sphere import sphere_area_weights
    from tests.sphere_fixtures import icosphere, uv_sphere

    V, F = icosphere(2)
    Vu, Fu = uv_sphere((16, 12))
    B = Vu / np.linalg.norm(Vu, axis=1, keepdims=True) * [1.0, 1.4, 2.0]
    a, b = jaxstrain.MeshSurface(V, F), jaxstrain.MeshSurface(B, Fu)
    res = jaxstrain.relax(a, b, throw=False)
    D, info = jaxstrain.similarity_matrix([a], targets=[b], return_info=True, throw=False)
    # the relaxation's own stop. The matrix runs its pairs as one batched program, whose float32
    # rounding differs from the pair's: measured 55 against 50 iterations (62 against 61 with
    # other compiled programs), both converged (result 0), distances 1.5e-5 apart; the looser
    # tolerance of before stopped at 20 where relax ran 23
    assert int(info["result"][0, 0]) == int(res.result) == 0
    assert int(info["iterations"][0, 0]) >= 0.9 * res.iterations[-1]
    d = float(jaxstrain.similarity(a, b))
    assert float(D[0, 0]) == pytest.approx(d, rel=1e-4)
    assert d == pytest.approx(float(_weighted_energy(res.strain_after, sphere_area_weights(a, res.grid))), rel=1e-3)


def test_closed_similarity_does_not_depend_on_numbering_and_pose():
    """Issue 30, item 7: a sphere renumbered and moved against an ellipsoid (1, 1.4, 2) stopped by
    patience (result 4) at 62 iterations and returned the map of least strain variation, which
    was iteration 1's (its variation settles 16% higher as the energy relaxes), so its
    similarity read 0.910 where the file's numbering gave 0.831. The patience stop at a settled
    energy now returns the relaxed map."""
    from scipy.spatial.transform import Rotation

    from tests.sphere_fixtures import uv_sphere

    V, F = (np.asarray(x) for x in icosphere(2))
    Vu, Fu = (np.asarray(x) for x in uv_sphere((16, 12)))
    B = Vu / np.linalg.norm(Vu, axis=1, keepdims=True) * [1.0, 1.4, 2.0]
    rng = np.random.default_rng(1)
    perm = rng.permutation(len(V))
    moved = (V[perm] @ Rotation.random(random_state=6).as_matrix().T) + rng.normal(size=3)
    refs = [jaxstrain.MeshSurface(V, F), jaxstrain.MeshSurface(moved, np.argsort(perm)[F])]
    with pytest.warns(UserWarning, match="ambiguous"):  # a sphere: every rotation scores alike
        D, info = jaxstrain.similarity_matrix(refs, targets=[jaxstrain.MeshSurface(B, Fu)], return_info=True)
    assert set(np.asarray(info["result"]).ravel()) <= set(ACCEPTED)
    # measured: 0.8310 and 0.8310 (0.9099 for the moved copy before)
    assert float(D[1, 0]) == pytest.approx(float(D[0, 0]), rel=0.01)


def _groups(monkeypatch):
    """The sizes of the batches `similarity_matrix` forms on the sphere (recorded per call:
    `None` for a pair run alone)."""
    import jaxstrain._similarity._sphere as sphere

    sizes, batches = [], sphere._batches

    def spy(setups):
        for members, args in batches(setups):
            sizes.append(None if args is None else len(members))
            yield members, args

    monkeypatch.setattr(sphere, "_batches", spy)
    return sizes


def test_relaxations_of_one_structure_are_batched(family, monkeypatch):
    """Two frames of one mesh and a parametric sphere: the pairs batch by the structure of their
    set-up (mesh -> mesh, mesh -> sphere, sphere -> mesh: three programs of two pairs each), and
    every entry is the pair `similarity`, up to rounding: the batch is one program over the
    levels, the pair one per level. Measured: 1.2e-7 relative at XLA's default level; 9.5e-4 at
    level 0 (the default test set's flags), where the sphere -> stretched mesh pair stagnates
    after 63 iterations in the batch and converges after 51 alone (both accepted)."""
    shapes_ = [family[0], family[1], shapes.sphere(1.3, domain="sphere")]
    sizes = _groups(monkeypatch)
    D = jaxstrain.similarity_matrix(shapes_, **KW)
    assert sorted(sizes) == [2, 2, 2]
    off = ~np.eye(3, dtype=bool)
    for i, j in zip(*np.nonzero(off), strict=True):
        pair = float(jaxstrain.similarity(shapes_[i], shapes_[j], **KW))
        assert D[i, j] == pytest.approx(pair, rel=2e-3)


class _Scaled(AbstractSurface):
    """A user's surface on the sphere with a Python number as a field (a pytree leaf that is no
    array: a jitted pair holds it static, a batch would have to trace it)."""

    base: AbstractSurface
    k: float
    periodic_s: bool = eqx.field(static=True)
    on_sphere: bool = eqx.field(static=True)

    def __init__(self, base, k):
        self.base, self.k, self.periodic_s, self.on_sphere = base, k, False, True

    def _point(self, st):
        return self.k * self.base._point(st)

    def _jacobian(self, st):
        return self.k * self.base._jacobian(st)


def test_surfaces_with_leaves_that_are_no_arrays_run_alone(monkeypatch):
    """Such pairs are not batched: each runs as `similarity` runs it (the same programs: equal)."""
    shapes_ = [_Scaled(shapes.sphere(domain="sphere"), k) for k in (1.0, 1.2)]
    sizes = _groups(monkeypatch)
    D = jaxstrain.similarity_matrix(shapes_, **KW)
    assert sizes == [None, None]
    pair = float(jaxstrain.similarity(shapes_[0], shapes_[1], **KW))
    assert D[0, 1] == pytest.approx(pair, rel=1e-6)
    assert D[0, 1] == pytest.approx(2 * 0.22**2, rel=1e-3)  # a uniform stretch by 1.2: a fixed point
