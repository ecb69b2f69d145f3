"""`mesh_arrays`: what the evaluation programs read of a mesh, in padded lengths, so that meshes
of similar size (a sequence meshed anew at every frame) share compiled programs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain
from jaxstrain._mesh._arrays import mesh_arrays
from tests.align_cases import remesh
from tests.sphere_fixtures import ellipsoid


def _key(arrays):
    """What a compiled program is keyed by: the tree structure (statics included) and the leaves'
    shapes and types."""
    leaves, tree = jax.tree.flatten(arrays)
    return tree, [(x.shape, x.dtype) for x in leaves]


@pytest.fixture(scope="module")
def closed_pair():
    V, F = ellipsoid(3, axes=(1.0, 1.3, 1.8))
    W, G = remesh(V * 1.1, F, n_faces=len(F) - 40)  # another triangulation, a few faces fewer
    return jaxstrain.MeshSurface(V, F), jaxstrain.MeshSurface(W, G)


def test_two_meshings_of_similar_size_share_one_program_key(closed_pair):
    a, b = closed_pair
    assert a.F.shape != b.F.shape and a.V.shape != b.V.shape
    assert _key(mesh_arrays(a)) == _key(mesh_arrays(b))


def test_padded_arrays_give_the_same_points_jacobians_and_faces(closed_pair):
    from jaxstrain._mesh._surface import _evaluate

    _, b = closed_pair
    p = b.uv[::7] @ jnp.asarray([[0.8, 0.6, 0.0], [-0.6, 0.8, 0.0], [0.0, 0.0, 1.0]], b.uv.dtype)
    ours = jax.jit(lambda m, x: _evaluate(m, x, True, True))(mesh_arrays(b), p)
    plain = jax.jit(lambda m, x: _evaluate(m, x, True, True))(b, p)
    for name in ("face", "bary", "inside", "point", "jacobian"):
        np.testing.assert_array_equal(np.asarray(ours[name]), np.asarray(plain[name]), err_msg=name)
    assert int(np.max(np.asarray(ours["face"]))) < b.F.shape[0]


def test_kept_per_mesh_and_built_anew_under_a_trace(closed_pair):
    a, _ = closed_pair
    assert mesh_arrays(a) is mesh_arrays(a)
    st = a.uv[:5]
    grad = jax.grad(lambda V: jnp.sum(a.with_vertices(V)(st)))(a.V)  # traced V: padded in the program
    assert grad.shape == a.V.shape and np.isfinite(np.asarray(grad)).all()
    assert float(jnp.sum(grad)) == pytest.approx(3 * len(st), rel=1e-5)  # each point's barycentrics sum to 1
