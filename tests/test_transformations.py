"""Every public function under `jax.jit`, `jax.grad` and `jax.vmap` (where that makes sense):
the same values as eagerly, finite gradients, and input checks that still fire when traced
(`equinox.error_if`: an error at run time, never silent values)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain import shapes

METHODS = ("analytic", "neighbors", "paper")
REF, DFM = shapes.cylinder(1.0, 2.0), shapes.twisted_cylinder(1.2, 1.8, 0.3)
ST = jnp.stack(jnp.meshgrid(jnp.linspace(0.1, 0.9, 4), jnp.linspace(0.1, 0.9, 3), indexing="ij"), -1)


def _close(a, b, tol=2e-5):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=tol, rtol=tol)


def _tube(ns=8, nt=5):
    s, t = np.meshgrid(np.arange(ns) / ns, np.linspace(0, 1, nt), indexing="ij")
    V = np.stack([np.cos(2 * np.pi * s), np.sin(2 * np.pi * s), 2 * t], -1).reshape(-1, 3)
    idx = np.arange(ns * nt).reshape(ns, nt)
    i1 = np.roll(idx, -1, 0)
    F = np.concatenate(
        [
            np.stack([idx[:, :-1], i1[:, :-1], i1[:, 1:]], -1).reshape(-1, 3),
            np.stack([idx[:, :-1], i1[:, 1:], idx[:, 1:]], -1).reshape(-1, 3),
        ]
    )
    uv = np.stack([s.ravel(), t.ravel()], -1)
    return jnp.asarray(V, jnp.float32), jnp.asarray(F), uv


V, F, UV = _tube()
VD = V * jnp.asarray([1.2, 1.2, 0.9], jnp.float32)
RUNTIME_ERROR = (RuntimeError, ValueError)  # equinox.error_if raises a RuntimeError subclass


# ---------------------------------------------------------------- per-face strain


@pytest.mark.parametrize("fn", [js.mesh_strain, js.mesh_principal_strains])
def test_mesh_strain_jit_vmap_grad(fn):
    eager = fn(V, VD, F)
    _close(jax.jit(fn)(V, VD, F), eager)
    batch = jnp.stack([VD, 1.1 * VD])
    out = jax.vmap(lambda X: fn(V, X, F))(batch)
    _close(jax.tree.map(lambda x: x[1], out), fn(V, 1.1 * VD, F))

    def energy(X):
        f = fn(V, X, F)
        return jnp.sum(f.energy) if isinstance(f, js.StrainField) else jnp.sum(f[0] ** 2 + f[1] ** 2)

    g = jax.grad(energy)(VD)
    assert np.all(np.isfinite(g)) and float(jnp.abs(g).max()) > 0
    np.testing.assert_allclose(jax.grad(energy)(V), 0.0, atol=1e-5)  # identity: minimal energy


@pytest.mark.bad_shapes
@pytest.mark.parametrize("fn", [js.mesh_strain, js.mesh_principal_strains])
def test_mesh_strain_checks_fire_when_traced(fn):
    bad = VD.at[3, 1].set(jnp.nan)
    with pytest.raises(RUNTIME_ERROR, match="V_def has NaN or inf"):
        jax.block_until_ready(jax.jit(lambda X: fn(V, X, F))(bad))
    flat = VD.at[F[0, 2]].set(VD[F[0, 0]])
    with pytest.raises(RUNTIME_ERROR, match="zero-area"):
        jax.block_until_ready(jax.jit(lambda X: fn(V, X, F))(flat))
    with pytest.raises(RUNTIME_ERROR, match="out of range"):
        jax.block_until_ready(jax.jit(lambda G: fn(V, VD, G))(F.at[0, 0].set(V.shape[0])))
    with pytest.raises(RUNTIME_ERROR, match="NaN or inf"):  # one bad frame of a batch
        jax.block_until_ready(jax.vmap(lambda X: fn(V, X, F))(jnp.stack([VD, bad])))
    with pytest.raises(ValueError, match=r"V_def must have shape"):  # shapes: at trace time
        jax.jit(lambda X: fn(V, X, F))(VD[:, :2])


def test_mesh_strain_unchecked_is_a_deprecated_alias():
    with pytest.warns(DeprecationWarning, match="mesh_strain"):
        old = js.mesh_strain_unchecked(V, VD, F)
    _close(old, js.mesh_strain(V, VD, F))


def test_face_to_vertex_jit_vmap_grad():
    vals = jnp.arange(F.shape[0], dtype=jnp.float32)
    eager = js.face_to_vertex(vals, V, F)
    _close(jax.jit(js.face_to_vertex)(vals, V, F), eager)
    _close(jax.vmap(lambda v: js.face_to_vertex(v, V, F))(jnp.stack([vals, 2 * vals]))[1], 2 * eager)
    gv = jax.grad(lambda v: jnp.sum(js.face_to_vertex(v, V, F)))(vals)
    gV = jax.grad(lambda X: jnp.sum(js.face_to_vertex(vals, X, F) ** 2))(VD)
    assert np.all(np.isfinite(gv)) and np.all(np.isfinite(gV))
    with pytest.raises(RUNTIME_ERROR, match="NaN or inf"):
        jax.block_until_ready(jax.jit(lambda X: js.face_to_vertex(vals, X, F))(V.at[0, 0].set(jnp.inf)))


# ---------------------------------------------------------------- point evaluators


@pytest.mark.parametrize("method", METHODS)
def test_strain_jit_vmap_grad(method):
    eager = js.strain(REF, DFM, ST, method)
    _close(jax.jit(lambda x: js.strain(REF, DFM, x, method))(ST), eager, 5e-5)
    _close(jax.vmap(lambda x: js.strain(REF, DFM, x, method))(ST), eager, 5e-5)
    g = jax.grad(lambda x: jnp.sum(js.strain(REF, DFM, x, method).energy))(ST)
    assert g.shape == ST.shape and np.all(np.isfinite(g))


def test_strain_checks_traced_st():
    with pytest.raises(RUNTIME_ERROR, match=r"st must be finite and lie in \[0,1\]\^2"):
        jax.block_until_ready(jax.jit(lambda x: js.strain(REF, DFM, x).E1)(ST.at[0, 0, 1].set(1.5)))
    with pytest.raises(RUNTIME_ERROR, match="degenerate"):  # a collapsed reference at t = 0
        jax.block_until_ready(jax.jit(lambda x: js.strain(shapes.sphere(), shapes.sphere(), x).E1)(
            jnp.asarray([[0.3, 0.0]])))


def test_sample_circle_and_strain_from_points_jit_vmap_grad():
    pts = js.sample_circle(REF, DFM, ST)
    _close(jax.jit(lambda x: js.sample_circle(REF, DFM, x))(ST), pts)
    _close(jax.vmap(lambda x: js.sample_circle(REF, DFM, x))(ST), pts)
    g = jax.grad(lambda x: jnp.sum(js.sample_circle(REF, DFM, x)[3]))(ST)
    assert np.all(np.isfinite(g))
    for method in ("neighbors", "paper"):
        eager = js.strain_from_points(*pts, method)
        _close(jax.jit(lambda *p, m=method: js.strain_from_points(*p, m))(*pts), eager, 5e-5)
        _close(jax.vmap(lambda *p, m=method: js.strain_from_points(*p, m))(*pts), eager, 5e-5)
        gq = jax.grad(lambda q, m=method: jnp.sum(js.strain_from_points(*pts[:3], q, *pts[4:], m).energy))(pts[3])
        assert np.all(np.isfinite(gq))


def test_strain_from_points_accepts_numpy_and_device_arrays_alike():
    pts = js.sample_circle(REF, DFM, ST)
    host = [np.asarray(x) for x in pts]
    for method in ("neighbors", "paper"):
        _close(js.strain_from_points(*host, method), js.strain_from_points(*pts, method))


# ---------------------------------------------------------------- meshes as surfaces


@pytest.fixture(scope="module")
def mesh():
    return js.MeshSurface(V, F, uv=UV, periodic_s=True)


def test_mesh_surface_methods_under_jit_vmap_grad(mesh):
    for name in ("__call__", "jacobian", "point_and_jacobian", "normal", "frame", "locate"):
        eager = getattr(mesh, name)(ST)
        _close(jax.jit(lambda m, x, n=name: getattr(m, n)(x))(mesh, ST), eager)
        _close(jax.vmap(lambda x, n=name: getattr(mesh, n)(x))(ST), eager)
    frames = jnp.stack([V, VD])
    pts = jax.vmap(lambda X: mesh.with_vertices(X)(ST))(frames)
    _close(pts[1], mesh.with_vertices(VD)(ST))
    g = jax.grad(lambda X: jnp.sum(mesh.with_vertices(X)(ST) ** 2))(VD)
    assert np.all(np.isfinite(g)) and float(jnp.abs(g).max()) > 0
    grid = mesh.to_grid_surface((8, 5))
    _close(jax.jit(lambda m: m.to_grid_surface((8, 5)).points)(mesh), grid.points)
    gg = jax.grad(lambda X: jnp.sum(mesh.with_vertices(X).to_grid_surface((8, 5)).points))(VD)
    assert np.all(np.isfinite(gg))
    with pytest.raises(ValueError, match="pass shape"):  # the default shape needs values
        jax.jit(lambda m: m.to_grid_surface().points)(mesh)


def test_transfer_correspondence_jit(mesh):
    eager = js.transfer_correspondence(mesh, mesh.with_vertices(VD))
    traced = jax.jit(lambda X: js.transfer_correspondence(mesh, mesh.with_vertices(X)).xyz)(VD)
    _close(traced, eager.xyz)
    with pytest.raises(RUNTIME_ERROR, match="phi gave NaN"):
        jax.block_until_ready(
            jax.jit(lambda a: js.transfer_correspondence(mesh, mesh, lambda st: st * a).xyz)(jnp.nan))


# ---------------------------------------------------------------- relaxation and similarity


def _grids():
    r = js.GridSurface.from_surface(REF, (12, 6))
    d = js.GridSurface.from_surface(DFM, (12, 6))
    return r, d


KW = {"grid": (8, 5), "max_iterations": 8, "throw": False}


def _close_phi(a, b, tol=1e-4):
    """Deformed parameters on the tube: s compared modulo 1 (0 and 1 - eps are one point)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    d[..., 0] = (d[..., 0] + 0.5) % 1.0 - 0.5
    np.testing.assert_allclose(d, 0.0, atol=tol)


