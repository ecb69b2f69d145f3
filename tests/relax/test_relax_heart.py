"""Relaxation on the real heart frames (`jaxstrain/data/heart-bivme`, LV endocardium).

Why the example's construction diverges and what converges (notes: heart-diagnosis.md): the LV
endocardium is an annulus whose two loops are the mitral and the aortic valve rings, side by side
at the base. Its harmonic strip parameterisation squeezes the whole apical pouch into ~0.2% of
the parameter domain (3 of 160 cells of a 16x10 grid hold half the area), so the relaxation grid
does not resolve the surface and even the exact self-map diverges. Made into a tube along the long
axis (aortic loop capped, a small apical cap cut out) the same frames parameterise evenly and relax.

These tests document the *harmonic* strip map (`MeshSurface(..., balance=False)`); the numbers they
cite were measured on it. `MeshSurface` balances its uv by default (tests/mesh/test_balance.py).
"""

from __future__ import annotations

import functools
from importlib.resources import files

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.sparse import csgraph

import jaxstrain
from jaxstrain import GridSurface, MeshSurface, ParametricSurface, parameter_grid, shapes
from jaxstrain._mesh._param import _boundary_ears, mesh_topology
from jaxstrain._mesh._ventricle import _compact, _edge_graph
from jaxstrain._relax._core import DIVERGED, STALLED, geometry, local_step
from jaxstrain._relax._grid import SquareGrid, cell_areas, wrap_delta
from jaxstrain._relax._results import ACCEPTED

GRID = (16, 11)
SAMPLES = (48, 25)
APEX_RADIUS = 10.0  # mm, geodesic radius of the apical cap cut out


@functools.cache
def _frames(names=("000", "004")):
    folder = files("jaxstrain") / "data" / "heart-bivme"
    return [
        tuple(np.asarray(a) for a in jaxstrain.read_mesh(folder / f"patient1_LV_ENDOCARDIAL_{n}.obj"))
        for n in names
    ]


def long_axis_tube(V0, F):
    """Frame 000's mesh as a tube along the LV long axis: the aortic (shorter) loop capped by a
    fan to its centroid, the faces within `APEX_RADIUS` (geodesic) of the vertex farthest from
    the mitral ring removed (and any boundary ears after that).

    **Returns:** `(prepare, F_tube)`: `prepare(V)` maps any frame's vertices (same connectivity)
    to the tube's vertices.
    """
    V0 = np.asarray(V0, float)
    loops = mesh_topology(V0, F).loops
    length = [np.linalg.norm(np.roll(V0[lp], -1, 0) - V0[lp], axis=1).sum() for lp in loops]
    aortic, mitral = loops[int(np.argmin(length))], loops[int(np.argmax(length))]
    nv = len(V0)
    fan = np.stack([aortic[::-1], np.roll(aortic[::-1], -1), np.full(len(aortic), nv)], 1)
    Fc = np.vstack([F, fan])

    def capped(V):
        V = np.asarray(V, float)
        return np.vstack([V, V[aortic].mean(0)])

    Vc = capped(V0)
    G = _edge_graph(Vc, Fc)
    apex = int(np.argmax(csgraph.dijkstra(G, indices=mitral, min_only=True)))
    near = csgraph.dijkstra(G, indices=[apex], min_only=True) < APEX_RADIUS
    Fk = Fc[near[Fc].sum(1) < 2]
    for _ in range(10):
        used, Fl = _compact(Fk, nv + 1)
        ears = _boundary_ears(Fk, [used[lp] for lp in mesh_topology(Vc[used], Fl).loops])
        if not ears.size:
            break
        Fk = np.delete(Fk, ears, axis=0)
    used, Fl = _compact(Fk, nv + 1)
    return (lambda V: capped(V)[used]), Fl


def merged_base_tube(V0, F, bridge=3.0, apex_radius=15.0):
    """`jaxstrain.ventricle_tube` as `(prepare, F_tube)` like `long_axis_tube`."""
    keep, Ft = jaxstrain.ventricle_tube(V0, F, bridge=bridge, apex_radius=apex_radius)
    return (lambda V: np.asarray(V, float)[keep]), Ft


@functools.cache
def heart_surfaces(kind: str):
    """GridSurfaces (SAMPLES) of frames 000 and 004 sharing frame 000's strip uv: `"two-valve"`
    (the example's construction) or `"long-axis"` (`long_axis_tube`)."""
    (V0, F), (V4, _) = _frames()
    if kind == "two-valve":
        prepare, Ft = (lambda V: np.asarray(V, float)), F
    else:
        prepare, Ft = long_axis_tube(V0, F)
    uv = np.asarray(MeshSurface(prepare(V0), Ft, balance=False).uv)  # the harmonic map, on purpose
    return tuple(
        GridSurface.from_surface(MeshSurface(prepare(V), Ft, uv=uv, periodic_s=True), SAMPLES) for V in (V0, V4)
    ), (prepare(V0), Ft, uv)


