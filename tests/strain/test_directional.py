"""Directional strain of a `StrainField`: `normal_strain` and `axis_components` against analytic
stretches of cylinders, invariances, NaN where the surface is normal to the axis, jit/vmap."""

import hypothesis.strategies as hst
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

import jaxstrain as js
from jaxstrain import shapes
from tests.conftest import tol

Z = np.array([0.0, 0.0, 1.0])


def _green(stretch):
    return (stretch * stretch - 1) / 2


def cylinder_mesh(ns=24, nt=5, radius=1.0, length=2.0, cap=False):
    """A triangulated open cylinder about z (outward normals), optionally with a flat top cap."""
    theta = 2 * np.pi * np.arange(ns) / ns
    z = length * np.linspace(0, 1, nt)
    V = np.stack([np.repeat(radius * np.cos(theta), nt), np.repeat(radius * np.sin(theta), nt), np.tile(z, ns)], 1)
    idx = lambda i, j: (i % ns) * nt + j  # noqa: E731
    F = []
    for i in range(ns):
        for j in range(nt - 1):
            F += [[idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], [idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]]
    if cap:
        V = np.vstack([V, [0.0, 0.0, length]])
        F += [[len(V) - 1, idx(i, nt - 1), idx(i + 1, nt - 1)] for i in range(ns)]
    return V, np.array(F)


def random_rotation(rng):
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def random_field(seed, n=6):
    """Random orientation-preserving F in random right-handed frames; also the normals."""
    rng = np.random.default_rng(seed)
    F = np.eye(2) + rng.uniform(-0.4, 0.4, (n, 2, 2))
    Qr = np.stack([random_rotation(rng) for _ in range(n)])
    Qd = np.stack([random_rotation(rng) for _ in range(n)])
    field = js.strain_from_F(jnp.asarray(F), jnp.asarray(Qr[:, :, :2]), jnp.asarray(Qd[:, :, :2]))
    return field, Qr[:, :, 2], F, rng


# ---------------------------------------------------------------- analytic references


@settings(max_examples=10, deadline=None)
@given(a=hst.floats(0.7, 1.5), b=hst.floats(0.7, 1.5))
def test_cylinder_mesh_stretched_axially_and_radially(a, b):
    V, F = cylinder_mesh()
    field = js.mesh_strain(V, V * np.array([a, a, b]), F)
    comp = field.axis_components(Z)
    np.testing.assert_allclose(comp.E_ll, _green(b), atol=2e-6)
    np.testing.assert_allclose(comp.E_cc, _green(a), atol=2e-6)
    np.testing.assert_allclose(comp.E_lc, 0.0, atol=2e-6)
    np.testing.assert_allclose(comp.engineering_ll, b - 1, atol=2e-6)
    np.testing.assert_allclose(comp.engineering_cc, a - 1, atol=2e-6)
    np.testing.assert_allclose(field.normal_strain(Z, "stretch"), b, atol=2e-6)
    np.testing.assert_allclose(field.normal_strain(comp.c, "engineering"), a - 1, atol=2e-6)
    np.testing.assert_allclose(np.abs(np.asarray(comp.l) @ Z), 1.0, atol=1e-6)


def test_parametric_cylinder_stretched(precision):
    st = jnp.asarray(np.random.default_rng(1).uniform(0.1, 0.9, (5, 2)))
    f = js.strain(shapes.cylinder(1.0, 2.0), shapes.cylinder(1.2, 2.0 * 1.1), st, "analytic")
    comp = f.axis_components(jnp.asarray(-2.0 * Z))  # length and sign of the axis do not matter
    t = tol(precision, 2e-6, 1e-12)
    np.testing.assert_allclose(comp.E_ll, _green(1.1), atol=t)
    np.testing.assert_allclose(comp.E_cc, _green(1.2), atol=t)
    np.testing.assert_allclose(comp.E_lc, 0.0, atol=t)
    # c = n x l with n the outward normal (e1 x e2) of the cylinder
    p = np.asarray(shapes.cylinder(1.0, 2.0)(st))
    outward = p * np.array([1, 1, 0])
    np.testing.assert_allclose(np.asarray(comp.c), np.cross(outward, -Z), atol=t)
    np.testing.assert_allclose(f.normal_strain(jnp.asarray(Z), "engineering"), 0.1, atol=t)


