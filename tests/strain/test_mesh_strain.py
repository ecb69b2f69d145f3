"""Per-face mesh strain: independent NumPy reference, real LV data, gradients, face_to_vertex, bad input."""

from importlib.resources import files

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from jax.test_util import check_grads

import jaxstrain as js
from jaxstrain._mesh._checks import check_mesh, face_areas
from tests.conftest import tol

DATA = files("jaxstrain") / "data" / "heart-bivme"


def _load(name):
    m = trimesh.load(str(DATA / name), process=False, force="mesh")
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def _tube(n_s=12, n_t=6):
    """A small open tube (triangulated cylinder), vertices (#V, 3), faces (#F, 3)."""
    s, t = np.meshgrid(np.arange(n_s) / n_s, np.linspace(0, 1, n_t), indexing="ij")
    V = np.stack([np.cos(2 * np.pi * s), np.sin(2 * np.pi * s), 2 * t], -1).reshape(-1, 3)
    idx = np.arange(n_s * n_t).reshape(n_s, n_t)
    a, b = idx[:, :-1], np.roll(idx, -1, 0)[:, :-1]
    c, d = np.roll(idx, -1, 0)[:, 1:], idx[:, 1:]
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, F


def _numpy_reference(V_ref, V_def, F):
    """Independent per-triangle strain from metric tensors: eig(G^-1 G~) = lambda^2."""
    Er = np.stack([V_ref[F[:, 1]] - V_ref[F[:, 0]], V_ref[F[:, 2]] - V_ref[F[:, 0]]], -1)  # (#F, 3, 2)
    Ed = np.stack([V_def[F[:, 1]] - V_def[F[:, 0]], V_def[F[:, 2]] - V_def[F[:, 0]]], -1)
    G = np.swapaxes(Er, 1, 2) @ Er
    Gt = np.swapaxes(Ed, 1, 2) @ Ed
    lam2 = np.sort(np.linalg.eigvals(np.linalg.solve(G, Gt)).real, axis=-1)[:, ::-1]
    E = (lam2 - 1) / 2
    # 3D map A with A [e1 e2 n] = [e1~ e2~ n~] (3x3 solve); principal directions from A^T A on the plane
    nr = np.cross(Er[..., 0], Er[..., 1])
    nd = np.cross(Ed[..., 0], Ed[..., 1])
    P = np.concatenate([Er, nr[..., None] / np.linalg.norm(nr, axis=-1)[:, None, None]], -1)
    Q = np.concatenate([Ed, nd[..., None] / np.linalg.norm(nd, axis=-1)[:, None, None]], -1)
    A = Q @ np.linalg.inv(P)
    J = np.linalg.det(A)
    return E[:, 0], E[:, 1], J, A, nr / np.linalg.norm(nr, axis=-1, keepdims=True)


def _deform(V, seed=0):
    rng = np.random.default_rng(seed)
    M = np.diag([1.2, 0.85, 1.1]) + 0.1 * rng.normal(size=(3, 3))
    return V @ M.T + 0.05 * np.sin(3 * V[:, [1, 2, 0]]) + rng.normal(size=3)


def test_matches_independent_per_triangle_computation(precision):
    V, F = _tube()
    Vd = _deform(V)
    f = js.mesh_strain(V, Vd, F)
    E1, E2, J, A, n = _numpy_reference(V, Vd, F)
    t = tol(precision, 2e-5, 1e-11)
    np.testing.assert_allclose(f.E1, E1, atol=t)
    np.testing.assert_allclose(f.E2, E2, atol=t)
    np.testing.assert_allclose(f.J, J, rtol=t)
    np.testing.assert_allclose(f.energy, E1**2 + E2**2, atol=t)
    # principal directions: A^T A restricted to the tangent plane has eigenvector dir1 with 1 + 2 E1
    d1 = np.asarray(f.dir1, float)
    np.testing.assert_allclose(np.sum(d1 * n, -1), 0.0, atol=t)
    C = np.swapaxes(A, 1, 2) @ A
    Cd = np.einsum("nij,nj->ni", C, d1)
    Cd -= np.sum(Cd * n, -1, keepdims=True) * n  # project onto the plane
    np.testing.assert_allclose(Cd, (1 + 2 * E1)[:, None] * d1, atol=50 * t)
    # dir1_def is the normalised image of dir1
    Ad = np.einsum("nij,nj->ni", A, d1)
    np.testing.assert_allclose(f.dir1_def, Ad / np.linalg.norm(Ad, axis=-1, keepdims=True), atol=50 * t)
    assert np.all(np.asarray(f.E1) >= np.asarray(f.E2))


