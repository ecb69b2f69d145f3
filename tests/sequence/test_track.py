"""`jaxstrain.track` on a synthetic sequence with known strain: a sphere scaled by s(t), moved."""

import numpy as np
import pytest

import jaxstrain
from jaxstrain._sequence import _track
from jaxstrain._sequence._maps import blend_points, reparameterise, same_parameters
from jaxstrain._sequence._smooth import rms_second_difference
from tests.sphere_fixtures import icosphere

SCALES = np.array([1.0, 1.1, 1.25, 1.15, 0.95])


@pytest.fixture(scope="module")
def frames():
    V, F = icosphere(2)
    shift = np.array([0.3, -0.2, 0.1])
    return [(s * V + k * shift, F) for k, s in enumerate(SCALES)], V, F


@pytest.fixture(scope="module")
def periodic_track(frames):
    return jaxstrain.track(frames[0], times=0.1 * np.arange(len(SCALES)), periodic=True, period=0.5)


def test_uniform_scaling_gives_exact_positions_and_curves(frames, periodic_track):
    seq, V, F = frames
    tr = periodic_track
    assert tr.vertex_xyz.shape == (len(SCALES), len(V), 3)
    assert tr.strain.shape == (len(SCALES), len(F))
    assert tr.all_converged
    truth = np.stack([X for X, _ in seq])
    err = np.linalg.norm(tr.vertex_xyz - truth, axis=-1)
    assert err.max() < 2e-3 * SCALES.max()  # float32 relaxation of a uniform (fixed-point) strain
    c = tr.curves()
    np.testing.assert_allclose(np.asarray(c["E1"]), (SCALES**2 - 1) / 2, atol=2e-3)
    np.testing.assert_allclose(np.asarray(c["E2"]), (SCALES**2 - 1) / 2, atol=2e-3)
    np.testing.assert_allclose(np.asarray(c["J"]), SCALES**2, atol=4e-3)


def test_periodic_closure_is_zero_for_a_uniform_cycle(periodic_track):
    assert periodic_track.closure is not None and periodic_track.closure < 2e-3
    assert periodic_track.closure_max < 1e-2
    assert periodic_track.period == 0.5


def test_peak_and_rate_use_the_times(periodic_track):
    tr = periodic_track
    value, when = tr.peak(tr.curves()["E1"])
    assert int(np.argmax(SCALES)) == 2
    np.testing.assert_allclose(float(value), (1.25**2 - 1) / 2, atol=2e-3)
    np.testing.assert_allclose(float(when), 0.2, atol=1e-6)
    rate = np.asarray(tr.rate(tr.curves()["J"]))
    # central difference of J = s^2 over the uniform times, wrapping around the cycle
    J = SCALES**2
    expected = (np.roll(J, -1) - np.roll(J, 1)) / 0.2
    np.testing.assert_allclose(rate, expected, atol=0.05)


def test_axis_and_regions(frames, periodic_track):
    _, V, F = frames
    tr = periodic_track
    labels = (V[:, 2] > 0).astype(int)  # per vertex: two hemispheres
    c = tr.curves(axis=[0, 0, 1], labels=labels)
    iso = (SCALES**2 - 1) / 2  # isotropic: every direction strains the same
    np.testing.assert_allclose(np.asarray(c["E_ll"]), iso, atol=3e-3)
    np.testing.assert_allclose(np.asarray(c["E_cc"]), iso, atol=3e-3)
    np.testing.assert_allclose(np.asarray(c["E_lc"]), 0, atol=3e-3)
    assert c["E1_regions"].shape == (len(SCALES), 2)
    np.testing.assert_allclose(np.asarray(c["E1_regions"]), np.repeat(iso[:, None], 2, 1), atol=3e-3)
    assert set(np.unique(tr.face_labels(labels))) == {0, 1}


def test_frame_to_frame_matches_direct_on_the_uniform_cycle(frames, periodic_track):
    tr = jaxstrain.track(frames[0], periodic=True, method="frame-to-frame", drift=True)
    assert tr.method == "frame-to-frame" and tr.all_converged
    np.testing.assert_allclose(tr.vertex_xyz, periodic_track.vertex_xyz, atol=3e-3)
    assert tr.drift.shape == (len(SCALES),) and np.all(tr.drift < 3e-3)
    assert tr.closure < 3e-3


def test_blend_matches_direct_on_the_uniform_cycle(frames, periodic_track):
    seq, _, _ = frames
    tr = jaxstrain.track(seq, times=0.1 * np.arange(len(SCALES)), periodic=True, period=0.5, method="blend")
    assert tr.method == "blend" and tr.all_converged
    np.testing.assert_allclose(tr.vertex_xyz, periodic_track.vertex_xyz, atol=3e-3)
    assert tr.closure < 3e-3
    forward, backward = tr.results[2]  # the two compositions arriving at frame 2
    assert tr.iterations[2] == int(np.sum(forward.iterations)) + int(np.sum(backward.iterations))
    # the positions are exact, so the trajectories are as smooth as the true motion
    truth = np.stack([X for X, _ in seq])
    expected = np.median(rms_second_difference(truth, tr.times, True, 0.5))
    np.testing.assert_allclose(tr.smoothness, expected, rtol=1e-3)
    assert tr.second_differences().shape == (len(SCALES), len(truth[0]))


