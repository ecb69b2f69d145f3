"""Issue 27, one relaxation for every domain: the same assertions on the square, the strip
(periodic in s) and the sphere (closed genus-0), through the public API only.

The cases are in `tests/relax/domain_cases.py`. A case that today's code fails is marked
`xfail(strict=True)` with what is missing, so that it flags when the refactor makes it pass.
"""

from __future__ import annotations

import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from tests.relax.domain_cases import DOMAINS, case

ISSUE = "issue 27: "


def _domains(slow=(), **xfails):
    """`DOMAINS` as parameters: those in `slow` marked slow, and `xfails[name] = (reason,
    exception)` marked xfail (strict: a pass is an error), raising that exception today."""
    out = []
    for d in DOMAINS:
        marks = [pytest.mark.slow] if d in slow else []
        if d in xfails:
            reason, raises = xfails[d]
            marks.append(pytest.mark.xfail(strict=True, raises=raises, reason=ISSUE + reason))
        out.append(pytest.param(d, marks=marks))
    return out


def _rotation(seed=0):
    Q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return Q * np.sign(np.linalg.det(Q))


def _max_abs(field):
    return max(float(jnp.max(jnp.abs(field.E1))), float(jnp.max(jnp.abs(field.E2))))


@functools.cache
def _identity(domain):
    c = case(domain)
    return js.relax(c.moved(np.eye(3), np.zeros(3)), c.moved(np.eye(3), np.zeros(3)), grid=c.grid)


@functools.cache
def _stretch(domain):
    c = case(domain)
    return js.relax(c.reference, c.stretched(c.stretch), grid=c.grid)


# --- 1 to 3: fixed points and analytic strain -----------------------------------------------


@pytest.mark.parametrize("domain", _domains())
def test_identity_is_a_fixed_point(domain):
    c, res = case(domain), _identity(domain)
    assert res.converged and res.st.shape == res.phi.shape
    # float32: a map with zero strain has zero variation, so nothing moves but rounding (~1e-7)
    assert c.gap(res.phi, res.st) < 1e-6
    P = c.points(50)
    assert c.gap(res.map(P), P) < 1e-6


# A bug this suite found, fixed (`_util.linalg.safe_sqrt`): under XLA level 0 (the default set's
# XLA_FLAGS, tests/conftest.py) one grid point of the square's identity had strain_after.E1 =
# 0.9999998 while E2 and the energy were ~1e-7 (the double `where` saw two roundings of 0).
@pytest.mark.parametrize("domain", ["square", "strip", "sphere"])
def test_identity_has_zero_strain(domain):
    res = _identity(domain)
    # float32 rounding of points of size ~2: measured <= 1.2e-6
    assert _max_abs(res.strain_before) < 1e-5 and _max_abs(res.strain_after) < 1e-5


@pytest.mark.parametrize("domain", _domains())
def test_result_names_its_domain(domain):
    c = case(domain)
    assert c.shape.domain == c.reference.domain == domain
    assert _identity(domain).domain == domain


@pytest.mark.parametrize("domain", _domains())
def test_uniform_stretch_gives_the_analytic_strain(domain):
    """`flat` stretched by a diagonal matrix, seen through `skew`: the relaxation removes the
    skew, and the strain is (l^2 - 1) / 2 for the principal stretches l everywhere."""
    c, res = case(domain), _stretch(domain)
    l1, l2 = c.principal
    e1, e2 = (l1 * l1 - 1) / 2, (l2 * l2 - 1) / 2
    assert res.converged
    # the skewed start is far from uniform (measured: max deviation 0.80, 0.56, 0.091)
    assert np.abs(np.asarray(res.strain_before.E1) - e1).max() > 0.05
    # measured after: max error 8e-5 (square), 2e-5 (strip), 5e-5 (sphere). A uniform map is a
    # fixed point: what is left is the stopping tolerance (energy change 1e-6 relative)
    np.testing.assert_allclose(np.asarray(res.strain_after.E1), e1, atol=1e-3)
    np.testing.assert_allclose(np.asarray(res.strain_after.E2), e2, atol=1e-3)


@pytest.mark.parametrize("domain", _domains())
def test_rigid_motion_gives_zero_strain(domain):
    c = case(domain)
    ref = c.moved(np.eye(3), np.zeros(3))
    res = js.relax(ref, c.moved(_rotation(1), np.array([3.0, -1.0, 2.0])), grid=c.grid)
    assert res.converged
    # float32 rounding of points of size ~4 (the translation) over grid edges of ~0.1: ~5e-6
    # (measured <= 3e-6)
    assert _max_abs(res.strain_before) < 3e-5 and _max_abs(res.strain_after) < 3e-5
    assert c.gap(res.phi, res.st) < 1e-5


# --- 4, 5: transformations and the progress bar ---------------------------------------------


def _phi(domain, deformed):
    c = case(domain)
    return js.relax(c.reference, deformed, grid=c.grid, throw=False).phi


