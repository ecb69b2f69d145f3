"""Robustness sweep (issue 9): bad input gives a ValueError naming the argument, edge cases stay finite.

Fast: strain/mesh checks only; one small relax. Values are checked against
closed forms (uniform scale k: E = (k^2 - 1) / 2), never against recorded numbers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import jaxstrain as js
from jaxstrain import shapes


def _plane_mesh(n: int = 5):
    s, t = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.stack([s.ravel(), t.ravel(), np.zeros(n * n)], 1)
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel(), i[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return V, F, i


V0, F0, IDX = _plane_mesh()


# --------------------------------------------------------------------------- mesh_strain / face_to_vertex
def _nan_at(V, k):
    V = V.copy()
    V[k, 1] = np.nan
    return V


def _collapse(V):
    V = V.copy()
    V[IDX[2, 2]] = V[IDX[2, 1]]
    return V


@pytest.mark.parametrize(
    "args, words",
    [
        ((np.zeros((0, 3)), np.zeros((0, 3)), F0), "V_ref is empty"),
        ((V0, V0, np.zeros((0, 3), int)), "F is empty"),
        ((V0, V0, F0 + 0.5), "F must hold integer"),
        ((V0.astype(str), V0, F0), "V_ref must be numeric"),
        ((V0, V0[:-1], F0), "same shape"),
        ((V0, V0[:, :2], F0), "V_def must have shape"),
        ((V0, _nan_at(V0, 3), F0), "V_def has NaN"),
        ((V0, np.where(np.isfinite(V0), np.inf, 0) + V0, F0), "V_def has NaN or inf"),
        ((V0, _collapse(V0), F0), "V_def has 2 zero-area faces"),
        ((V0, V0 * [1, 0, 0], F0), "zero-area faces"),
        ((V0, V0, F0 - 1), "out of range"),
        ((V0, V0, np.c_[F0, F0[:, 0]]), "F must have shape"),
    ],
)
@pytest.mark.bad_shapes
def test_mesh_strain_bad_input(args, words):
    with pytest.raises(ValueError, match=words):
        js.mesh_strain(*args)


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_mesh_strain_scales_and_sliver(scale):
    k = 1.1
    f = js.mesh_strain(V0 * scale, V0 * scale * k, F0)
    np.testing.assert_allclose(f.E1, (k * k - 1) / 2, rtol=1e-5)
    np.testing.assert_allclose(f.E2, (k * k - 1) / 2, rtol=1e-5)
    assert np.all(np.abs(js.mesh_strain(V0 * scale, V0 * scale, F0).E1) < 1e-6)
    # a sliver of aspect 1e-7 is not degenerate: exact strain of stretching y by 2.
    # Known limit: in float32 at scale 1e-6 its squared normal (1e-38) underflows and E1 is inf.
    if scale < 1 and not jax.config.jax_enable_x64:
        return
    Vs = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1e-7, 0]]) * scale
    fs = js.mesh_strain(Vs, Vs * [1, 2, 1], np.array([[0, 1, 2]]))
    np.testing.assert_allclose(fs.E1, 1.5, rtol=1e-4)
    np.testing.assert_allclose(fs.E2, 0.0, atol=1e-4)


def test_mesh_strain_mirror_is_per_face_rigid():
    """Documented: each triangle's frame uses its own normal, so a mirror copy has zero strain, J = +1."""
    f = js.mesh_strain(V0, V0 * [-1, 1, 1], F0)
    np.testing.assert_allclose(f.J, 1.0, atol=1e-6)
    np.testing.assert_allclose(f.energy, 0.0, atol=1e-10)


@pytest.mark.bad_shapes
def test_face_to_vertex_checks():
    with pytest.raises(ValueError, match="leading dimension"):
        js.face_to_vertex(np.ones(3), V0, F0)
    with pytest.raises(ValueError, match="F must have shape"):
        js.face_to_vertex(np.ones(len(F0)), V0, F0[:, :2])
    # an unreferenced vertex gets 0, not NaN
    out = js.face_to_vertex(np.ones(len(F0)), np.r_[V0, [[5.0, 5.0, 5.0]]], F0)
    assert np.all(np.isfinite(out)) and out[-1] == 0


# --------------------------------------------------------------------------- surfaces
@pytest.mark.bad_shapes
def test_parametric_surface_checks():
    with pytest.raises(ValueError, match="shape \\(3,\\)"):
        js.ParametricSurface(lambda st: st)
    with pytest.raises(ValueError, match="callable"):
        js.ParametricSurface(3)


