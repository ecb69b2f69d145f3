"""similarity and similarity_matrix: strain left after relaxation as a shape distance."""

import jax
import numpy as np
import pytest

import jaxstrain
from jaxstrain import GridSurface, parameter_grid, shapes
from jaxstrain._relax._core import DIVERGED, NONFINITE, STALLED
from jaxstrain._similarity._pairs import area_weights, as_grid_surfaces

# one small configuration for the batched tests, so they share one compiled program
GRID = (8, 5)
KW = dict(grid=GRID, max_iterations=40, chunk_size=4)
ONE = dict(grid=GRID, max_iterations=40)


def _uniform_energy(radial, axial):
    e1, e2 = (radial**2 - 1) / 2, (axial**2 - 1) / 2
    return e1 * e1 + e2 * e2


@pytest.fixture(scope="module")
def family():
    cyl = shapes.cylinder(1.0, 2.0)
    return [
        cyl,
        shapes.skewed(cyl, 0.05, 0.03),  # the same shape, another parameterisation
        shapes.cylinder(1.1, 2.0),
        shapes.cylinder(1.2, 1.8),
    ]


# --- analytic references -------------------------------------------------------------


def test_area_weights_sum_to_area():
    cyl = shapes.cylinder(1.5, 2.0)
    st = parameter_grid(16, 9, True)
    np.testing.assert_allclose(float(area_weights(cyl, st).sum()), 2 * np.pi * 1.5 * 2.0, rtol=1e-5)
    patch = shapes.plane_patch(2.0, 3.0)
    st = parameter_grid(5, 4, False)
    np.testing.assert_allclose(float(area_weights(patch, st).sum()), 6.0, rtol=1e-6)


def test_uniform_stretch_is_its_strain_energy():
    # uniform strain is a fixed point of the relaxation: the distance is the energy itself
    cyl = shapes.cylinder(1.0, 2.0)
    d = jaxstrain.similarity(cyl, shapes.skewed(shapes.cylinder(1.2, 1.8), 0.05, 0.03), **ONE)
    np.testing.assert_allclose(float(d), _uniform_energy(1.2, 0.9), rtol=2e-3)


def test_reparameterised_copy_is_near_zero(family):
    d = jaxstrain.similarity(family[0], family[1], **ONE)
    before = jaxstrain.strain(family[0], family[1], parameter_grid(*GRID, True))
    assert float(d) < 1e-6
    assert float(before.energy.mean()) > 1e-3  # the skew did cause strain


def test_symmetric_is_mean_of_directions(family):
    a, b = family[0], family[2]
    ab = float(jaxstrain.similarity(a, b, **ONE))
    ba = float(jaxstrain.similarity(b, a, **ONE))
    sym = float(jaxstrain.similarity(a, b, symmetric=True, **ONE))
    np.testing.assert_allclose(ab, _uniform_energy(1.1, 1.0), rtol=2e-3)
    np.testing.assert_allclose(ba, _uniform_energy(1 / 1.1, 1.0), rtol=2e-3)
    np.testing.assert_allclose(sym, 0.5 * (ab + ba), rtol=1e-6)


# --- invariants ------------------------------------------------------------------------


def test_increases_with_deformation():
    cyl = shapes.cylinder(1.0, 2.0)
    bends = [shapes.bent_cylinder(1.0, 2.0, r) for r in (12.0, 6.0, 3.0)]
    D = jaxstrain.similarity_matrix([cyl], bends, throw=False, **KW)
    assert D.shape == (1, 3)
    assert 0 < D[0, 0] < D[0, 1] < D[0, 2], D


def test_rigid_motion_invariance(family):
    cyl = family[2]
    R = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    R = R * np.sign(np.linalg.det(R))
    moved = jaxstrain.ParametricSurface(lambda st: R @ cyl.fn(st) + 1.0, periodic_s=True)
    D = jaxstrain.similarity_matrix([family[0]], [cyl, moved], **KW)
    np.testing.assert_allclose(D[0, 0], D[0, 1], rtol=1e-4)


# --- cross-checks ------------------------------------------------------------------------


def test_matrix_matches_pairwise_similarity(family):
    D, info = jaxstrain.similarity_matrix(family, return_info=True, **KW)
    assert D.shape == (4, 4)
    np.testing.assert_array_equal(np.diag(D), 0.0)
    np.testing.assert_array_equal(np.diag(info["result"]), -1)
    assert np.all(info["result"][~np.eye(4, dtype=bool)] == 0)
    grids = as_grid_surfaces(family, GRID)
    for i, j in [(0, 2), (2, 0), (0, 3), (1, 3)]:
        a = jax.tree.map(lambda p, i=i: p[i], grids)
        b = jax.tree.map(lambda p, j=j: p[j], grids)
        one = float(jaxstrain.similarity(a, b, **ONE))
        np.testing.assert_allclose(D[i, j], one, rtol=1e-3, atol=1e-7)
    assert D[0, 1] < 1e-5 and D[1, 0] < 1e-5  # copies
    assert D[0, 3] > D[0, 2] > 1e-3


