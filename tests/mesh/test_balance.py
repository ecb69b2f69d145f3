"""The even parameterisation (`balance_uv`, the default of `MeshSurface`/`parameterize`), the exact
grid-cell shares and the distortion report."""

from __future__ import annotations

import numpy as np
import pytest

import jaxstrain
from jaxstrain import MeshSurface, parameter_grid
from jaxstrain._mesh._balance import balance_uv
from jaxstrain._mesh._checks import check_uv_triangles, unwrap_triangles
from jaxstrain._mesh._distortion import cell_area_shares, uv_distortion
from jaxstrain._mesh._param import parameterize
from jaxstrain._pairing._uneven import reference_area_shares, surface_area_shares
from tests.mesh_fixtures import heart


def grid_mesh(ns, nt, periodic):
    """Triangulated (s, t) grid: `ns` x `nt` vertices, s periodic (no seam copy) or not."""
    cs = ns if periodic else ns - 1
    i, j = np.meshgrid(np.arange(cs), np.arange(nt - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()

    def v(a, b):
        return (a % ns) * nt + b

    a, b, c, d = v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)
    flip = (i + j) % 2 == 1  # alternate the diagonal: no preferred direction
    F1 = np.where(flip[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    F2 = np.where(flip[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
    s = np.repeat(np.arange(ns) / (ns if periodic else ns - 1), nt)
    t = np.tile(np.linspace(0.0, 1.0, nt), ns)
    return np.stack([s, t], 1), np.concatenate([F1, F2])


def cylinder(ns=48, nt=17, radius=1.0, height=2.0):
    st, F = grid_mesh(ns, nt, True)
    a = 2 * np.pi * st[:, 0]
    return np.stack([radius * np.cos(a), radius * np.sin(a), height * st[:, 1]], 1), F, st


def frustum(ns=48, nt=25, r0=0.2, r1=2.0, height=1.0):
    """Open cone frustum from radius r0 (z=0) to r1 (z=height), rings evenly spaced in z."""
    st, F = grid_mesh(ns, nt, True)
    a = 2 * np.pi * st[:, 0]
    r = r0 + (r1 - r0) * st[:, 1]
    return np.stack([r * np.cos(a), r * np.sin(a), height * st[:, 1]], 1), F, r


def assert_bijective(uv, F, periodic, name="uv"):
    tri, face = unwrap_triangles(uv, F, periodic)
    check_uv_triangles(tri, face, name)


def assert_boundary_kept(uv0, uv1, periodic):
    for c in [1] if periodic else [0, 1]:
        for val in (0.0, 1.0):
            on = uv0[:, c] == val
            assert np.all(uv1[on, c] == val), f"boundary {'st'[c]} = {val} moved"
    if not periodic:
        corners = np.all((uv0 == 0) | (uv0 == 1), axis=1)
        np.testing.assert_array_equal(uv1[corners], uv0[corners])


def max_share(V, F, uv, periodic, grid=(24, 20)):
    sh = cell_area_shares(V, F, uv, periodic, grid)
    return sh.max() * sh.size


def s_dist(a, b):
    return np.abs(np.mod(a - b + 0.5, 1.0) - 0.5)


@pytest.fixture(scope="module")
def lv():
    """The raw shipped LV endocardium (two valve loops), frames 000 and 008: harmonic and
    balanced uv."""
    out = {}
    for frame in (0, 8):
        V, F = heart(frame)
        uv, periodic = parameterize(V, F, balance=False)
        assert periodic
        ub, info = balance_uv(V, F, uv, True, grid=(24, 20), return_info=True)
        out[frame] = (V, F, uv, ub, info)
    return out


# -- cell shares ------------------------------------------------------------------------------
def test_cell_shares_exact_on_an_even_cylinder():
    V, F, st = cylinder()
    sh = cell_area_shares(V, F, st, True, grid=(24, 17))
    assert sh.shape == (24, 16)
    np.testing.assert_allclose(sh.sum(), 1.0)
    assert sh.max() * sh.size < 1.02 and sh.min() * sh.size > 0.98


def test_cell_shares_of_a_flat_square_are_the_cell_areas():
    st, F = grid_mesh(9, 9, False)
    V = np.c_[st, np.zeros(len(st))]
    sh = cell_area_shares(V, F, st, False, grid=(5, 5))  # 4 x 4 cells, each 1/16 of the area
    np.testing.assert_allclose(sh, 1 / 16, rtol=1e-12)


# -- analytic cases -----------------------------------------------------------------------------
def test_even_cylinder_stays_nearly_unchanged():
    V, F, _ = cylinder()
    uv, periodic = parameterize(V, F, balance=False)
    out, info = balance_uv(V, F, uv, True, return_info=True)
    assert np.max(s_dist(out[:, 0], uv[:, 0])) < 1e-3
    assert np.max(np.abs(out[:, 1] - uv[:, 1])) < 1e-3
    assert info["max_share"][1] < 1.05


def test_warped_cylinder_returns_to_the_even_map():
    """On a cylinder the affine map is the global minimiser (equal-area and least MIPS)."""
    V, F, st = cylinder()
    warped = st.copy()
    warped[:, 1] = st[:, 1] ** 2  # crowds the top
    warped[:, 0] = np.mod(st[:, 0] + 0.04 * np.sin(np.pi * st[:, 1]), 1.0)  # shear, s=0 kept at t=0
    assert max_share(V, F, warped, True) > 1.8
    out = balance_uv(V, F, warped, True)
    assert_bijective(out, F, True)
    assert_boundary_kept(warped, out, True)
    assert max_share(V, F, out, True) < 1.1
    assert np.max(np.abs(out[:, 1] - st[:, 1])) < 0.01
    assert np.max(s_dist(out[:, 0], st[:, 0])) < 0.01


def test_funnel_crowded_at_the_wide_end_becomes_even():
    V, F, r = frustum()
    uv, _ = parameterize(V, F, balance=False)
    assert max_share(V, F, uv, True) > 2.0  # the harmonic map of a funnel: t ~ log(r)
    out = balance_uv(V, F, uv, True)
    assert_bijective(out, F, True)
    assert_boundary_kept(uv, out, True)
    assert max_share(V, F, out, True) < 1.25
    # equal-area t of a cone: the share of the lateral area below radius r
    t_eq = (r**2 - r.min() ** 2) / (r.max() ** 2 - r.min() ** 2)
    if np.corrcoef(uv[:, 1], t_eq)[0, 1] < 0:  # loop 0 is the wide loop
        t_eq = 1.0 - t_eq
    assert np.max(np.abs(out[:, 1] - t_eq)) < 0.03
    # the default of parameterize is this map
    np.testing.assert_allclose(parameterize(V, F)[0], out, atol=1e-12)


def test_flat_square_returns_to_the_identity():
    """The identity of a flat unit square is equal-area and conformal: the global minimum."""
    st, F = grid_mesh(25, 25, False)
    V = np.c_[st, np.zeros(len(st))]
    warped = st.copy()
    warped[:, 0] = st[:, 0] ** 1.8
    warped[:, 1] = st[:, 1] + 0.15 * np.sin(np.pi * st[:, 1]) * np.sin(np.pi * st[:, 0])
    assert_bijective(warped, F, False)
    out = balance_uv(V, F, warped, False, grid=(16, 16), max_share=1.0, max_iterations=100)
    assert_bijective(out, F, False)
    assert_boundary_kept(warped, out, False)
    assert np.max(np.abs(out - st)) < 0.01


def test_mirrored_uv_keeps_its_orientation():
    st, F = grid_mesh(17, 17, False)
    V = np.c_[st, 0.3 * np.sin(3 * st[:, 0])]
    uv = st[:, ::-1].copy()  # clockwise: every triangle negative
    out = balance_uv(V, F, uv, False, grid=(8, 8))
    tri, _ = unwrap_triangles(out, F, False)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    assert np.all(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0)


# -- the shipped LV -------------------------------------------------------------------------------
@pytest.mark.parametrize("frame", [0, 8])
def test_raw_lv_strip_becomes_even(lv, frame):
    V, F, uv, out, info = lv[frame]
    assert max_share(V, F, uv, True) > 40  # the harmonic strip crowds the apex (measured 99x)
    assert_bijective(out, F, True, "balanced uv")
    assert_boundary_kept(uv, out, True)
    assert max_share(V, F, out, True) <= 4.0  # the target
    assert max_share(V, F, out, True) <= 1.5  # what the method reaches (measured 1.17-1.2)
    assert info["max_share"][0] > 40 and info["max_share"][1] <= 1.5
    zero = np.flatnonzero((uv[:, 0] == 0) & (uv[:, 1] == 0))
    assert np.all(out[zero, 0] == 0.0)
    d = uv_distortion(V, F, out, True)
    assert d["flipped"] == 0 and d["area_p99"] < 1.5


def test_raw_lv_mesh_surface_is_balanced_by_default(lv):
    """`MeshSurface(V, F)` balances, `balance=False` keeps the harmonic map; `distortion()`
    reports both, and relax's uneven-grid measure (chords of the grid points, or exact for a
    MeshSurface) is even too."""
    V, F, uv, out, _ = lv[0]
    mesh = MeshSurface(V, F, holes="keep")  # the strip (holes='auto' caps the raw LV)
    np.testing.assert_allclose(np.asarray(mesh.uv), out, atol=1e-6)
    harmonic = MeshSurface(V, F, balance=False, holes="keep")
    np.testing.assert_allclose(np.asarray(harmonic.uv), uv, atol=1e-6)
    d, h = mesh.distortion(), harmonic.distortion()
    keys = {"area_max", "area_min", "area_p01", "area_p99", "area_log_rms", "angle_max"}
    keys |= {"angle_p99", "angle_median", "angle_mean", "cell_share_max", "flipped"}
    assert set(d) == keys and all(isinstance(v, (int, float)) for v in d.values())
    assert d["cell_share_max"] <= 4.0 and h["cell_share_max"] > 40
    assert d["area_log_rms"] < 0.3 < 2.0 < h["area_log_rms"]  # measured 0.14 and 3.5
    assert d["flipped"] == h["flipped"] == 0
    assert d["angle_median"] < 4.0  # the balanced map stays near-conformal almost everywhere
    chords = surface_area_shares(np.asarray(mesh(parameter_grid(24, 20, True))), True)
    assert chords.max() * chords.size <= 4.0
    exact = reference_area_shares(np.zeros((24, 20, 3)), True, harmonic)
    np.testing.assert_allclose(exact.max() * exact.size, h["cell_share_max"])
    # frames of one connectivity share the reference's uv
    other = mesh.with_vertices(lv[8][0])
    np.testing.assert_array_equal(np.asarray(other.uv), np.asarray(mesh.uv))


def test_lv_apical_cup_disk():
    import trimesh

    V, F = heart(0)
    z = V[:, 2]
    keep = (z[F] < z.min() + 0.3 * np.ptp(z)).all(1)
    m = trimesh.Trimesh(V, F[keep], process=False)
    m.remove_unreferenced_vertices()
    Vd, Fd = np.asarray(m.vertices), np.asarray(m.faces)
    uv, periodic = parameterize(Vd, Fd, balance=False)
    assert not periodic
    before = max_share(Vd, Fd, uv, False, (16, 16))
    out = balance_uv(Vd, Fd, uv, False, grid=(16, 16))
    assert_bijective(out, Fd, False)
    assert_boundary_kept(uv, out, False)
    assert max_share(Vd, Fd, out, False, (16, 16)) < min(before, 1.5)


# -- distortion ---------------------------------------------------------------------------------
def test_distortion_of_an_affine_map():
    st, F = grid_mesh(9, 9, False)
    V = np.c_[2.0 * st[:, 0], st[:, 1], np.zeros(len(st))]  # uv -> 3D stretches s by 2
    d = uv_distortion(V, F, st, False, grid=(5, 5))
    np.testing.assert_allclose(d["angle_median"], 2.0, rtol=1e-9)
    np.testing.assert_allclose(d["angle_max"], 2.0, rtol=1e-9)
    np.testing.assert_allclose([d["area_max"], d["area_min"]], 1.0, rtol=1e-9)
    assert d["flipped"] == 0 and abs(d["cell_share_max"] - 1.0) < 1e-6
    # the same through a MeshSurface with that uv
    d2 = MeshSurface(V, F, uv=st).distortion(grid=(5, 5))
    np.testing.assert_allclose(d2["angle_median"], 2.0, rtol=1e-6)


def test_distortion_counts_flips():
    st, F = grid_mesh(5, 5, False)
    V = np.c_[st, np.zeros(len(st))]
    uv = st.copy()
    uv[12] = [0.9, 0.9]  # centre vertex pulled across its neighbours
    assert uv_distortion(V, F, uv, False, grid=(3, 3))["flipped"] > 0


def test_parameterize_public_balance_flag():
    V, F, _ = frustum(24, 9)
    ub, _ = jaxstrain.parameterize(V, F)
    uh, _ = jaxstrain.parameterize(V, F, balance=False)
    assert max_share(V, F, ub, True) < max_share(V, F, uh, True)


# -- errors -------------------------------------------------------------------------------------
@pytest.mark.bad_shapes
def test_errors():
    st, F = grid_mesh(5, 5, False)
    V = np.c_[st, np.zeros(len(st))]
    bad = st.copy()
    bad[12] = [0.9, 0.9]
    with pytest.raises(ValueError, match="flipped or degenerate"):
        balance_uv(V, F, bad, False)
    with pytest.raises(ValueError, match="shape"):
        balance_uv(V, F, st[:-1], False)
    off = st.copy()
    off[1] = [0.05, 0.25]
    with pytest.raises(ValueError, match="boundary vertices off"):
        balance_uv(V, F, off, False)
    with pytest.raises(ValueError, match="periodic_s"):
        balance_uv(V, F, st, None)
    with pytest.raises(ValueError, match="grid"):
        balance_uv(V, F, st, False, grid=(2, 5))
