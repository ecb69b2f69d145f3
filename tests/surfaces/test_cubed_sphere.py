"""The equiangular cubed-sphere grid (`_surfaces._cubed_sphere`)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxstrain._surfaces._cubed_sphere import OFFSETS, cube_cell_of, cube_face_coords, cubed_sphere


def _solid_angle(a, b, c):
    num = np.einsum("...j,...j->...", a, np.cross(b, c))
    den = 1.0 + np.sum(a * b, -1) + np.sum(b * c, -1) + np.sum(c * a, -1)
    return 2.0 * np.arctan2(num, den)


def test_offsets_match_the_square_grid():
    from jaxstrain._relax._grid import OFFSETS as GRID_OFFSETS

    assert np.array_equal(OFFSETS, GRID_OFFSETS)


@pytest.mark.parametrize("n", [2, 3, 8, 17])
def test_neighbour_relations_are_symmetric(n):
    g = cubed_sphere(n)
    N, W, R = g.neighbours, g.weights, g.reverse
    p = np.repeat(np.arange(g.size), 8)
    k = np.tile(np.arange(8), g.size)
    have = W.ravel() > 0
    q = N.ravel()
    # every existing neighbour relation has its reverse slot, and it points back
    assert np.all(R.ravel()[have] >= 0)
    assert np.all(N[q[have], R.ravel()[have]] == p[have])
    assert np.all(W[q[have], R.ravel()[have]] > 0)
    # edge neighbours are reverse edge neighbours, diagonals reverse diagonals
    edge = np.isin(k, [1, 3, 4, 6])
    assert np.all(np.isin(R.ravel()[have & edge], [1, 3, 4, 6]))
    assert np.all(np.isin(R.ravel()[have & ~edge], [0, 2, 5, 7]))
    # inside a face the reverse slot is the opposite offset
    face = np.arange(g.size) // (n * n)
    same = have & (face[q] == face[p])
    opp = np.array([int(np.flatnonzero((OFFSETS == -o).all(1))[0]) for o in OFFSETS])
    assert np.all(R.ravel()[same] == opp[k[same]])
    # 8 distinct neighbours, never the centre (except the missing slot)
    for row, w, c in zip(N, W, range(g.size), strict=True):
        real = row[w > 0]
        assert len(set(real.tolist())) == real.size and c not in real


@pytest.mark.parametrize("n", [2, 5, 16])
def test_missing_diagonals_are_exactly_the_cube_corners(n):
    g = cubed_sphere(n)
    miss = np.argwhere(g.weights == 0)
    assert len(miss) == 24  # 8 cube corners x 3 cells
    ij = g.points.reshape(6, n, n, 3)
    for cell, slot in miss:
        i, j = (cell % (n * n)) // n, cell % n
        di, dj = OFFSETS[slot]
        # the cell sits in a face corner and the slot points diagonally out of it
        assert (i == 0 and di == -1) or (i == n - 1 and di == 1)
        assert (j == 0 and dj == -1) or (j == n - 1 and dj == 1)
        assert g.neighbours[cell, slot] == cell  # filled with the centre, weight 0
    del ij


def test_neighbour_distances_and_cell_areas_are_quasi_uniform():
    for n, area_bound, edge_bound in ((8, 1.3, 1.32), (32, 1.39, 1.39), (64, 1.41, 1.41)):
        g = cubed_sphere(n)
        P, N, W = g.points, g.neighbours, g.weights
        d = np.arccos(np.clip(np.sum(P[:, None] * P[N], -1), -1, 1))
        edge = d[:, [1, 3, 4, 6]]
        diag = d[:, [0, 2, 5, 7]][W[:, [0, 2, 5, 7]] > 0]
        # measured: edge ratio 1.29 (n 8), 1.381 (32), 1.397 (64); area ratio the same
        assert edge.max() / edge.min() < edge_bound
        assert g.cell_areas.max() / g.cell_areas.min() < area_bound
        assert diag.max() / diag.min() < 1.7
        assert 0.95 < diag.min() / edge.max() and diag.max() / edge.min() < 2.3
        assert g.cell_areas.sum() == pytest.approx(4 * np.pi)
        # mean spacing: the area per point is near the mean edge squared
        assert np.mean(edge) ** 2 == pytest.approx(4 * np.pi / g.size, rel=0.1)


def test_frames_are_orthonormal_and_right_handed():
    g = cubed_sphere(6)
    B = g.frames
    t1, t2 = B[..., 0], B[..., 1]
    assert np.allclose(np.sum(t1 * t1, 1), 1) and np.allclose(np.sum(t2 * t2, 1), 1)
    assert np.allclose(np.sum(t1 * t2, 1), 0)
    assert np.allclose(np.sum(t1 * g.points, 1), 0) and np.allclose(np.sum(t2 * g.points, 1), 0)
    assert np.allclose(np.cross(t1, t2), g.points)
    # t1 points to the +i neighbour inside a face (and t2 to +j)
    P, N = g.points, g.neighbours
    ahead = P[N[:, 4]] - P
    side = P[N[:, 6]] - P
    assert np.all(np.sum(ahead * t1, 1) > 0) and np.all(np.sum(side * t2, 1) > 0)


def test_dual_cells_tile_the_sphere_once_without_folds():
    n = 7
    g = cubed_sphere(n)
    assert g.dual_quads.shape == (6 * n * n - 6, 4) and g.dual_triangles.shape == (8, 3)
    P = g.points
    q = P[g.dual_quads]
    # split each quad both ways: all four corner triangles positive (a convex, unfolded cell)
    tris = [
        (q[:, 0], q[:, 1], q[:, 2]),
        (q[:, 0], q[:, 2], q[:, 3]),
        (q[:, 0], q[:, 1], q[:, 3]),
        (q[:, 1], q[:, 2], q[:, 3]),
    ]
    for a, b, c in tris:
        assert np.all(np.einsum("ij,ij->i", a, np.cross(b, c)) > 0)
    t = P[g.dual_triangles]
    assert np.all(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])) > 0)
    total = (
        _solid_angle(q[:, 0], q[:, 1], q[:, 2]).sum()
        + _solid_angle(q[:, 0], q[:, 2], q[:, 3]).sum()
        + _solid_angle(t[:, 0], t[:, 1], t[:, 2]).sum()
    )
    assert total == pytest.approx(4 * np.pi)
    # every dual quad's consecutive corners are grid neighbours
    for cyc in (g.dual_quads, g.dual_triangles):
        for k in range(cyc.shape[1]):
            a, b = cyc[:, k], cyc[:, (k + 1) % cyc.shape[1]]
            assert np.all(np.any(g.neighbours[a] == b[:, None], axis=1))


def test_cell_lookup_round_trips():
    n = 9
    g = cubed_sphere(n)
    assert np.array_equal(cube_cell_of(g.points, n), np.arange(g.size))
    face, u, v = cube_face_coords(g.points)
    assert np.array_equal(face, np.arange(g.size) // (n * n))
    i = (np.arange(g.size) % (n * n)) // n
    assert np.allclose(u, (i + 0.5) / n)


@pytest.mark.bad_shapes
def test_bad_n():
    for bad in (1, 0, 2.5, True):
        with pytest.raises(ValueError, match="integer >= 2"):
            cubed_sphere(bad)


def test_grids_are_built_once_and_shared_read_only():
    """`cubed_sphere(n)` and `sphere_grid(n)` are cached (a warm relax rebuilt them at every
    call): the same objects again, the host arrays read-only so that no caller changes another's."""
    from jaxstrain._relax._sphere_grid import sphere_grid

    g = cubed_sphere(5)
    assert cubed_sphere(5) is g
    with pytest.raises(ValueError, match="read-only"):
        g.points[0, 0] = 0.0
    assert sphere_grid(5) is sphere_grid(5) and sphere_grid(5, interp=False) is not sphere_grid(5)
    assert sphere_grid(5, interp=False).interp is None