def test_rigid_motion_and_uniform_scale():
    V, F = _tube()
    th = 0.7
    Q = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
    f = js.mesh_strain(V, V @ Q.T + 3.0, F)
    np.testing.assert_allclose(f.E1, 0.0, atol=1e-5)
    np.testing.assert_allclose(f.E2, 0.0, atol=1e-5)
    g = js.mesh_strain(V, 1.5 * V, F)
    np.testing.assert_allclose(g.E1, (1.5**2 - 1) / 2, atol=1e-5)
    np.testing.assert_allclose(g.E2, (1.5**2 - 1) / 2, atol=1e-5)


def test_lv_endocardium_area_weighted_J_is_area_ratio():
    with jax.enable_x64(True):
        V0, F = _load("patient1_LV_ENDOCARDIAL_000.obj")
        V8, F8 = _load("patient1_LV_ENDOCARDIAL_008.obj")
        assert np.array_equal(F, F8)
        f = js.mesh_strain(V0, V8, F)
        A0, A8 = face_areas(V0, F), face_areas(V8, F)
        mean_J = float(np.sum(np.asarray(f.J) * A0) / A0.sum())
        ratio = A8.sum() / A0.sum()
        assert ratio == pytest.approx(0.593, abs=5e-4)
        assert mean_J == pytest.approx(ratio, rel=1e-6)
        assert np.all(np.asarray(f.E1) >= np.asarray(f.E2))
        assert np.all(np.isfinite(np.asarray(f.energy)))


def test_lv_endocardium_float32():
    V0, F = _load("patient1_LV_ENDOCARDIAL_000.obj")
    V8, _ = _load("patient1_LV_ENDOCARDIAL_008.obj")
    f = js.mesh_strain(V0.astype(np.float32), V8.astype(np.float32), F)
    A0, A8 = face_areas(V0, F), face_areas(V8, F)
    assert float(np.sum(np.asarray(f.J) * A0) / A0.sum()) == pytest.approx(A8.sum() / A0.sum(), rel=1e-5)


# ---------------------------------------------------------------- gradients


def _energy(V_ref, F):
    def energy(V_def):
        return jnp.sum(js.mesh_strain(V_ref, V_def, F).energy)

    return energy


@pytest.mark.slow  # 25-80 s on 2 shared cores (durations of a full run)
def test_gradient_zero_at_identity_and_fd_away():
    with jax.enable_x64(True):
        V, F = _tube(8, 4)
        Vj, Fj = jnp.asarray(V), jnp.asarray(F)
        g = jax.grad(_energy(Vj, Fj))(Vj)
        assert np.all(np.isfinite(g))
        np.testing.assert_allclose(g, 0.0, atol=1e-12)
        g = jax.grad(_energy(Vj, Fj))(1.3 * Vj)  # isotropic strain: repeated principal values
        assert np.all(np.isfinite(g))
        Vd = jnp.asarray(_deform(V, 1))
        check_grads(_energy(Vj, Fj), (Vd,), order=1, modes=["rev"], atol=1e-6, rtol=1e-5)
        # gradients of the directions are finite at the identity too
        gd = jax.grad(lambda X: jnp.sum(js.mesh_strain(Vj, X, Fj).dir1_def))(Vj)
        assert np.all(np.isfinite(gd))


# ---------------------------------------------------------------- face_to_vertex


@pytest.mark.bad_shapes
def test_face_to_vertex():
    V, F = _tube()
    nf = F.shape[0]
    ones = js.face_to_vertex(np.ones(nf), V, F)
    np.testing.assert_allclose(ones, 1.0, rtol=1e-6)
    vals = np.arange(nf, dtype=float)
    out = np.asarray(js.face_to_vertex(vals, V, F))
    A = face_areas(V, F)
    ref = np.zeros(V.shape[0])
    w = np.zeros(V.shape[0])
    for k in range(3):
        np.add.at(ref, F[:, k], A * vals)
        np.add.at(w, F[:, k], A)
    np.testing.assert_allclose(out, ref / w, rtol=1e-5)
    tens = js.face_to_vertex(js.mesh_strain(V, 1.2 * V, F).green, V, F)
    assert tens.shape == (V.shape[0], 2, 2)
    # a vertex in no face gets 0
    V2 = np.concatenate([V, [[9.0, 9.0, 9.0]]])
    assert float(js.face_to_vertex(np.ones(nf), V2, F)[-1]) == 0.0
    with pytest.raises(ValueError, match="values"):
        js.face_to_vertex(np.ones(nf + 1), V, F)