def _area_shares(V, F, uv, ns=16, nt=10):
    """Share of the 3D surface area in each cell of an ns x nt partition of the strip (by face centroid)."""
    a = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    tri = uv[F].copy()
    tri[:, 1:, 0] = tri[:, :1, 0] + (tri[:, 1:, 0] - tri[:, :1, 0] + 0.5) % 1.0 - 0.5
    c = tri.mean(1)
    c[:, 0] %= 1.0
    H, _, _ = np.histogram2d(c[:, 0], c[:, 1], bins=[ns, nt], range=[[0, 1], [0, 1]], weights=a)
    return H / a.sum()


def _self_skewed(ref):
    skew = shapes.skew(0.03, 0.02, True)
    return ParametricSurface(lambda st: ref(ref.wrap(skew(st))), periodic_s=True)


def _variation(ref, dfm, phi):
    return float(local_step(geometry(ref, SquareGrid(*GRID, True)), dfm, phi).variation)


def test_two_valve_strip_crowds_the_apex_into_a_few_cells():
    _, two = heart_surfaces("two-valve")
    _, tube = heart_surfaces("long-axis")
    H2, Ht = _area_shares(*two), _area_shares(*tube)
    assert H2.max() > 0.25  # measured 30.5% of the surface in one of 160 cells
    assert np.searchsorted(np.cumsum(np.sort(H2.ravel())[::-1]), 0.5) + 1 <= 5  # measured 3 cells
    assert Ht.max() < 0.05  # measured 2.4%
    assert np.searchsorted(np.cumsum(np.sort(Ht.ravel())[::-1]), 0.5) + 1 >= 30  # measured 47


def test_heart_self_map_recovered_on_long_axis_tube():
    """frame 000 against itself through a skew that is the identity on both rings: the exact
    answer has zero strain (measured: result 0 in 43 iterations, energy 6.8e-3 -> 1e-11)."""
    (ref, _), _ = heart_surfaces("long-axis")
    r = jaxstrain.relax(ref, _self_skewed(ref), grid=GRID)
    assert r.result == 0
    assert float(jnp.mean(r.strain_before.energy)) > 1e-3
    assert float(jnp.max(r.strain_after.energy)) < 1e-6


def test_heart_000_to_004_converges_on_long_axis_tube():
    """The real pair (measured: accepted, variation 1.35e-3 -> 6.4e-4); on the two-valve strip the
    same pair only rose (1.06e-3 -> 7e-3 and a fold)."""
    (ref, dfm), _ = heart_surfaces("long-axis")
    r = jaxstrain.relax(ref, dfm, grid=GRID, throw=False)
    assert r.result in ACCEPTED, r.message
    v = np.asarray(r.history.variation)
    returned = _variation(ref, dfm, r.st + wrap_delta(r.phi - r.st, True))
    assert returned < 0.6 * v[0]
    assert float(jnp.min(cell_areas(r.st + wrap_delta(r.phi - r.st, True), True))) > 0


def test_two_valve_strip_self_map_stops_with_the_least_variation_map():
    """Where the grid does not resolve the surface the iteration is not a descent: it stops
    (diverged or a fold) and returns the map with the least variation, not the blown-up one."""
    (ref, _), _ = heart_surfaces("two-valve")
    dfm = _self_skewed(ref)
    with pytest.warns(UserWarning, match="very uneven"):  # the warning that predicts this
        r = jaxstrain.relax(ref, dfm, grid=GRID, throw=False)
    assert r.result in (DIVERGED, STALLED) and not r.converged
    v = np.asarray(r.history.variation)
    assert v.max() > 2 * v[0]  # it did rise
    returned = _variation(ref, dfm, r.st + wrap_delta(r.phi - r.st, True))
    assert returned <= v.min() * (1 + 1e-3)


def test_heart_distance_matrix_all_accepted_on_merged_base_tube():
    """Frames 000, 004, 008 (end-diastole to end-systole) as merged-base tubes, 24x16: every
    relaxation is accepted (measured on all 6 frames: 18 converged, 12 stagnated of 30; on the
    two-valve strip at 16x11: 22 stalled, 8 stagnated at the start map)."""
    meshes = _frames(("000", "004", "008"))
    prepare, Ft = merged_base_tube(*meshes[0])
    assert len(mesh_topology(prepare(meshes[0][0]), Ft).loops) == 2
    uv = np.asarray(MeshSurface(prepare(meshes[0][0]), Ft, balance=False).uv)  # harmonic, as measured
    assert _area_shares(prepare(meshes[0][0]), Ft, uv).max() < 0.05  # measured 1.7%
    grids = [GridSurface.from_surface(MeshSurface(prepare(V), Ft, uv=uv, periodic_s=True), SAMPLES) for V, _ in meshes]
    D, info = jaxstrain.similarity_matrix(grids, grid=(24, 16), symmetric=True, throw=False, return_info=True)
    R = np.asarray(info["result"])
    off = ~np.eye(3, dtype=bool)
    assert np.isin(R[off], ACCEPTED).all(), R
    D = np.asarray(D)
    # end-diastole (000) is farther from end-systole (008) than from 004
    assert D[0, 2] > 2 * D[0, 1]