def test_relax_jit_and_vmap():
    r, d = _grids()
    eager = js.relax(r, d, **KW)
    jitted = jax.jit(lambda p: js.relax(r, js.GridSurface(p, True), **KW))(d.points)
    _close_phi(jitted.phi, eager.phi)
    assert int(jitted.iterations[0]) == eager.iterations[0] and int(jitted.result) == eager.result
    assert bool(jitted.converged) == eager.converged and jitted.message == eager.message
    batch = jnp.stack([d.points, r.points])
    out = jax.vmap(lambda p: js.relax(r, js.GridSurface(p, True), **KW).phi)(batch)
    _close_phi(out[0], eager.phi)
    _close_phi(out[1], js.relax(r, r, **KW).phi)


def test_similarity_jit_vmap_and_grad_through_relaxed_energy():
    r, d = _grids()
    eager = js.similarity(r, d, **KW)
    _close(jax.jit(lambda p: js.similarity(r, js.GridSurface(p, True), **KW))(d.points), eager, 1e-4)
    many = jax.vmap(lambda p: js.similarity(r, js.GridSurface(p, True), **KW))(jnp.stack([d.points, r.points]))
    _close(many[0], eager, 1e-4)
    # reverse mode cannot go through the relaxation's while loop (JAX says so); gradients of
    # the relaxed energy come from relaxed_energy (implicit function theorem)
    with pytest.raises(ValueError, match="Reverse-mode differentiation"):
        jax.grad(lambda p: js.similarity(r, js.GridSurface(p, True), **KW))(d.points)