def test_twisted_cylinder_shear_has_the_sign_of_the_twist(precision):
    R, L, twist = 1.0, 2.0, 0.6
    gamma = R * twist / L  # along the axis, a segment tilts by gamma towards e1 = -c
    st = jnp.asarray(np.random.default_rng(2).uniform(0.1, 0.9, (5, 2)))
    f = js.strain(shapes.cylinder(R, L), shapes.twisted_cylinder(R, L, twist), st, "analytic")
    comp = f.axis_components(jnp.asarray(Z))
    t = tol(precision, 2e-6, 1e-12)
    np.testing.assert_allclose(comp.E_ll, gamma**2 / 2, atol=t)
    np.testing.assert_allclose(comp.E_cc, 0.0, atol=t)
    np.testing.assert_allclose(comp.E_lc, -gamma / 2, atol=t)


# ---------------------------------------------------------------- invariances and identities


@settings(max_examples=20, deadline=None)
@given(seed=hst.integers(0, 2**31 - 1))
def test_normal_strain_identities(seed):
    field, n, F, rng = random_field(seed)
    t = 2e-5
    np.testing.assert_allclose(field.normal_strain(field.dir1), field.E1, atol=t)
    np.testing.assert_allclose(field.normal_strain(field.dir2), field.E2, atol=t)
    a = rng.normal(size=(6, 3))
    E = np.asarray(field.normal_strain(jnp.asarray(a)))
    # sign, length and a normal component of the direction do not matter
    moved = -3.0 * a + rng.normal(size=(6, 1)) * n
    np.testing.assert_allclose(field.normal_strain(jnp.asarray(moved)), E, atol=t)
    # the stretch is |F x| for x the unit tangent in frame coordinates (independent of green)
    x = np.einsum("nij,ni->nj", np.asarray(field.frame_ref), a)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    stretch = np.linalg.norm(np.einsum("nij,nj->ni", F, x), axis=1)
    np.testing.assert_allclose(field.normal_strain(jnp.asarray(a), "stretch"), stretch, atol=t)
    np.testing.assert_allclose(field.normal_strain(jnp.asarray(a), "engineering"), stretch - 1, atol=t)
    np.testing.assert_allclose(E, (stretch**2 - 1) / 2, atol=t)


@settings(max_examples=20, deadline=None)
@given(seed=hst.integers(0, 2**31 - 1))
def test_axis_components_invariants_flip_and_quarter_turn(seed):
    field, n, _, rng = random_field(seed)
    u = rng.normal(size=3)
    comp = field.axis_components(jnp.asarray(u))
    t = 2e-5
    np.testing.assert_allclose(comp.E_ll + comp.E_cc, field.E1 + field.E2, atol=t)
    np.testing.assert_allclose(comp.E_ll * comp.E_cc - comp.E_lc**2, field.E1 * field.E2, atol=t)
    np.testing.assert_allclose(field.normal_strain(comp.l), comp.E_ll, atol=t)
    np.testing.assert_allclose(np.cross(n, np.asarray(comp.l)), comp.c, atol=t)
    flipped = field.axis_components(jnp.asarray(-u))
    for name in ("E_ll", "E_cc", "E_lc"):
        np.testing.assert_allclose(getattr(flipped, name), getattr(comp, name), atol=t)
    np.testing.assert_allclose(flipped.l, -np.asarray(comp.l), atol=t)
    # the axis turned by 90 degrees in the tangent plane (per point): l -> c, c -> -l
    turned = field.axis_components(comp.c)
    np.testing.assert_allclose(turned.E_ll, comp.E_cc, atol=t)
    np.testing.assert_allclose(turned.E_cc, comp.E_ll, atol=t)
    np.testing.assert_allclose(turned.E_lc, -np.asarray(comp.E_lc), atol=t)


@pytest.mark.parametrize("both", [False, True])
def test_rigid_motion(both):
    """A rigid motion of the deformed mesh changes nothing; of both (and the axis), nothing either."""
    rng = np.random.default_rng(3)
    V, F = cylinder_mesh(ns=12, nt=4)
    V_def = V * np.array([1.1, 0.9, 1.2]) + 0.05 * rng.normal(size=V.shape)
    u = np.array([0.2, -0.1, 1.0])
    base = js.mesh_strain(V, V_def, F).axis_components(u)
    Q, shift = random_rotation(rng), rng.normal(size=3)
    V_ref = V @ Q.T + shift if both else V
    moved = js.mesh_strain(V_ref, V_def @ Q.T - shift, F).axis_components(Q @ u if both else u)
    for name in ("E_ll", "E_cc", "E_lc"):
        np.testing.assert_allclose(getattr(moved, name), getattr(base, name), atol=2e-5)


