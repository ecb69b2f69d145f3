"""Parameterisation: disk -> unit square, annulus/tube -> periodic strip; unsupported topologies."""

import numpy as np
import pytest
import trimesh

from jaxstrain import MeshSurface
from jaxstrain._mesh._checks import signed_areas
from jaxstrain._mesh._param import mesh_topology, parameterize
from jaxstrain._mesh._surface import unwrap_triangles
from tests.mesh_fixtures import heart, jittered_cylinder, regular_cylinder


def plane_grid(n=9, jitter=0.0, seed=0):
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.stack([u.ravel(), v.ravel(), np.zeros(n * n)], 1)
    inner = (V[:, :2] > 0).all(1) & (V[:, :2] < 1).all(1)
    V[inner, :2] += np.random.default_rng(seed).uniform(-jitter, jitter, (inner.sum(), 2)) / (n - 1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    F = np.concatenate([np.stack([a, a + n, a + n + 1], 1), np.stack([a, a + n + 1, a + 1], 1)])
    return V, F


def _no_flips(uv, F, periodic):
    tri, _ = unwrap_triangles(uv, F, periodic)
    return np.all(signed_areas(tri) > 0)


def test_flat_square_maps_to_itself():
    """A harmonic map reproduces linear functions: a planar unit-square mesh gets uv = (x, y)."""
    V, F = plane_grid(9, jitter=0.3)
    n = 9
    corners = [0, (n - 1) * n, n * n - 1, n - 1]  # (0,0), (1,0), (1,1), (0,1)
    uv, periodic = parameterize(V, F, corners=corners)
    assert not periodic
    np.testing.assert_allclose(uv, V[:, :2], atol=1e-9)
    # corners listed the other way round: the orientation-preserving map is kept
    uv2, _ = parameterize(V, F, corners=[0, n - 1, n * n - 1, (n - 1) * n])
    np.testing.assert_allclose(uv2, V[:, :2], atol=1e-9)


def sphere_cap(n_rings=6, n_pts=24, height=0.6):
    """Polar-grid cap of the unit sphere above z = 1 - height (no boundary ears)."""
    phi = np.arccos(1 - height) * np.arange(1, n_rings + 1) / n_rings
    a = 2 * np.pi * np.arange(n_pts) / n_pts
    ring = np.stack(
        [
            np.sin(phi)[:, None] * np.cos(a),
            np.sin(phi)[:, None] * np.sin(a),
            np.cos(phi)[:, None] + 0 * a,
        ],
        -1,
    )
    V = np.concatenate([[[0.0, 0.0, 1.0]], ring.reshape(-1, 3)])
    k = np.arange(n_pts)
    F = [np.stack([np.zeros(n_pts, int), 1 + k, 1 + (k + 1) % n_pts], 1)]
    for r in range(n_rings - 1):
        i0, i1 = 1 + r * n_pts, 1 + (r + 1) * n_pts
        F.append(np.stack([i0 + k, i1 + k, i1 + (k + 1) % n_pts], 1))
        F.append(np.stack([i0 + k, i1 + (k + 1) % n_pts, i0 + (k + 1) % n_pts], 1))
    return V, np.concatenate(F)


def test_sphere_cap_default_corners():
    V, F = sphere_cap()
    mesh = MeshSurface(V, F)
    uv = np.asarray(mesh.uv, dtype=float)
    assert not mesh.periodic_s and _no_flips(uv, F, False)
    loop = mesh_topology(V, F).loops[0]
    on_edge = np.min(np.stack([uv[loop], 1 - uv[loop]], 0), axis=(0, 2))
    np.testing.assert_allclose(on_edge, 0.0, atol=1e-6)  # boundary on the square's sides
    for c in ([0, 0], [1, 0], [1, 1], [0, 1]):
        assert np.min(np.linalg.norm(uv[loop] - c, axis=1)) < 1e-6
    inner = np.setdiff1d(np.arange(len(V)), loop)
    assert uv[inner].min() > 0 and uv[inner].max() < 1


@pytest.mark.parametrize("weights", ["cotan", "uniform"])
def test_cylinder_strip_matches_height_and_angle(weights):
    V, F, _ = regular_cylinder(32, 9)
    uv, periodic = parameterize(V, F, weights=weights)
    assert periodic and _no_flips(uv, F, True)
    t = V[:, 2] / 2.0
    t = t if np.allclose(uv[:, 1], t, atol=1e-6) else 1 - t
    np.testing.assert_allclose(uv[:, 1], t, atol=1e-6)
    theta = np.arctan2(V[:, 1], V[:, 0]) / (2 * np.pi)
    rings = np.round(V[:, 2] * 4).astype(int)  # 9 rings at z = 0, 0.25, ..., 2
    spread = {}
    for sign in (1, -1):
        d = uv[:, 0] - sign * theta
        d = np.mod(d - d[0] + 0.5, 1.0) - 0.5  # circular difference to vertex 0
        spread[sign] = max(np.ptp(d[rings == r]) for r in np.unique(rings)), np.ptp(d)
    within, overall = min(spread.values())
    assert within < 1e-6  # s = +-angle / 2 pi + c(t) on every ring
    if weights == "cotan":
        assert overall < 1e-6  # no twist: cotangent weights are rotation invariant here
    # uniform weights see the quads' diagonals: a small twist c(t) is allowed


def test_jittered_cylinder_strip_close_to_cylindrical():
    V, F, _ = jittered_cylinder(30, 11, seed=4)
    uv, periodic = parameterize(V, F)
    assert periodic and _no_flips(uv, F, True)
    t = V[:, 2] / 2.0
    err_t = min(np.abs(uv[:, 1] - t).max(), np.abs(uv[:, 1] - 1 + t).max())
    assert err_t < 0.02  # discrete harmonic != z/L exactly on an irregular mesh
    assert np.ptp(uv[:, 0]) > 0.95


def test_t0_vertex_picks_the_loop():
    V, F, _ = regular_cylinder(16, 5)
    bottom = int(np.argmin(V[:, 2]))
    top = int(np.argmax(V[:, 2]))
    uv, _ = parameterize(V, F, t0_vertex=bottom)
    assert uv[bottom, 1] == 0 and uv[top, 1] == 1
    uv, _ = parameterize(V, F, t0_vertex=top)
    assert uv[top, 1] == 0 and uv[bottom, 1] == 1
    with pytest.raises(ValueError, match="neither boundary loop"):
        parameterize(V, F, t0_vertex=int(np.argmin(np.abs(V[:, 2] - 1.0))))


def test_heart_endocardium_periodic_strip():
    V, F = heart(0)
    topo = mesh_topology(V, F)
    assert topo.kind == "annulus" and sorted(len(lp) for lp in topo.loops) == [24, 48]
    mesh = MeshSurface(V, F, holes="keep")  # raises on flips
    uv = np.asarray(mesh.uv, dtype=float)
    assert mesh.periodic_s and _no_flips(uv, F, True)
    mitral = max(topo.loops, key=len)  # longer loop -> t = 0
    aortic = min(topo.loops, key=len)
    np.testing.assert_allclose(uv[mitral, 1], 0.0)
    np.testing.assert_allclose(uv[aortic, 1], 1.0)
    assert 0 <= uv[:, 0].min() and uv[:, 0].max() < 1 and np.ptp(uv[:, 0]) > 0.9


# -- unsupported and broken meshes ------------------------------------------------------
def test_boundary_ears_explained():
    m = trimesh.creation.icosphere(subdivisions=3)
    keep = np.asarray(m.vertices)[m.faces].mean(1)[:, 2] > 0.2  # ragged cut: ears
    cap = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
    cap.remove_unreferenced_vertices()
    with pytest.raises(ValueError, match="all three vertices on the boundary"):
        parameterize(cap.vertices, cap.faces)  # parameterize does not repair
    with pytest.raises(ValueError, match=r"the mesh needs repair \(split 16 .* boundary ears"):
        MeshSurface(cap.vertices, cap.faces, repair="refuse")
    with pytest.warns(UserWarning, match="split 16 interior edges of 16 boundary ears"):
        mesh = MeshSurface(cap.vertices, cap.faces)  # repaired by default
    assert mesh.V.shape[0] == len(cap.vertices) + 16


def test_closed_and_genus():
    m = trimesh.creation.icosphere(subdivisions=1)
    assert MeshSurface(m.vertices, m.faces).domain == "sphere"  # closed genus 0: the sphere
    with pytest.raises(ValueError, match="closed surface.*0 boundary loop.*supported: a disk"):
        parameterize(m.vertices, m.faces)  # the square and the strip only
    t = trimesh.creation.torus(
        major_radius=2.0, minor_radius=0.5, major_sections=16, minor_sections=8
    )
    with pytest.raises(ValueError, match="genus 1.*supported"):
        MeshSurface(t.vertices, t.faces)


def test_three_loops_and_two_components():
    V, F = plane_grid(11)
    cen = V[F].mean(1)[:, :2]
    holes = (np.linalg.norm(cen - [0.3, 0.5], axis=1) < 0.12) | (
        np.linalg.norm(cen - [0.7, 0.5], axis=1) < 0.12
    )
    m = trimesh.Trimesh(V, F[~holes], process=False)
    m.remove_unreferenced_vertices()
    with pytest.raises(ValueError, match="3 boundary loop"):
        MeshSurface(m.vertices, m.faces)
    V2 = np.concatenate([V, V + [2.0, 0, 0]])
    F2 = np.concatenate([F, F + len(V)])
    with pytest.raises(ValueError, match="2 component"):
        MeshSurface(V2, F2)


def test_non_manifold_and_orientation():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])  # edge 0-1 in three faces
    with pytest.raises(ValueError, match="non-manifold.*more than two faces"):
        MeshSurface(V, F)
    bow = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    with pytest.raises(ValueError, match="non-manifold at 1 vertices"):
        MeshSurface(bow, np.array([[0, 1, 2], [0, 3, 4]]))
    Vp, Fp = plane_grid(5)
    Fp = Fp.copy()
    Fp[3] = Fp[3, ::-1]
    with pytest.raises(ValueError, match="not consistently oriented"):
        parameterize(Vp, Fp)
    with pytest.raises(ValueError, match=r"needs repair \(reversed 1 faces .*first \[3\]"):
        MeshSurface(Vp, Fp, repair="refuse")
    with pytest.warns(UserWarning, match="reversed 1 faces to a consistent orientation"):
        assert MeshSurface(Vp, Fp).repair.reversed_faces.tolist() == [3]
    stray = np.concatenate([Vp, [[5.0, 5, 5]]])
    with pytest.raises(ValueError, match="in no face"):
        parameterize(stray, plane_grid(5)[1])
    with pytest.raises(ValueError, match="dropped 1 vertices in no face"):
        MeshSurface(stray, plane_grid(5)[1], repair="refuse")


def test_argument_errors():
    V, F, _ = regular_cylinder(12, 4)
    with pytest.raises(ValueError, match="periodic_s=False does not fit.*annulus"):
        MeshSurface(V, F, periodic_s=False)
    Vp, Fp = plane_grid(5)
    with pytest.raises(ValueError, match="periodic_s=True does not fit.*disk"):
        MeshSurface(Vp, Fp, periodic_s=True)
    with pytest.raises(ValueError, match="corners must be 4 boundary vertex"):
        parameterize(Vp, Fp, corners=[0, 4, 12])
    with pytest.raises(ValueError, match="corners must be 4 boundary vertex"):
        parameterize(Vp, Fp, corners=[0, 4, 24, 12])  # 12 is interior
    with pytest.raises(ValueError, match="weights must be"):
        parameterize(Vp, Fp, weights="mean-value")
    bad = Vp.copy()
    bad[7] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        MeshSurface(bad, Fp)
    Fd = Fp.copy()
    Fd[0] = [0, 0, 1]
    with pytest.raises(ValueError, match="zero-area"):
        MeshSurface(Vp, Fd)