# ---------------------------------------------------------------- bad input


@pytest.mark.bad_shapes
def test_bad_input():
    V, F = _tube()
    Vd = 1.1 * V
    with pytest.raises(ValueError, match=r"V_ref must have shape \(#V, 3\)"):
        js.mesh_strain(V[:, :2], Vd, F)
    with pytest.raises(ValueError, match=r"V_def must have shape"):
        js.mesh_strain(V, Vd[:, :2], F)
    with pytest.raises(ValueError, match=r"F must have shape \(#F, 3\)"):
        js.mesh_strain(V, Vd, F[:, :2])
    with pytest.raises(ValueError, match="V_ref and V_def"):
        js.mesh_strain(V, Vd[:-1], F)
    bad = V.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="V_ref has NaN or inf"):
        js.mesh_strain(bad, Vd, F)
    bad = Vd.copy()
    bad[2, 0] = np.inf
    with pytest.raises(ValueError, match="V_def has NaN or inf"):
        js.mesh_strain(V, bad, F)
    F_bad = F.copy()
    F_bad[0, 0] = V.shape[0]
    with pytest.raises(ValueError, match="F has vertex indices out of range"):
        js.mesh_strain(V, Vd, F_bad)
    F_bad[0, 0] = -1
    with pytest.raises(ValueError, match="out of range"):
        js.mesh_strain(V, Vd, F_bad)
    F_deg = F.copy()
    F_deg[0] = [0, 0, 1]
    with pytest.raises(ValueError, match="zero-area"):
        js.mesh_strain(V, Vd, F_deg)
    Vd_flat = Vd.copy()
    Vd_flat[F[0, 2]] = Vd_flat[F[0, 0]]
    with pytest.raises(ValueError, match="V_def has [0-9]+ zero-area"):
        js.mesh_strain(V, Vd_flat, F)
    with pytest.raises(ValueError, match="integer"):
        js.mesh_strain(V, Vd, F + 0.5)
    with pytest.raises(ValueError, match="empty"):
        js.mesh_strain(V, Vd, np.zeros((0, 3), int))


def test_check_mesh_accepts_float_indices_and_degenerate_when_allowed():
    V, F = _tube()
    _, F2 = check_mesh(V, F.astype(float))
    assert np.issubdtype(F2.dtype, np.integer)
    F_deg = F.copy()
    F_deg[0] = [0, 0, 1]
    check_mesh(V, F_deg, allow_degenerate=True)


def test_principal_strains_equal_the_full_field(precision):
    V, F = _tube()
    W = _deform(V, seed=3)
    E1, E2 = js.mesh_principal_strains(V, W, F)
    f = js.mesh_strain(V, W, F)
    np.testing.assert_allclose(E1, f.E1, atol=tol(precision, 1e-5, 1e-12))
    np.testing.assert_allclose(E2, f.E2, atol=tol(precision, 1e-5, 1e-12))
    assert np.all(np.asarray(E1) >= np.asarray(E2))
    with pytest.raises(ValueError, match="F"):
        js.mesh_principal_strains(V, W, F + V.shape[0])


def test_small_strain_keeps_relative_precision_in_float32():
    """Strain 1e-4 on a mesh at coordinate scale 100: E is formed from edge-length
    differences (no `1 - 1` cancellation): measured error 2.6e-7 in float32."""
    V, F = _tube()
    V = 100.0 * V + 37.0
    W = V * (1.0 + np.array([1e-4, 2e-4, -1e-4]))
    E1_64, E2_64, *_ = _numpy_reference(V, W, F)
    f = js.mesh_strain(V.astype(np.float32), W.astype(np.float32), F)
    # float32 rounding of the inputs themselves limits this (~6e-8 * 137 / edge 50)
    np.testing.assert_allclose(f.E1, E1_64, atol=1e-6)
    np.testing.assert_allclose(f.E2, E2_64, atol=1e-6)