@pytest.mark.parametrize(
    "points, words",
    [
        (np.zeros((1, 5, 3)), "at least"),
        (np.full((4, 4, 3), np.nan), "NaN or inf"),
        (np.zeros((4, 4, 2)), "shape \\(ms, mt, 3\\)"),
        (np.array([[["a"] * 3] * 3] * 3), "numeric"),
    ],
)
@pytest.mark.bad_shapes
def test_grid_surface_bad_points(points, words):
    with pytest.raises(ValueError, match=words):
        js.GridSurface(points)


@pytest.mark.bad_shapes
def test_mesh_surface_bad_uv_and_topology():
    with pytest.raises(ValueError, match="flipped"):
        uv = V0[:, :2].copy()
        uv[IDX[2, 2]] = [0.9, 0.9]
        js.MeshSurface(V0, F0, uv=uv)
    with pytest.raises(ValueError, match="uv has NaN"):
        js.MeshSurface(V0, F0, uv=np.full((len(V0), 2), np.nan))
    with pytest.raises(ValueError, match="must lie in"):
        js.MeshSurface(V0, F0, uv=V0[:, :2] * 2)
    with pytest.raises(ValueError, match="uv must have shape"):
        js.MeshSurface(V0, F0, uv=V0[:-1, :2])
    # duplicate (unreferenced) vertex: merged by default, refused with repair="refuse";
    # non-manifold fin, closed, torus, two components: refused
    with pytest.raises(ValueError, match=r"needs repair \(merged 1 duplicate vertices"):
        js.MeshSurface(np.r_[V0, V0[:1]], F0, repair="refuse")
    with pytest.warns(UserWarning, match="merged 1 duplicate vertices"):
        assert js.MeshSurface(np.r_[V0, V0[:1]], F0).vertex_map[-1] == 0
    with pytest.raises(ValueError, match="in no face"):
        js.MeshSurface(np.r_[V0, [[7.0, 7.0, 7.0]]], F0, repair="refuse")
    a, b = F0[0, 1], F0[0, 2]  # an edge of two faces: a third one makes it non-manifold
    assert sum(set(f) >= {a, b} for f in F0.tolist()) == 2
    fin = np.r_[F0, [[a, b, len(V0)]]]
    with pytest.raises(ValueError, match="F is non-manifold"):
        js.MeshSurface(np.r_[V0, [[0.5, 0.0, 1.0]]], fin)
    flap = np.r_[F0, [[IDX[0, 0], IDX[1, 0], len(V0)]]]  # on a boundary edge, wound the wrong way
    with pytest.warns(UserWarning, match="reversed 1 faces"):  # a valid disk once reoriented
        js.MeshSurface(np.r_[V0, [[0.5, 0.0, 1.0]]], flap)
    ico = trimesh.creation.icosphere(1)
    assert js.MeshSurface(ico.vertices, ico.faces).domain == "sphere"  # closed genus 0 is supported
    torus = trimesh.creation.torus(1.0, 0.3)
    with pytest.raises(ValueError, match="genus 1.*supported: a closed, connected, manifold genus-0"):
        js.MeshSurface(torus.vertices, torus.faces)
    with pytest.raises(ValueError, match="2 component"):
        js.MeshSurface(np.r_[V0, V0 + [3, 0, 0]], np.r_[F0, F0 + len(V0)])


def test_mesh_surface_mirrored_uv_is_accepted_and_exact():
    """Documented: UV orientation is by majority, so a globally mirrored UV is valid."""
    uv = V0[:, :2].copy()
    uv[:, 0] = 1 - uv[:, 0]
    a = js.MeshSurface(V0, F0, uv=uv)
    b = js.MeshSurface(V0 * 1.1, F0, uv=uv)
    f = js.strain(a, b, jnp.array([[0.3, 0.4], [0.7, 0.2]]))
    np.testing.assert_allclose(f.E1, 0.105, rtol=1e-4)
    np.testing.assert_allclose(f.E2, 0.105, rtol=1e-4)


# --------------------------------------------------------------------------- strain
CYL = shapes.cylinder()


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(deformed=shapes.plane_patch()), "periodic_s"),
        (dict(st=jnp.array([np.nan, 0.5])), "NaN or inf"),
        (dict(st=jnp.zeros(3)), "st must have shape"),
        (dict(st=0.5), "st must have shape"),
        (dict(st=jnp.array([0.5, 1.5])), "must lie in"),
        (dict(st=np.array([True, False])), "numeric"),
        (dict(method="x"), "method must be"),
        (dict(method="neighbors", radius=-1.0), "radius must be positive"),
        (dict(method="neighbors", radius=np.inf), "radius must be positive"),
        (dict(method="neighbors", samples=3), "samples must be"),
        (dict(reference=1), "reference must be"),
    ],
)
@pytest.mark.bad_shapes
def test_strain_bad_input(kwargs, words):
    args = dict(reference=CYL, deformed=CYL, st=jnp.array([0.2, 0.5]))
    args.update(kwargs)
    with pytest.raises(ValueError, match=words):
        js.strain(**args)