def test_direct_warm_starts_each_frame_from_its_neighbour(frames, periodic_track, monkeypatch):
    seq, _, _ = frames
    calls = []
    real = _track._warm_leg

    def spy(ref, frame, start_points, options):
        calls.append(frame)
        return real(ref, frame, start_points, options)

    monkeypatch.setattr(_track, "_warm_leg", spy)
    tr = jaxstrain.track(seq, times=0.1 * np.arange(len(SCALES)), periodic=True, period=0.5, method="direct-warm")
    assert tr.method == "direct-warm" and tr.all_converged
    np.testing.assert_allclose(tr.vertex_xyz, periodic_track.vertex_xyz, atol=3e-3)
    assert tr.closure < 3e-3
    assert len(calls) == len(SCALES) - 3  # all but the reference and its two neighbours


def test_warm_order_goes_out_from_the_reference_both_ways():
    t = np.array([0.0, 1, 2, 3, 4, 6, 7])  # frame time 5 missing, period 8
    assert _track._warm_order(7, 0, True, t, 8.0) == [(1, 0), (2, 1), (3, 2), (4, 3), (6, 0), (5, 6)]
    assert _track._warm_order(7, 2, True, t, 8.0) == [(3, 2), (4, 3), (5, 4), (1, 2), (0, 1), (6, 0)]
    assert _track._warm_order(4, 1, False, t[:4], None) == [(2, 1), (3, 2), (0, 1)]


def test_blend_points_on_the_sphere_and_around_a_tube():
    sphere = False
    a, b = np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]])
    np.testing.assert_allclose(blend_points(a, b, 0.5, sphere), [[2**-0.5, 2**-0.5, 0]])
    np.testing.assert_allclose(blend_points(a, b, 0.0, sphere), a)
    tube = True
    # s blended the short way across s = 0: 0.9 and 0.2 meet at 0.05 (not 0.55)
    np.testing.assert_allclose(blend_points([[0.9, 0.3]], [[0.2, 0.5]], 0.5, tube), [[0.05, 0.4]], atol=1e-12)
    np.testing.assert_allclose(blend_points([[0.9, 0.3]], [[0.2, 0.5]], 0.75, tube), [[0.125, 0.45]], atol=1e-12)


def test_reparameterise_moves_points_to_another_uv_of_the_same_mesh():
    V, F = icosphere(1)
    ref = jaxstrain.MeshSurface(V, F)
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    other = jaxstrain.MeshSurface(V, F, uv=np.asarray(ref.uv) @ R.T)
    assert not same_parameters(ref, other) and same_parameters(ref, ref)
    np.testing.assert_allclose(reparameterise(ref, ref, other.uv, ref.uv, False), np.asarray(other.uv), atol=1e-5)


def test_the_reference_frame_is_the_reference(frames):
    seq, V, F = frames
    tr = jaxstrain.track(seq[:3], reference=1)
    np.testing.assert_array_equal(tr.vertex_xyz[1], seq[1][0])
    assert tr.result[1] == 0 and tr.results[1] is None and tr.iterations[1] == 0
    assert tr.closure is None and tr.drift is None and tr.period is None
    np.testing.assert_allclose(np.asarray(tr.strain.E1[1]), 0, atol=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(method="blended"), "method must be one of"),
        (dict(method="blend"), "needs periodic=True"),
        (dict(reference=7), "reference must be a frame index"),
        (dict(times=[0, 1, 1]), "strictly increasing"),
        (dict(times=[0, 1]), "one entry per frame"),
        (dict(periodic=True, times=[0, 1, 2], period=1.5), "must exceed the span"),
    ],
)
def test_bad_arguments(frames, kwargs, match):
    with pytest.raises(ValueError, match=match):
        jaxstrain.track(frames[0][:3], **kwargs)


def test_a_frame_that_is_not_a_mesh_is_named(frames):
    seq = frames[0]
    with pytest.raises(ValueError, match="frame 1"):
        jaxstrain.track([seq[0], "not a mesh"])


def test_frames_that_do_not_converge_are_warned_about_by_name(frames):
    """A stall must not pass in silence: the frames whose relaxation did not converge are named
    in one warning, with what happened, and kept in `Track.converged` / `Track.result`."""
    _, V, F = frames
    bent = V * [1.6, 0.8, 1.0] + 0.3 * V[:, :1] ** 2
    with pytest.warns(UserWarning, match=r"track: 1 of 2 frames did not converge \(frame 2: .+\)") as caught:
        tr = jaxstrain.track([(V, F), (1.05 * V, F), (bent, F)], max_iterations=2)
    assert not tr.converged[2] and tr.converged[1] and int(tr.result[2]) == 1
    assert "the maximum number of iterations was reached" in str(caught[0].message)