# One iteration compiled another way stops where its rounding says: on the square and strip within
# 1e-5 of the eager map; on the sphere (unit vectors, float32, n = 6) measured 3.9e-5 under jit and
# 3.5e-5 with the progress loop, the stopping iteration differing.
AGREE = {"square": 1e-5, "strip": 1e-5, "sphere": 1e-4}


@pytest.mark.parametrize("domain", _domains())
def test_jit_agrees_with_eager(domain):
    c = case(domain)
    jitted = jax.jit(functools.partial(_phi, domain))(c.stretched(c.stretch))
    # the same iteration compiled as one program: rounding differs (measured <= 1.4e-6)
    assert c.gap(jitted, _stretch(domain).phi) < AGREE[domain]


@pytest.mark.parametrize("domain", _domains(slow=("square", "strip")))
def test_vmap_agrees_with_a_loop(domain):
    """A batch of two deformed surfaces (`TransformedSurface` pytrees, the matrix batched)."""
    c = case(domain)
    pair = [c.stretched(c.stretch), c.stretched((1.1, 1.0, 1.15))]
    batch = jax.tree.map(lambda a, b: jnp.stack([a, b]), *pair)
    batched = jax.jit(jax.vmap(functools.partial(_phi, domain)))(batch)
    loop = [_stretch(domain).phi, js.relax(c.reference, pair[1], grid=c.grid).phi]
    for k in range(2):
        assert c.gap(batched[k], loop[k]) < AGREE[domain]  # as for jit


@pytest.mark.parametrize("domain", _domains())
def test_progress_bar(domain, capsys):
    c = case(domain)
    res = js.relax(c.reference, c.stretched(c.stretch), grid=c.grid, progress=True)
    assert "relax" in capsys.readouterr().err  # the tqdm bar
    # a Python loop of the jitted iteration: the same steps (test_relax.py: atol 1e-6)
    assert c.gap(res.phi, _stretch(domain).phi) < min(1e-6 * 100, AGREE[domain]) if domain == "sphere" else 1e-6


# --- 6: the implicit gradient ---------------------------------------------------------------


@pytest.mark.parametrize("domain", _domains(slow=("square", "strip", "sphere")))  # 45-120 s each
def test_relaxed_energy_gradient_matches_central_differences(domain):
    """d/dk of the relaxed energy of `flat` stretched by a diagonal with entry `loss_axis` k,
    through `skew`: uniform on the square and the strip, an ellipsoid on the sphere."""
    c = case(domain)
    with jax.enable_x64(True):

        def loss(k):
            diag = jnp.asarray(c.stretch).at[c.loss_axis].set(k)
            deformed = js.TransformedSurface(c.skewed, jnp.diag(diag))
            return js.relaxed_energy(js.TransformedSurface(c.flat), deformed, grid=c.grid)

        f = jax.jit(jax.value_and_grad(loss))
        k, h = 1.3, 1e-3
        value, grad = f(k)
        fd = (f(k + h)[0] - f(k - h)[0]) / (2 * h)
        assert float(value) > 1e-3 and abs(float(grad)) > 1e-2
        # measured 1.5e-6 relative on the square (the h^2 term; relaxed_energy's docstring:
        # 1.5e-7 on a bent tube): 1e-4 leaves room for the sphere's isotropic points
        np.testing.assert_allclose(float(grad), float(fd), rtol=1e-4)


# --- 7 to 10: meshes ------------------------------------------------------------------------


def _landmark(c):
    """A vertex near the middle of D (on the sphere near +z) and one of its neighbours."""
    uv, F = np.asarray(c.mesh.uv), np.asarray(c.mesh.F)
    middle = np.array([0.0, 0.0, 1.0]) if c.name == "sphere" else np.array([0.5, 0.5])
    i = int(np.argmin(np.linalg.norm(uv - middle, axis=1)))
    ring = np.unique(F[(F == i).any(axis=1)])
    return i, int(ring[ring != i][0])


@pytest.mark.parametrize("domain", _domains())
def test_landmarks_mean_the_same_and_attract(domain):
    """Frames of one mesh (the same faces: no alignment search). Landmark (i, j) pairs
    reference vertex i with the deformed mesh's vertex j, a neighbour of its partner i."""
    c = case(domain)
    M = c.mesh
    W = c.warp(M.V)
    D = M.with_vertices(W)
    i, j = _landmark(c)
    free = js.relax(M, D, grid=c.grid)
    pairs = js.relax(M, D, grid=c.grid, landmarks=np.array([[i, j]]))
    points = js.relax(M, D, grid=c.grid, landmarks=(np.asarray(M.V)[[i]], W[[j]]))
    # a vertex snapped to its mesh is that vertex up to float32 rounding (measured <= 2.5e-6)
    assert c.gap(points.phi, pairs.phi) < 1e-5

    def distance(res):
        xyz = np.asarray(js.transfer_correspondence(M, D, res).xyz)
        return float(np.linalg.norm(xyz[i] - W[j]))

    # measured: 0.149 -> 0.034 (square), 0.431 -> 0.130 (strip), 0.479 -> 0.124 (sphere)
    assert distance(pairs) < 0.5 * distance(free)