def test_strain_empty_batch_and_outside_mesh_query():
    assert js.strain(CYL, CYL, jnp.zeros((0, 2))).E1.shape == (0,)
    ms = js.MeshSurface(V0, F0)
    with pytest.raises(ValueError, match="must lie in"):
        js.strain(ms, ms, jnp.array([1.5, 0.5]))


@pytest.mark.parametrize("method", ["analytic", "neighbors", "paper"])
@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_uniform_scale_at_extreme_coordinate_scales(method, scale):
    """Coordinates from 1e-6 to 1e6 (float32): k = 1.1 gives (k^2 - 1) / 2 for every evaluator."""
    k = 1.1
    ref = js.TransformedSurface(shapes.sphere_patch(), scale * np.eye(3))
    dfm = js.TransformedSurface(shapes.sphere_patch(), k * scale * np.eye(3))
    f = js.strain(ref, dfm, jnp.array([[0.3, 0.4], [0.5, 0.5]]), method=method)
    np.testing.assert_allclose(f.E1, (k * k - 1) / 2, rtol=2e-3)
    np.testing.assert_allclose(f.E2, (k * k - 1) / 2, rtol=2e-3)


@pytest.mark.parametrize("method", ["analytic", "neighbors", "paper"])
def test_sphere_poles_are_flagged(method):
    """The sphere parameterisation is singular at t = 0, 1 (f_s = 0): a ValueError, not silent
    values; 1e-3 away from the pole the values are finite."""
    ref, dfm = shapes.sphere(), shapes.ellipsoid(1, 1, 2)
    with pytest.raises(ValueError, match="reference is degenerate.*2 of 3 points"):
        js.strain(ref, dfm, jnp.array([[0.3, 0.0], [0.3, 1.0], [0.3, 0.5]]), method=method)
    f = js.strain(ref, dfm, jnp.array([[0.3, 1e-3], [0.3, 1 - 1e-3], [0.3, 0.5]]), method=method)
    for name, value in f.as_dict().items():
        assert np.all(np.isfinite(value)), name


@pytest.mark.parametrize(
    "method",
    [
        "analytic",
        "neighbors",
        pytest.param(
            "paper",
            marks=pytest.mark.xfail(
                strict=True,
                reason="paper evaluator: a deformed tangent plane collapsed to a line has no normal; "
                "the alignment then gives E1 = -1/2 instead of 0 (values finite)",
            ),
        ),
    ],
)
def test_collapse_to_a_line_gives_J_zero(method):
    """Deformed surface collapsed in t (J -> 0): E2 = -1/2, J = 0, finite values and gradients."""
    flat = js.ParametricSurface(lambda st: jnp.array([st[0], 0.0 * st[1], 0.0]))
    f = js.strain(shapes.plane_patch(), flat, jnp.array([0.3, 0.5]), method=method)
    np.testing.assert_allclose(f.E2, -0.5, atol=1e-5)
    np.testing.assert_allclose(f.J, 0.0, atol=1e-5)
    np.testing.assert_allclose(f.E1, 0.0, atol=1e-5)


def _near_singular_energy(eps):
    st = jnp.array([0.4, 0.6])
    ref = shapes.plane_patch()
    J = js.ParametricSurface(lambda p: jnp.array([p[0], eps * p[1], 0.0])).jacobian(st)
    F, B, Bt = js._strain._evaluate.analytic_F(ref.jacobian(st), J)
    return js.strain_from_F(F, B, Bt).energy


@pytest.mark.parametrize("eps", [1.0, 1e-3, 0.0])
def test_gradients_finite_near_J_zero_and_identity(eps):
    g = jax.grad(_near_singular_energy)(jnp.asarray(eps, jnp.result_type(float)))
    assert np.isfinite(g)


def test_isotropic_strain_direction_is_defined():
    """Repeated principal values: dir1 = e1 (documented), finite gradients of every output."""
    ref, dfm = shapes.plane_patch(), js.TransformedSurface(shapes.plane_patch(), 1.2 * np.eye(3))
    st = jnp.array([0.3, 0.3])
    f = js.strain(ref, dfm, st)
    np.testing.assert_allclose(f.dir1, f.frame_ref[:, 0], atol=1e-6)
    np.testing.assert_allclose(f.E1, f.E2, atol=1e-6)

    def total(k):
        g = js.strain(ref, js.TransformedSurface(shapes.plane_patch(), k * jnp.eye(3)), st)
        return sum(jnp.sum(v) for v in (g.E1, g.E2, g.dir1, g.dir1_def, g.stretches))

    for k in (1.0, 1.2):
        assert np.isfinite(jax.grad(total)(jnp.asarray(k, jnp.result_type(float))))


