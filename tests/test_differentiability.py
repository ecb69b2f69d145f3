"""Gradients of strain through every evaluator: finite at the identity and at isotropic strain,
equal to finite differences (float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import jaxstrain as js
from jaxstrain import shapes

METHODS = ("analytic", "neighbors", "paper")

# (radius, length, twist) of the deformed tube against cylinder(1, 2):
# identity (zero strain), uniform scale 1.3 (isotropic strain), and a general state.
STATES = {
    "identity": (1.0, 2.0, 0.0),
    "isotropic": (1.3, 2.6, 0.0),
    "general": (1.2, 1.8, 0.4),
}


def _grid():
    s, t = jnp.meshgrid(jnp.linspace(0.05, 0.95, 4), jnp.linspace(0.1, 0.9, 3), indexing="ij")
    return jnp.stack([s, t], axis=-1)


STATE_NAMES = list(STATES)


def _quantities(field, directions=True):
    """[energy, E1 + E2 + J, everything]: the first two smooth, the last touches every output
    (directions included; they are not smooth at isotropic strain, so only checked finite)."""
    out = [jnp.sum(field.energy), jnp.sum(field.E1 + field.E2 + field.J)]
    if directions:
        out.append(sum(jnp.sum(jnp.sin(leaf)) for leaf in jax.tree_util.tree_leaves(field)))
    return jnp.stack(out)


def _smooth_quantities(field):
    """[energy, E1 + E2 + J]: the smooth outputs only (cheaper to compile)."""
    return _quantities(field, directions=False)


def _field_fn(method, quantities=None):
    """Jitted quantities of `P` (rows: radius, length, twist of the deformed tube against
    cylinder(1, 2)), one block of three per state.

    The states are independent, so the gradient of one output wrt row `k` is the gradient at
    state `k`; one trace (and one reverse pass) serves every state and check.
    """
    st = _grid()
    reference = shapes.cylinder(1.0, 2.0)

    def one(p):
        deformed = shapes.twisted_cylinder(p[0], p[1], p[2])
        return (quantities or _quantities)(js.strain(reference, deformed, st, method=method))

    return jax.jit(jax.vmap(one))


def _states(dtype):
    return jnp.asarray([STATES[n] for n in STATE_NAMES], dtype=dtype)


def _grads(f, P):
    """Gradients (3 outputs, #states, 3 parameters) of the per-state outputs, from one vjp."""
    out, vjp = jax.vjp(f, P)
    rows = []
    for k in range(out.shape[1]):
        ct = jnp.zeros_like(out).at[:, k].set(1.0)
        rows.append(vjp(ct)[0])
    return jnp.stack(rows)


# The paper evaluator's reverse pass through every output: about 10 s of compile per case since
# its loops are rolled (unrolled, the first float64 case was OOM-killed at 24 GB): slow
_SLOW = pytest.mark.slow
_CASES = [
    *[pytest.param(m, p, True) for m in ("analytic", "neighbors") for p in ("float32", "float64")],
    pytest.param("paper", "float64", False, marks=_SLOW),
    pytest.param("paper", "float64", True, marks=_SLOW),
    pytest.param("paper", "float32", True, marks=_SLOW),
]


@pytest.mark.parametrize(("method", "precision", "all_outputs"), _CASES, indirect=["precision"])
def test_grad_shape_parameters(method, precision, all_outputs):
    dtype = jnp.float64 if precision == "float64" else jnp.float32
    P = _states(dtype)
    f = _field_fn(method, _quantities if all_outputs else _smooth_quantities)
    g = _grads(f, P)
    # finite everywhere, every output (directions included), identity and isotropic too
    assert np.all(np.isfinite(g)), g
    ident = STATE_NAMES.index("identity")
    iso = STATE_NAMES.index("isotropic")
    # identity: the energy is minimal (zero), so its gradient vanishes
    np.testing.assert_allclose(g[0, ident], 0.0, atol=1e-5 if dtype == jnp.float32 else 1e-9)
    # ... while the linear quantities move: circumferential E = (R^2 - 1)/2, d(E1+E2)/dR = 1
    # per point, plus dJ/dR > 0
    assert g[1, ident, 0] > 1.0
    # isotropic stretch 1.3: growing radius or length increases the energy
    assert g[0, iso, 0] > 0 and g[0, iso, 1] > 0
    if precision == "float64":
        # reverse mode against central finite differences, smooth outputs only
        check_grads(
            lambda X: f(X)[:, :2], (P,), order=1, modes=["rev"], eps=1e-5, atol=1e-6, rtol=1e-5
        )


def _tube_mesh(ns=10, nt=5, radius=1.0, length=2.0):
    s, t = np.meshgrid(np.arange(ns) / ns, np.linspace(0, 1, nt), indexing="ij")
    a = 2 * np.pi * s
    V = np.stack([radius * np.cos(a), radius * np.sin(a), length * t], -1).reshape(-1, 3)
    idx = np.arange(ns * nt).reshape(ns, nt)
    i0, i1 = idx, np.roll(idx, -1, axis=0)
    q = [i0[:, :-1], i1[:, :-1], i1[:, 1:], i0[:, 1:]]
    F = np.concatenate(
        [np.stack([q[0], q[1], q[2]], -1).reshape(-1, 3), np.stack([q[0], q[2], q[3]], -1).reshape(-1, 3)]
    )
    return V, F


@jax.jit
def _mesh_quantities(V_ref, V_def, F):
    return _quantities(js.mesh_strain(V_ref, V_def, F))


def _mesh_states(dtype):
    V, F = _tube_mesh()
    V = jnp.asarray(V, dtype)
    rng = np.random.default_rng(0)
    general = V * jnp.array([1.2, 0.9, 1.1], dtype) + 0.02 * rng.standard_normal(V.shape)
    return V, jnp.asarray(F), {"identity": V, "isotropic": 1.3 * V, "general": general.astype(dtype)}


def test_mesh_strain_grad_vertices(precision):
    """Per-face strain: gradients wrt both vertex arrays, finite, FD-exact (float64)."""
    dtype = jnp.float64 if precision == "float64" else jnp.float32
    V, F, states = _mesh_states(dtype)
    for name, Vd in states.items():
        out, vjp = jax.vjp(_mesh_quantities, V, Vd, F)
        for k in range(3):
            g_ref, g_def, _ = vjp(jnp.zeros_like(out).at[k].set(1.0))
            assert np.all(np.isfinite(g_ref)) and np.all(np.isfinite(g_def)), (name, k)
        if name == "identity":
            g_ref, g_def, _ = vjp(jnp.array([1.0, 0.0, 0.0], dtype))
            np.testing.assert_allclose(g_def, 0.0, atol=1e-10 if precision == "float64" else 1e-5)
            np.testing.assert_allclose(g_ref, 0.0, atol=1e-10 if precision == "float64" else 1e-5)
        if precision == "float64":
            check_grads(
                lambda A, B: _mesh_quantities(A, B, F)[:2],
                (V, Vd),
                order=1,
                modes=["rev"],
                eps=1e-6,
                atol=1e-6,
                rtol=1e-5,
            )