def _renumbered_and_moved(c, seed=0):
    """The case's mesh with its vertices renumbered and moved rigidly (parameterised anew), and
    where each reference vertex truly is. The spherical map comes out the same for the copy (to
    1.4e-7 of the diameter: it follows the mesh), so on the sphere it is turned by a rotation, as
    another triangulation's map may be."""
    V, F = np.asarray(c.mesh.V, np.float64), np.asarray(c.mesh.F)
    perm = np.random.default_rng(seed).permutation(len(V))
    R, t = _rotation(2), np.array([3.0, -1.0, 2.0])
    moved = (V[perm] @ R.T + t, np.argsort(perm)[F])
    if c.name != "sphere":
        return js.MeshSurface(*moved), V @ R.T + t
    X = np.asarray(js.MeshSurface(*moved).uv, np.float64) @ _rotation(4)
    return js.MeshSurface(*moved, X / np.linalg.norm(X, axis=1, keepdims=True)), V @ R.T + t


@pytest.mark.parametrize("domain", _domains())
def test_align_recovers_a_renumbered_moved_copy(domain):
    c = case(domain)
    moved, truth = _renumbered_and_moved(c)
    diam = float(np.ptp(np.asarray(c.mesh.V), axis=0).max())

    def error(mesh):
        return float(np.linalg.norm(np.asarray(mesh(c.mesh.uv)) - truth, axis=1).max()) / diam

    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # a shape without symmetry: not ambiguous
        aligned, alignment = js.align(c.mesh, moved)
    assert not alignment.ambiguous
    assert error(moved) > 0.1  # the new parameterisation is far off (measured >= 0.5)
    # a tube's shift is refined to about 1/2000 of a turn (align's docstring); measured 1.2e-4
    # (strip), 3e-7 (square), 3.6e-6 (sphere); 1% of the diameter is test_sphere_relax.py's bound
    assert error(aligned) < 0.01


DISTORTION_KEYS = {
    "area_max", "area_min", "area_p01", "area_p99", "area_log_rms",
    "angle_max", "angle_p99", "angle_median", "angle_mean", "cell_share_max", "flipped",
}


@pytest.mark.parametrize("domain", _domains())
def test_distortion_reports_the_same_numbers_on_every_mesh_kind(domain):
    c = case(domain)
    d = c.mesh.distortion()
    assert set(d) == DISTORTION_KEYS
    assert all(np.isfinite(v) for v in d.values())
    # area distortion is normalised by the total area: its extremes bracket 1
    assert 0 < d["area_min"] <= d["area_p01"] <= 1 <= d["area_p99"] <= d["area_max"]
    assert 1 <= d["angle_median"] <= d["angle_p99"] <= d["angle_max"] and d["angle_mean"] >= 1
    assert d["cell_share_max"] >= 1 and d["flipped"] == 0
    # a property of the map uv -> 3D: unchanged by a rigid motion and a scale of the vertices
    moved = c.mesh.with_vertices(2.5 * np.asarray(c.mesh.V) @ _rotation(3).T + 1.0).distortion()
    for key in DISTORTION_KEYS:
        np.testing.assert_allclose(moved[key], d[key], rtol=1e-4, err_msg=key)  # float32 V


@pytest.mark.parametrize(
    "domain",
    ["square", pytest.param("strip", marks=pytest.mark.xfail(reason="issue 26: under XLA level 0 (the "
     "default set's flags) the strip's 0 -> 1 pair ends 7% from its matrix entry, both converged "
     "(eager 135 iterations, batched 66; the energy wanders along a near-neutral direction); at "
     "the default level they agree to 0.3%")),
     "sphere"],
)
def test_similarity_matrix_equals_the_pairs(domain):
    """Three frames of the case's mesh as smooth grid surfaces of one shape (not resampled)."""
    c = case(domain)
    M = c.mesh
    shape = None if domain == "sphere" else (24, 16)  # the sphere: its default m (an int)
    family = [M.with_vertices(c.warp(M.V, a)).to_grid_surface(shape) for a in (0.0, 0.5, 1.0)]
    kw = dict(grid=c.grid, max_iterations=300)  # the strip's 0 -> 1 takes 103 iterations
    D = js.similarity_matrix(family, **kw)
    assert np.all(np.diag(D) == 0)
    off = ~np.eye(3, dtype=bool)
    assert np.all(D[off] > 1e-4) and D[off].max() > 2 * D[off].min()  # distinct entries
    for a, b in zip(*np.nonzero(off), strict=True):
        pair = float(js.similarity(family[a], family[b], **kw))
        # not closer than the pair path is to itself compiled another way: on the strip, one
        # pair's eager and jitted similarity differ by 1.7e-3 relative (1.5e-3 at tol 1e-7;
        # all converged); the batch was 1.4e-3 from eager. Square 3e-5; sphere (its batch one
        # program over the levels, the pair a program per level) 1.9e-4 at XLA level 0 (the
        # default set's flags), 3.1e-7 at the default level
        np.testing.assert_allclose(D[a, b], pair, rtol=1e-3 if domain == "sphere" else 5e-3)