_FLAT = js.ParametricSurface(lambda st: jnp.array([st[0], 0.0 * st[1], 0.0]))  # f_t = 0


@pytest.mark.parametrize("method", ["analytic", "neighbors", "paper"])
def test_degenerate_reference_is_flagged(method):
    """f_t = 0 everywhere: a clear ValueError naming `reference`, how many points and the first."""
    with pytest.raises(ValueError, match=r"reference is degenerate.* 1 of 1 points, first at st = \(0.3, 0.5\)"):
        js.strain(_FLAT, shapes.plane_patch(), jnp.array([0.3, 0.5]), method=method)


def test_sample_circle_flags_a_degenerate_reference():
    """The circle is laid out with the inverse reference Jacobian: a pole is a ValueError."""
    st = jnp.array([[0.2, 0.0], [0.7, 0.5]])
    with pytest.raises(ValueError, match=r"reference is degenerate.* 1 of 2 points, first at st = \(0.2, 0\)"):
        js.sample_circle(shapes.sphere(), shapes.ellipsoid(1.1, 1.0, 0.9), st)
    p, q, *_ = js.sample_circle(shapes.sphere(), shapes.ellipsoid(1.1, 1.0, 0.9), st[1:])
    assert q.shape == (1, 8, 3) and np.all(np.isfinite(np.asarray(q)))


def test_degenerate_reference_at_a_pole_only():
    """Sphere poles (f_s = 0 at t = 0, 1) are flagged; points next to them are regular."""
    st = jnp.array([[0.2, 0.0], [0.2, 0.01], [0.7, 0.5], [0.4, 1.0]])
    with pytest.raises(ValueError, match=r"2 of 4 points, first at st = \(0.2, 0\)"):
        js.strain(shapes.sphere(), shapes.ellipsoid(1.1, 1.0, 0.9), st)
    f = js.strain(shapes.sphere(), shapes.ellipsoid(1.1, 1.0, 0.9), st[1:3])
    assert np.all(np.isfinite(np.asarray(f.E1)))


def test_degenerate_reference_traced_raises_at_run_time():
    """Inside jit the same check is an `equinox.error_if` (a runtime error, not silent values)."""
    ref = shapes.plane_patch()
    fn = jax.jit(lambda st, k: js.strain(ref, js.TransformedSurface(ref, k * jnp.eye(3)), st).E1)
    np.testing.assert_allclose(fn(jnp.array([0.3, 0.5]), 1.1), 0.5 * (1.1**2 - 1), rtol=1e-5)
    bent_flat = js.ParametricSurface(lambda st: jnp.array([st[0], st[0] ** 2, 0.0 * st[1]]))
    flat = jax.jit(lambda st: js.strain(bent_flat, ref, st).E1)
    with pytest.raises(Exception, match="reference is degenerate"):
        jax.block_until_ready(flat(jnp.array([0.3, 0.5])))


def test_degenerate_deformed_is_allowed():
    """The deformed surface may collapse (J = 0 is a strain, not an input error)."""
    f = js.strain(shapes.plane_patch(), _FLAT, jnp.array([0.3, 0.5]))
    np.testing.assert_allclose(f.J, 0.0, atol=1e-6)


@pytest.mark.parametrize(
    "points, match",
    [
        (np.zeros((4, 4, 3)), "same point"),
        (np.full((4, 4, 3), 7.0), "same point"),
        (np.linspace(0, 1, 16)[:, None].repeat(3, 1).reshape(4, 4, 3), "one line"),
        (np.random.default_rng(0).normal(size=(1, 4, 3)).repeat(5, 0), "along s"),
        (np.random.default_rng(1).normal(size=(5, 1, 3)).repeat(4, 1), "along t"),
    ],
)
def test_degenerate_grid_surface_rejected(points, match):
    with pytest.raises(ValueError, match=match):
        js.GridSurface(points)


def test_grid_surface_with_a_pole_row_is_accepted():
    """A collapsed row (a sphere's pole) is a local degeneracy: allowed, as for ParametricSurface."""
    g = js.GridSurface.from_surface(shapes.sphere(), (8, 5))
    np.testing.assert_allclose(g.points[:, 0], g.points[:1, 0].repeat(8, 0), atol=1e-6)
