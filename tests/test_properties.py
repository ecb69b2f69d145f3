"""Property-based invariants (issue 9, hypothesis): rigid motions, frames, scale, symmetry, ordering, agreement, no folds.

Every varying number enters fixed jitted functions as an array (no recompiling
per example); `max_examples` is modest so the file stays fast.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxstrain as js
from jaxstrain import shapes

SETTINGS = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
floats = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(floats, floats, floats)
params = st.tuples(st.floats(0.05, 0.95), st.floats(0.05, 0.95))

BASE = shapes.sphere_patch()  # curved, non-periodic, smooth
TARGET = shapes.ellipsoid_patch(1.3, 0.8, 1.1)
ST = jnp.asarray(np.random.default_rng(0).uniform(0.1, 0.9, (16, 2)), jnp.float32)


def _rotation(axis_angle) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(3.0 * np.asarray(axis_angle, float)).as_matrix()


@eqx.filter_jit
def _moved_strain(matrix_ref, offset_ref, matrix_def, offset_def, st_):
    ref = js.TransformedSurface(BASE, matrix_ref, offset_ref)
    dfm = js.TransformedSurface(TARGET, matrix_def, offset_def)
    out = {
        m: js._strain._evaluate._strain(ref, dfm, st_, m, None, 8) for m in ("analytic", "neighbors", "paper")
    }
    return {m: (f.E1, f.E2, f.green, f.J) for m, f in out.items()}


def _eye():
    return jnp.eye(3), jnp.zeros(3)


@SETTINGS
@given(vec3, vec3)
def test_rigid_motion_of_the_deformed_surface_changes_nothing(rotvec, shift):
    """Moving the deformed surface rigidly leaves E1, E2, J unchanged (all evaluators)."""
    R = jnp.asarray(_rotation(rotvec), jnp.float32)
    base = _moved_strain(*_eye(), *_eye(), ST)
    moved = _moved_strain(*_eye(), R, 10.0 * jnp.asarray(shift, jnp.float32), ST)
    for m in base:
        for a, b in zip(base[m][:2] + base[m][3:], moved[m][:2] + moved[m][3:], strict=True):
            np.testing.assert_allclose(a, b, atol=2e-4, err_msg=m)


@SETTINGS
@given(vec3, vec3, vec3)
def test_frame_indifference_both_surfaces_moved(rotvec_a, rotvec_b, shift):
    """Independent rigid motions of reference and deformed: principal values unchanged."""
    Ra = jnp.asarray(_rotation(rotvec_a), jnp.float32)
    Rb = jnp.asarray(_rotation(rotvec_b), jnp.float32)
    t = jnp.asarray(shift, jnp.float32)
    base = _moved_strain(*_eye(), *_eye(), ST)
    moved = _moved_strain(Ra, t, Rb, -t, ST)
    for m in base:
        np.testing.assert_allclose(base[m][0], moved[m][0], atol=2e-4, err_msg=m)
        np.testing.assert_allclose(base[m][1], moved[m][1], atol=2e-4, err_msg=m)


@pytest.mark.slow  # 70 s: recompiles per example; test_strain covers uniform scale by default
@SETTINGS
@given(st.floats(0.3, 3.0), vec3)
def test_uniform_scale_values(k, rotvec):
    """A rotated copy scaled by k: E1 = E2 = (k^2 - 1)/2, J = k^2 (all evaluators)."""
    R = jnp.asarray(k * _rotation(rotvec), jnp.float32)

    @eqx.filter_jit
    def run(matrix):
        dfm = js.TransformedSurface(BASE, matrix)
        return {
            m: js._strain._evaluate._strain(BASE, dfm, ST, m, None, 8)
            for m in ("analytic", "neighbors", "paper")
        }

    e = (k * k - 1) / 2
    for m, f in run(R).items():
        np.testing.assert_allclose(f.E1, e, rtol=1e-3, atol=1e-4, err_msg=m)
        np.testing.assert_allclose(f.E2, e, rtol=1e-3, atol=1e-4, err_msg=m)
        np.testing.assert_allclose(f.J, k * k, rtol=1e-3, err_msg=m)


@eqx.filter_jit
def _field_from_F(F):
    B = jnp.broadcast_to(jnp.eye(3)[:, :2], F.shape[:-2] + (3, 2))
    return js.strain_from_F(F, B, B)


@SETTINGS
@given(st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=4, max_size=4))
def test_green_symmetric_ordered_and_consistent(entries):
    """Any 2x2 F: green symmetric, E1 >= E2, energy = E1^2 + E2^2, stretches^2 = 1 + 2E, |dir1| = 1."""
    F = jnp.asarray(np.reshape(entries, (1, 2, 2)), jnp.float32)
    f = _field_from_F(F)
    g = np.asarray(f.green)
    np.testing.assert_array_equal(g[..., 0, 1], g[..., 1, 0])
    assert np.all(np.asarray(f.E1) >= np.asarray(f.E2))
    scale = 1 + float(np.abs(np.asarray(F)).max()) ** 4
    np.testing.assert_allclose(f.energy, f.E1**2 + f.E2**2, atol=1e-5 * scale)
    np.testing.assert_allclose(
        np.asarray(f.stretches) ** 2, 1 + 2 * np.stack([f.E1, f.E2], -1), atol=1e-4 * scale
    )
    np.testing.assert_allclose(np.linalg.norm(f.dir1, axis=-1), 1.0, atol=1e-5)
    # the closed-form values equal NumPy's singular values
    sv = np.linalg.svd(np.asarray(F, float), compute_uv=False)
    np.testing.assert_allclose(np.asarray(f.stretches), sv, atol=2e-3 * (1 + sv.max()))


@SETTINGS
@given(params)
def test_evaluators_agree_on_a_smooth_map(p):
    """On a smooth map the neighbour and paper evaluators agree with the analytic one (radius 1%)."""
    st_ = jnp.asarray([p], jnp.float32)
    res = _moved_strain(*_eye(), *_eye(), st_)
    for m in ("neighbors", "paper"):
        np.testing.assert_allclose(res[m][0], res["analytic"][0], atol=2e-3, err_msg=m)
        np.testing.assert_allclose(res[m][1], res["analytic"][1], atol=2e-3, err_msg=m)


# --------------------------------------------------------------------------- relaxation never folds
AMP = jnp.zeros(2)


def _wavy(amp):
    """A plane patch reparameterised by a bump of amplitude amp (kept invertible)."""

    def fn(p):
        b = jnp.sin(jnp.pi * p[0]) * jnp.sin(jnp.pi * p[1])
        q = p + amp * b * jnp.array([1.0, -1.0])
        return jnp.array([q[0], 1.2 * q[1], 0.0])

    return fn


class Wavy(js.AbstractSurface):
    amp: jax.Array
    periodic_s: bool = eqx.field(static=True)

    def __init__(self, amp):
        self.amp = amp
        self.periodic_s = False

    def _point(self, st_):
        return _wavy(self.amp[0])(st_)

    def _jacobian(self, st_):
        return jax.jacfwd(_wavy(self.amp[0]))(st_)


@pytest.mark.slow
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(-0.12, 0.12))
def test_relax_never_folds(amp):
    """Small grid, few iterations: every cell of the refined map keeps positive orientation; phi stays in D."""
    r = js.relax(
        shapes.plane_patch(),
        Wavy(jnp.asarray([amp, 0.0], jnp.float32)),
        grid=(7, 6),
        max_iterations=15,
        throw=False,
    )
    phi = np.asarray(r.phi)
    assert np.all(np.isfinite(phi)) and phi.min() >= -1e-6 and phi.max() <= 1 + 1e-6
    d_s, d_t = phi[1:, :-1] - phi[:-1, :-1], phi[:-1, 1:] - phi[:-1, :-1]
    assert np.all(d_s[..., 0] * d_t[..., 1] - d_s[..., 1] * d_t[..., 0] > 0)
    assert np.all(np.asarray(r.strain_after.J) > 0)