def test_ventricle_tube_keeps_the_frames_in_correspondence_and_rejects_bad_input():
    (V0, F), (V4, _) = _frames()
    keep, Ft = jaxstrain.ventricle_tube(V0, F)
    assert len(mesh_topology(V0[keep], Ft).loops) == 2
    assert Ft.max() == len(keep) - 1 and len(Ft) < len(F)
    # the same vertices of another frame: per-face strain of the tube is the original's on kept faces
    E1_tube, _ = jaxstrain.mesh_principal_strains(V0[keep], V4[keep], Ft)
    E1_full, _ = jaxstrain.mesh_principal_strains(V0, V4, F)
    key = {tuple(sorted(f)): i for i, f in enumerate(F.tolist())}
    idx = [key[tuple(sorted(keep[f]))] for f in Ft.tolist()]
    np.testing.assert_allclose(E1_tube, np.asarray(E1_full)[idx], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="two boundary loops"):
        jaxstrain.ventricle_tube(*shapes_mesh_disc())
    with pytest.raises(ValueError, match="apex_radius must be a positive"):
        jaxstrain.ventricle_tube(V0, F, apex_radius=-1.0)
    with pytest.raises(ValueError, match="did not leave a tube"):
        jaxstrain.ventricle_tube(V0, F, apex_radius=1e4)


def shapes_mesh_disc():
    """A triangulated square (one boundary loop)."""
    n = 5
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], -1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    F = np.concatenate([np.stack([a, a + n, a + n + 1], -1), np.stack([a, a + n + 1, a + 1], -1)])
    return V, F


def test_relax_warns_when_a_few_cells_hold_most_of_the_area():
    """The two-valve strip (one 16x11 cell holds ~30% of the LV) warns; the long-axis tube and a
    cylinder do not."""
    import warnings

    from jaxstrain._pairing._uneven import UNEVEN_CELL_FACTOR, surface_area_shares

    ref, _ = heart_surfaces("two-valve")[0]
    with pytest.warns(UserWarning, match="very uneven"):
        r = jaxstrain.relax(ref, ref, grid=GRID, max_iterations=3, throw=False)
    shares = surface_area_shares(r.ref_points, True)
    assert shares.shape == (16, 10) and abs(shares.sum() - 1) < 1e-6
    assert shares.max() > 0.15  # measured 0.19 (chords between grid points; 0.3 of the mesh)
    cyl = shapes.cylinder(1.0, 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = jaxstrain.relax(cyl, shapes.skewed(cyl, 0.05, 0.03), grid=GRID, throw=False)
    shares = surface_area_shares(r.ref_points, True)
    np.testing.assert_allclose(shares, 1 / 160, rtol=1e-4)  # an even grid
    assert UNEVEN_CELL_FACTOR / shares.size > 0.1  # the threshold sits far above an even share


def test_uneven_warning_measures_a_mesh_reference_exactly():
    """With a MeshSurface reference the warning uses the exact cell shares (uv triangles clipped
    to the cells; measured on the harmonic two-valve strip at 24x20: 99x, where the chords of the
    grid points say 43x); the balanced default map (1.2x) does not warn."""
    import warnings

    from jaxstrain._pairing._uneven import warn_if_uneven

    (V0, F), _ = _frames()
    harmonic = MeshSurface(V0, F, balance=False, holes="keep")  # the strip
    P = np.asarray(harmonic(parameter_grid(24, 20, True)))
    with pytest.warns(UserWarning, match=r"very uneven: .*\((99|100)x its even share\)"):
        warn_if_uneven(P, True, harmonic)
    with pytest.warns(UserWarning, match=r"very uneven: .*\(4[0-9]x its even share\)"):
        warn_if_uneven(P, True)  # chords
    balanced = MeshSurface(V0, F, holes="keep")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_if_uneven(np.asarray(balanced(parameter_grid(24, 20, True))), True, balanced)


@pytest.mark.slow
def test_relax_passes_the_mesh_reference_to_the_warning():
    (V0, F), _ = _frames()
    harmonic = MeshSurface(V0, F, balance=False, holes="keep")  # the strip
    with pytest.warns(UserWarning, match=r"very uneven: .*\((99|100)x its even share\)"):
        jaxstrain.relax(harmonic, harmonic, grid=(24, 20), max_iterations=1, throw=False)


def test_rounding_noise_of_a_uniform_strain_is_not_divergence():
    """A uniformly stretched mesh tube starts at variation ~1e-9 (float64) and reads ~1e-8 one
    iteration later: that is rounding noise, not divergence (DIVERGENCE_FLOOR); it converges."""
    import jax

    from tests.mesh_fixtures import regular_cylinder, stretch

    with jax.enable_x64(True):
        V, F, uv = regular_cylinder(16, 7)
        mesh = MeshSurface(stretch(V, 1.2, 0.9), F, uv=uv, periodic_s=True)
        r = jaxstrain.relax(shapes.cylinder(1.0, 2.0), mesh.to_grid_surface((16, 7)), grid=(10, 7),
                            tol=(1e-7, 1e-12), throw=False)
        assert float(r.history.variation[0]) < 1e-8
        assert r.result == 0, r.message
