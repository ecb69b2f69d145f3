"""ParametricSurface: evaluation, Jacobian, frames, wrapping, input checks."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain import shapes
from jaxstrain._surfaces._surface import check_st


def test_point_jacobian_frame_of_cylinder():
    cyl = shapes.cylinder(2.0, 3.0)
    st = jnp.array([[0.25, 0.5], [0.0, 0.0]])
    p, J = cyl.point_and_jacobian(st)
    np.testing.assert_allclose(p, [[0.0, 2.0, 1.5], [2.0, 0.0, 0.0]], atol=1e-5)
    np.testing.assert_allclose(J[0], [[-4 * np.pi, 0.0], [0.0, 0.0], [0.0, 3.0]], atol=1e-4)
    np.testing.assert_allclose(cyl(st), p)
    np.testing.assert_allclose(cyl.jacobian(st), J)
    B = np.asarray(cyl.frame(st))
    n = np.asarray(cyl.normal(st))
    np.testing.assert_allclose(np.einsum("nik,nil->nkl", B, B), np.broadcast_to(np.eye(2), (2, 2, 2)), atol=1e-6)
    np.testing.assert_allclose(np.cross(B[..., 0], B[..., 1]), n, atol=1e-6)
    # e1 along df/ds; the normal of this parameterisation points outwards
    np.testing.assert_allclose(B[0, :, 0], [-1.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(n[0], [0.0, 1.0, 0.0], atol=1e-6)


def test_batch_shapes_and_wrap():
    cyl = shapes.cylinder()
    st = jnp.full((4, 5, 2), 0.3)
    assert cyl(st).shape == (4, 5, 3)
    assert cyl.jacobian(st).shape == (4, 5, 3, 2)
    assert cyl.frame(st).shape == (4, 5, 3, 2)
    np.testing.assert_allclose(cyl.wrap(jnp.array([1.25, 0.5])), [0.25, 0.5])
    np.testing.assert_allclose(cyl.wrap(jnp.array([-0.25, 0.5])), [0.75, 0.5])
    plane = shapes.plane_patch()
    np.testing.assert_allclose(plane.wrap(jnp.array([1.25, 0.5])), [1.25, 0.5])


def test_reparameterize():
    cyl = shapes.cylinder()
    rot = js.reparameterize(cyl, lambda st: jnp.stack([st[0] + 0.25, st[1]]))
    assert rot.periodic_s
    np.testing.assert_allclose(rot(jnp.array([0.0, 0.5])), cyl(jnp.array([0.25, 0.5])), atol=1e-6)


def test_non_traceable_fn_raises():
    with pytest.raises(ValueError, match="fn"):
        js.ParametricSurface(lambda st: np.array([np.sin(st[0]), 0.0, 0.0]))

    def branchy(st):
        if st[0] > 0.5:
            return jnp.stack([st[0], st[1], 0.0])
        return jnp.stack([st[1], st[0], 0.0])

    with pytest.raises(ValueError, match="fn"):
        js.ParametricSurface(branchy)


@pytest.mark.bad_shapes
def test_bad_fn_output_and_type():
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        js.ParametricSurface(lambda st: st)
    with pytest.raises(ValueError, match="callable"):
        js.ParametricSurface(3.0)


@pytest.mark.parametrize(
    "st, match",
    [
        (np.zeros((4, 3)), r"shape \(\.\.\., 2\)"),
        (np.array([[0.5, np.nan]]), "NaN"),
        (np.array([[0.5, np.inf]]), "NaN or inf"),
        (np.array([[0.5, 1.5]]), r"\[0,1\]"),
        (np.array([[-0.5, 0.5]]), r"\[0,1\]"),
        (np.array(["a", "b"]), "numeric"),
    ],
)
def test_check_st(st, match):
    with pytest.raises(ValueError, match="my_st"):
        check_st(st, "my_st")
    with pytest.raises(ValueError, match=match):
        check_st(st, "my_st")


def test_check_st_periodic_allows_s_outside():
    check_st(np.array([[1.5, 0.5], [-0.2, 0.1]]), periodic_s=True)
    with pytest.raises(ValueError, match="t out of range"):
        check_st(np.array([[0.5, 1.5]]), periodic_s=True)


def test_degenerate_points():
    from jaxstrain._surfaces._surface import degenerate_points

    e1, e2 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    J = np.stack(
        [
            np.stack([e1, e2], -1),  # regular
            np.stack([e1, 1e-3 * e2], -1),  # anisotropic but regular
            np.stack([e1, 0 * e2], -1),  # f_t = 0
            np.stack([0 * e1, e2], -1),  # f_s = 0 (a pole)
            np.stack([e1, 2 * e1], -1),  # parallel tangents
            np.stack([e1, np.array([np.nan, 0, 0])], -1),  # not finite
            np.stack([1e-8 * e1, 1e-8 * e2], -1),  # tiny scale, still regular (scale-free)
        ]
    )
    got = np.asarray(degenerate_points(jnp.asarray(J, jnp.float32)))
    np.testing.assert_array_equal(got, [False, False, True, True, True, True, False])