def test_symmetric_matrix_and_targets(family):
    D = jaxstrain.similarity_matrix(family, **KW)
    S = jaxstrain.similarity_matrix(family, symmetric=True, **KW)
    np.testing.assert_allclose(S, S.T)
    np.testing.assert_allclose(S, 0.5 * (D + D.T), rtol=1e-6, atol=1e-12)
    T = jaxstrain.similarity_matrix(family[:2], family[2:], **KW)
    np.testing.assert_allclose(T, D[:2, 2:], rtol=1e-5, atol=1e-9)
    TS = jaxstrain.similarity_matrix(family[:2], family[2:], symmetric=True, **KW)
    np.testing.assert_allclose(TS, S[:2, 2:], rtol=1e-5, atol=1e-9)


def test_chunking_and_padding_do_not_change_values(family):
    a = jaxstrain.similarity_matrix(family, **KW)  # 12 pairs in chunks of 4
    b = jaxstrain.similarity_matrix(family[:3], **KW)  # 6 pairs: last chunk padded
    # other batch companions: equal to rounding (near-zero copies converge to noise ~1e-10)
    np.testing.assert_allclose(b, a[:3, :3], rtol=1e-5, atol=1e-9)


def test_stacked_grid_surface_input(family):
    stacked = as_grid_surfaces(family, GRID)
    assert isinstance(stacked, GridSurface) and stacked.points.shape[0] == 4
    np.testing.assert_array_equal(
        jaxstrain.similarity_matrix(stacked, **KW), jaxstrain.similarity_matrix(family, **KW)
    )


def test_progress_bar(family, capsys):
    jaxstrain.similarity_matrix(family[:2], progress=True, **KW)
    assert "similarity" in capsys.readouterr().err


def test_not_converged_raises_or_reports(family):
    with pytest.raises(RuntimeError, match="did not converge"):
        jaxstrain.similarity_matrix(family[:2], grid=GRID, max_iterations=1, chunk_size=4)
    D, info = jaxstrain.similarity_matrix(
        family[:2], grid=GRID, max_iterations=1, chunk_size=4, throw=False, return_info=True
    )
    assert np.all(np.isfinite(D)) and info["result"][0, 1] == 1 and info["iterations"][0, 1] == 1


# --- bad input -------------------------------------------------------------------------


@pytest.mark.bad_shapes
def test_bad_input(family):
    patch = shapes.sphere_patch()
    with pytest.raises(ValueError, match="periodic_s"):
        jaxstrain.similarity_matrix([family[0], patch], **KW)
    with pytest.raises(ValueError, match="periodic_s"):
        jaxstrain.similarity(family[0], patch)
    with pytest.raises(ValueError, match="shapes"):
        jaxstrain.similarity_matrix([], **KW)
    with pytest.raises(ValueError, match=r"shapes\[1\]"):
        jaxstrain.similarity_matrix([family[0], "cylinder"], **KW)
    with pytest.raises(ValueError, match="features"):
        jaxstrain.similarity_matrix(family, features=([[0.5, 0.5]], [[0.5, 0.5]], 1.0), **KW)
    with pytest.raises(ValueError, match="grid"):
        jaxstrain.similarity_matrix(family, grid=(2, 5))
    with pytest.raises(ValueError, match="chunk_size"):
        jaxstrain.similarity_matrix(family, grid=GRID, chunk_size=0)
    with pytest.raises(ValueError, match="boundary"):
        jaxstrain.similarity_matrix(family, grid=GRID, boundary="glued")


# --- batch independence (issue 8): a stalled relaxation must not depend on its companions ---


def _projected_system(big):
    """A projected SPD system whose right side is dominated by the ring rotation that
    `keep_ring_rotation` projects out (as in the relaxation's global step near convergence)."""
    import jax.numpy as jnp

    from jaxstrain._relax._grid import ring_projector

    ns, nt = 8, 6
    n = ns * nt * 2
    rng = np.random.default_rng(0)
    Q = rng.normal(size=(n, n))
    A = Q @ Q.T / n + 0.05 * np.eye(n)
    mask = np.ones((ns, nt, 2))
    mask[:, [0, -1], 1] = 0  # sliding rings: t held
    ring = np.zeros((ns, nt, 2))
    ring[:, 0, 0], ring[:, -1, 0] = 1.0, -1.0  # a rotation of the end rings (projected out)
    rhs = mask * rng.normal(size=(ns, nt, 2)) * 1e-4 + big * ring
    P = ring_projector(jnp.asarray(mask, jnp.float32))
    A32 = jnp.asarray(A, jnp.float32)
    Minv = jnp.broadcast_to(jnp.eye(2, dtype=jnp.float32), (ns, nt, 2, 2))
    # reference: the float64 minimum-norm solution of P A P x = P b
    Pm = np.asarray(jax.vmap(lambda e: P(e.reshape(ns, nt, 2)).ravel())(jnp.eye(n, dtype=jnp.float32)))
    Pm = Pm.astype(np.float64)
    ref = np.linalg.lstsq(Pm @ A @ Pm, Pm @ rhs.ravel(), rcond=1e-10)[0]
    return (lambda v: (A32 @ v.ravel()).reshape(v.shape)), jnp.asarray(rhs, jnp.float32), Minv, P, ref