# ---------------------------------------------------------------- undefined directions


def test_nan_where_the_surface_is_normal_to_the_axis():
    V, F = cylinder_mesh(cap=True)
    field = js.mesh_strain(V, V * np.array([1.2, 1.2, 1.1]), F)
    comp = field.axis_components(Z)
    cap = np.arange(len(F)) >= len(F) - 24
    for name in ("E_ll", "E_cc", "E_lc"):
        v = np.asarray(getattr(comp, name))
        assert np.all(np.isnan(v[cap])) and np.all(np.isfinite(v[~cap])), name
    assert np.all(np.isnan(np.asarray(comp.l)[cap])) and np.all(np.isnan(np.asarray(comp.c)[cap]))
    assert np.all(np.isnan(np.asarray(field.normal_strain(Z))[cap]))
    np.testing.assert_allclose(js.area_mean(comp.E_ll, np.ones(len(F))), _green(1.1), atol=2e-6)


def test_min_sine_is_the_threshold():
    field, n, _, _ = random_field(4, n=1)
    tangent = np.asarray(field.frame_ref)[0, :, 0]
    for sine, defined in ((0.0, False), (1e-4, False), (1e-2, True)):
        u = np.sqrt(1 - sine**2) * n[0] + sine * tangent
        assert np.isfinite(float(field.axis_components(jnp.asarray(u)).E_ll[0])) == defined, sine
    u = 1e-2 * n[0] + np.sqrt(1 - 1e-4) * tangent
    assert np.isnan(float(field.normal_strain(jnp.asarray(n[0] + 1e-4 * tangent), min_sine=1e-2)[0]))
    assert np.isfinite(float(field.normal_strain(jnp.asarray(u), min_sine=1e-2)[0]))
    assert np.isnan(float(field.normal_strain(jnp.zeros(3))[0]))


@pytest.mark.bad_shapes
def test_bad_arguments():
    field, *_ = random_field(5)
    with pytest.raises(ValueError, match="kind"):
        field.normal_strain(jnp.asarray(Z), "log")
    with pytest.raises(ValueError, match="3D"):
        field.axis_components(jnp.ones(2))


# ---------------------------------------------------------------- transformations


def test_batched_fields_jit_vmap_and_grad_agree_with_eager():
    V, F = cylinder_mesh(ns=12, nt=4, cap=True)
    frames = np.stack([V * np.array([s, s, 2 - s]) for s in (1.0, 1.05, 1.1)])
    field = jax.vmap(js.mesh_strain, in_axes=(None, 0, None))(V, jnp.asarray(frames), F)  # (3, #F)
    assert field.shape == (3, len(F))
    u = jnp.asarray([0.1, 0.0, 1.0])
    eager = field.axis_components(u)
    assert eager.shape == field.shape and eager.l.shape == (3, len(F), 3)
    mapped = jax.vmap(lambda f: f.axis_components(u))(field)
    jitted = jax.jit(lambda f, u: f.axis_components(u))(field, u)
    per_point = jnp.broadcast_to(u, (3, len(F), 3))
    for name in ("E_ll", "E_cc", "E_lc", "l", "c"):
        for other in (mapped, jitted, field.axis_components(per_point)):
            np.testing.assert_allclose(getattr(other, name), getattr(eager, name), atol=1e-6)
    directions = jnp.asarray(np.random.default_rng(6).normal(size=(3, len(F), 3)))
    E = field.normal_strain(directions, "engineering")
    np.testing.assert_allclose(jax.jit(lambda f, a: f.normal_strain(a, "engineering"))(field, directions), E, atol=1e-6)
    np.testing.assert_allclose(jax.vmap(lambda f, a: f.normal_strain(a, "engineering"))(field, directions), E, atol=1e-6)

    def mean_ll(V_def):  # the cap's NaN faces do not poison the gradient
        comp = js.mesh_strain(V, V_def, F).axis_components(u)
        return js.area_mean(comp.E_ll, jnp.ones(len(F)))

    grad = jax.grad(mean_ll)(jnp.asarray(frames[1]))
    assert np.all(np.isfinite(grad)) and np.any(grad != 0)