def _solve_projected(big):
    from jaxstrain._relax._pcg import pcg

    matvec, rhs, Minv, P, ref = _projected_system(big)
    x, steps, rel = jax.jit(
        lambda b: pcg(matvec, b, Minv, rtol=1e-5, max_steps=200, project=P)
    )(rhs)
    err = np.linalg.norm(np.asarray(x, np.float64).ravel() - ref) / np.linalg.norm(ref)
    return err, int(steps), float(rel)


@pytest.mark.parametrize("big", [0.1, 1.0, 10.0])
def test_projected_pcg_with_large_removed_component(big):  # before the fix: err 0.09, 2e13, 2e13
    """The cause of the stalls: CG stagnated on the rounding residue of `P(b)` and its iterate
    blew up (|x| 1e10 for |x_ref| 3e-3), the fold check then halved the step to nothing."""
    err, steps, rel = _solve_projected(big)
    assert err < 1e-2, (err, steps, rel)  # rtol 1e-5 on the residual allows ~1e-3 here


@pytest.mark.parametrize("big", [0.1, 1.0, 10.0])
def test_projected_pcg_reaches_its_tolerance(big):
    """The residual is re-projected each step (`r = P(r - alpha A p)`), so rounding leaves no
    unreducible residue of `P(b)`: CG reaches `rtol` in few steps."""
    err, steps, rel = _solve_projected(big)
    assert rel <= 1e-5 and steps < 100, (err, steps, rel)


@pytest.mark.slow  # two compiles of a 2-level 16 x 11 relaxation (about 30 s on 2 cores)
def test_pair_value_does_not_depend_on_its_batch():
    """Bent tubes 16 / 10 (the example's family, levels=2), alone and among 15 companions: before
    the pcg fix the chunk of 16 stalled (result 2) on this pair, and another pair ended at 8.1
    instead of 6e-3."""
    tubes = [
        shapes.skewed(shapes.bent_cylinder(1.0, 2.0, b), 0.03 * (k % 3), 0.02 * ((k + 1) % 3))
        for k, b in enumerate([16.0, 10.0, 7.0, 5.0, 4.0])
    ]
    kw = dict(grid=(16, 11), levels=2, throw=False, return_info=True)
    D16, info16 = jaxstrain.similarity_matrix(tubes, chunk_size=16, **kw)
    D1, info1 = jaxstrain.similarity_matrix(tubes[:2], chunk_size=1, **kw)
    assert info1["result"][0, 1] == 0 and info16["result"][0, 1] == 0
    np.testing.assert_allclose(D16[:2, :2], D1, rtol=1e-3)
    off = ~np.eye(5, dtype=bool)
    # no stall, nothing non-finite, no divergence (converged, stagnated or out of iterations:
    # which of those a pair ends in moves with rounding, e.g. pair (4, 1) converged before the
    # trigonometry-free principal directions and stagnates since, at 0.0117 instead of 0.0116)
    assert not np.isin(info16["result"][off], [STALLED, NONFINITE, DIVERGED]).any(), info16["result"]
    # the distance grows with the difference in bend (row 0: 16 against 10, 7, 5, 4)
    assert np.all(np.diff(D16[0, 1:]) > 0), D16[0]


def test_pair_of_meshes_equals_its_matrix_entry():
    """Issue 26: `similarity` of two meshes relaxed each mesh's own smooth surface while the
    matrix samples every shape on one grid (up to 7.3% apart on LV tube frames); now a pair is
    sampled as the matrix samples it, so the entries of the first row agree."""
    import warnings

    from tests.mesh_fixtures import jittered_cylinder, regular_cylinder

    V, F, _ = regular_cylinder(24, 9)
    W, G, _ = jittered_cylinder(23, 9, seed=1)
    W = W * np.array([1.1, 1.1, 0.95])  # wider and shorter, another triangulation
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = jaxstrain.MeshSurface(V, F), jaxstrain.MeshSurface(W, G)
        # b -> a levels off near iteration 7 and then cycles (energy +-1e-3 relative): it stops
        # by stagnation, measured after 62 to 101 iterations by the path's rounding (past 40)
        kw, one_kw = dict(KW, max_iterations=300), dict(ONE, max_iterations=300)
        D = jaxstrain.similarity_matrix([a, b], **kw)
        one = float(jaxstrain.similarity(a, b, **one_kw))
        both = float(jaxstrain.similarity(a, b, symmetric=True, **one_kw))
    assert one > 1e-3
    np.testing.assert_allclose(one, D[0, 1], rtol=1e-3)
    assert np.isfinite(both) and both > 0
