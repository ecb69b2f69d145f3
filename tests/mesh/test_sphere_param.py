"""The spherical parameterisation of closed genus-0 meshes (`_mesh._sphere_param`, `_closed`)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from jaxstrain._mesh._closed import (
    SUPPORTED_CLOSED,
    cap_holes,
    check_closed_genus0,
    is_bijective,
    sphere_distortion,
    sphere_orientation,
    spherical_areas,
    vertex_areas,
)
from jaxstrain._mesh._sphere_balance import balance_area
from jaxstrain._mesh._sphere_param import (
    conformal_sphere_map,
    mobius_centre,
    sphere_parameterization,
)
from tests.sphere_fixtures import (
    capped_lv,
    ellipsoid,
    fibonacci_sphere,
    icosphere,
    load_lv,
    star,
    torus,
    uv_sphere,
)


def kabsch(A, B):
    """Rotation-or-reflection R minimising |A R - B| and det(R)."""
    U, _, Vt = np.linalg.svd(A.T @ B)
    R = U @ Vt
    return R, np.linalg.det(R)


def angles(X, Y):
    return np.arccos(np.clip(np.sum(X * Y, axis=1), -1.0, 1.0))


# ---------------------------------------------------------------------------------------------
# sphere -> sphere: identity up to a rotation


@pytest.mark.parametrize("balance", [False, True])
def test_sphere_maps_to_itself_up_to_rotation(balance):
    V, F = icosphere(4)  # 2562 vertices, edges ~0.055 rad
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    W = 2.5 * V @ Q.T + np.array([1.0, -2.0, 0.5])  # moved, rotated, scaled copy
    X = sphere_parameterization(W, F, balance=balance)
    R, det = kabsch(X, V)
    assert det == pytest.approx(1.0)  # a rotation: orientation kept, no reflection
    err = angles(X @ R, V)
    # measured: max 4.3e-4 rad, mean 1.3e-4 (2 Schwarz sweeps; without them 0.032 / 0.012)
    assert err.max() < 2e-3
    assert err.mean() < 5e-4
    assert is_bijective(X, F)


def test_mobius_centre_zeroes_the_centroid_and_keeps_the_sphere():
    V, F = icosphere(3)
    # a strongly non-centred conformal image of the sphere: push the points toward a pole
    c = np.array([0.0, 0.3, 0.6])
    Y = V + c
    X = (1 - c @ c) * Y / np.sum(Y * Y, axis=1, keepdims=True) + c
    w = vertex_areas(V, F)
    assert np.linalg.norm(w @ X / w.sum()) > 0.3
    Z = mobius_centre(X, w)
    assert np.allclose(np.linalg.norm(Z, axis=1), 1.0)
    assert np.linalg.norm(w @ Z / w.sum()) < 1e-9
    # conformal automorphism of the sphere: back to the identity up to a rotation
    R, det = kabsch(Z, V)
    assert det == pytest.approx(1.0)
    assert angles(Z @ R, V).max() < 1e-6


# ---------------------------------------------------------------------------------------------
# ellipsoid, star, UV sphere: fold-free, distortion numbers


@pytest.mark.parametrize("shape", ["ellipsoid", "star"])
def test_no_flips_and_balancing_evens_the_grid(shape):
    V, F = ellipsoid(4) if shape == "ellipsoid" else star(4)
    Xc = sphere_parameterization(V, F, balance=False)
    X, info = sphere_parameterization(V, F, return_info=True)
    for Y in (Xc, X):
        assert np.all(sphere_orientation(Y, F) > 0)
        assert spherical_areas(Y, F).sum() == pytest.approx(4 * np.pi, rel=1e-9)
    dc = sphere_distortion(V, F, Xc)
    db = sphere_distortion(V, F, X)
    assert dc["flipped"] == db["flipped"] == 0
    assert db["coverage"] == pytest.approx(1.0)
    # conformal map: small angle distortion, large area distortion
    # measured: ellipsoid 1.0 deg / 1.052, star 1.6 deg / 1.064
    assert dc["angle_mean_abs_deg"] < 2.0
    assert dc["dilatation_mean"] < 1.08
    assert dc["area_log_rms"] > 0.5
    # balanced: near equal area; a 6 x 8 x 8 cubed sphere then holds near-even shares
    assert db["area_log_rms"] < 0.06
    assert 0.75 < db["area_ratio_p01"] and db["area_ratio_p99"] < 1.15
    assert db["grid_max_share"] < 1.6 < dc["grid_max_share"]
    assert db["grid_half_area_cells"] > 0.42 > dc["grid_half_area_cells"]
    assert info["balance"]["rms_log_area"][-1] == pytest.approx(db["area_log_rms"], rel=1e-6)


def test_star_on_an_irregular_mesh():
    """A Fibonacci-hull (Delaunay) star: 11% negative cotangent weights, valences 5-7. The full
    Newton steps flip a few hundred triangles here; the local step control keeps them."""
    V, F = fibonacci_sphere(5002)
    U = V / np.linalg.norm(V, axis=1, keepdims=True)
    th = np.arctan2(U[:, 1], U[:, 0])
    V = U * (1 + 0.3 * np.cos(6 * th) * np.sqrt(1 - U[:, 2] ** 2))[:, None]
    X, info = sphere_parameterization(V, F, return_info=True)
    assert is_bijective(X, F)
    d = sphere_distortion(V, F, X)
    # measured: 2 iterations, rms log area 0.567 -> 0.030, grid max share 1.38
    assert d["area_log_rms"] < 0.05 and d["grid_max_share"] < 1.6
    assert d["dilatation_max"] < 6.0  # no slivers


def test_distortion_of_the_identity_map_is_small():
    V, F = icosphere(4)
    d = sphere_distortion(V, F, V)
    assert d["flipped"] == 0 and d["coverage"] == pytest.approx(1.0)
    assert d["angle_max_deg"] < 0.1  # chord triangles of a sphere mesh are its own triangles
    assert d["dilatation_max"] < 1.001
    assert 0.9 < d["area_ratio_min"] and d["area_ratio_max"] < 1.1  # flat vs spherical areas


def test_distortion_counts_flips():
    V, F = icosphere(2)
    X = V.copy()
    X[0] = -X[0]  # drag one vertex to the antipode: its fan folds
    d = sphere_distortion(V, F, X)
    assert d["flipped"] > 0
    assert not is_bijective(X, F)


def test_uv_sphere_with_pole_fans_falls_back_and_stays_fold_free():
    V, F = uv_sphere((32, 32))
    X, info = sphere_parameterization(V, F, return_info=True)
    assert is_bijective(X, F)
    assert info["weights"] in ("cotan", "uniform")
    assert sphere_distortion(V, F, X)["area_log_rms"] < 0.15


def test_uniform_weights_and_partial_strength():
    V, F = ellipsoid(3)
    X = sphere_parameterization(V, F, weights="uniform")
    assert is_bijective(X, F)
    Xc = conformal_sphere_map(V, F)
    Xh, _ = balance_area(V, F, Xc, strength=0.5)
    full = sphere_distortion(V, F, sphere_parameterization(V, F))
    half = sphere_distortion(V, F, Xh)
    conf = sphere_distortion(V, F, Xc)
    assert is_bijective(Xh, F)
    assert full["area_log_rms"] < half["area_log_rms"] < conf["area_log_rms"]
    assert conf["dilatation_mean"] < half["dilatation_mean"] < full["dilatation_mean"]


# ---------------------------------------------------------------------------------------------
# the real heart: LV endocardium with its two valve holes capped


def test_cap_holes_closes_the_lv():
    V, F = load_lv()
    V2, F2 = cap_holes(V, F)
    assert V2.shape[0] == V.shape[0] + 2  # two valve rings -> two centroids
    assert F2.shape[0] == F.shape[0] + 48 + 24  # one fan face per ring edge
    check_closed_genus0(V2, F2)  # closed, manifold, oriented, genus 0
    # the centroids are the ring means, in the order of igl.boundary_loop_all
    import igl

    loops = igl.boundary_loop_all(F)
    for k, loop in enumerate(loops):
        assert np.allclose(V2[len(V) + k], V[loop].mean(axis=0))
        fan = F2[len(F):][np.any(F2[len(F):] == len(V) + k, axis=1)]
        assert len(fan) == len(loop)
    # idempotent on a closed mesh
    V3, F3 = cap_holes(V2, F2)
    assert np.array_equal(F3, F2) and np.array_equal(V3, V2)


def test_capped_lv_parameterisation():
    V, F = capped_lv(1)  # 12.6k faces
    X, info = sphere_parameterization(V, F, return_info=True)
    assert is_bijective(X, F)
    d = sphere_distortion(V, F, X)
    dc = sphere_distortion(V, F, conformal_sphere_map(V, F))
    # measured (12576 faces): conformal rms log area 0.66, grid max share 8.3;
    # balanced 0.023 and 1.45
    assert d["flipped"] == 0
    assert d["area_log_rms"] < 0.05
    assert d["grid_max_share"] < 2.0 < 5.0 < dc["grid_max_share"]
    assert dc["angle_mean_abs_deg"] < 1.0  # measured 0.61


def test_capped_lv_coarse_is_fold_free():
    V, F = capped_lv(0)  # the shipped 3144-face mesh, valence-48 and -24 cap centres
    X = sphere_parameterization(V, F)
    assert is_bijective(X, F)


# ---------------------------------------------------------------------------------------------
# bad input


def test_genus_one_is_refused():
    V, F = torus()
    with pytest.raises(ValueError, match=r"genus 1.*" + re.escape(SUPPORTED_CLOSED)):
        sphere_parameterization(V, F)


def test_topology_errors_say_what_the_mesh_is_and_what_would_work():
    """Issue 30 item 13: not "cannot map F to the sphere" (F is no name a user gave)."""
    from jaxstrain import MeshSurface

    V, F = torus()
    with pytest.raises(ValueError) as err:
        MeshSurface(V, F)
    msg = str(err.value)
    assert "cannot map F" not in msg and msg.startswith("the mesh has no parameterisation")
    assert "closed surface of genus 1" in msg and "cut it along a loop around each handle" in msg
    V1, F1 = icosphere(1)
    V1, F1 = np.asarray(V1), np.asarray(F1)
    with pytest.raises(ValueError, match=r"2 connected components \(separate surfaces: split it"):
        MeshSurface(np.concatenate([V1, V1 + 5.0]), np.concatenate([F1, F1 + len(V1)]))


def test_two_components_are_refused():
    V, F = icosphere(1)
    V2 = np.vstack([V, V + 3.0])
    F2 = np.vstack([F, F + len(V)])
    with pytest.raises(ValueError, match=r"2 connected components.*" + re.escape(SUPPORTED_CLOSED)):
        sphere_parameterization(V2, F2)


def test_open_mesh_is_refused():
    V, F = load_lv()
    with pytest.raises(ValueError, match=r"open: .*2 boundary loop.*cap_holes.*" + re.escape(SUPPORTED_CLOSED)):
        sphere_parameterization(V, F)


def test_non_manifold_edge_is_refused():
    V, F = icosphere(1)
    # a fin: a third face on an existing edge
    a, b = F[0, 0], F[0, 1]
    V2 = np.vstack([V, [[3.0, 3.0, 3.0]]])
    F2 = np.vstack([F, [[a, b, len(V)]]])
    with pytest.raises(ValueError, match=r"non-manifold.*more than two faces.*" + re.escape(SUPPORTED_CLOSED)):
        sphere_parameterization(V2, F2)


def test_non_manifold_vertex_is_refused():
    V, F = icosphere(1)
    # two spheres glued at one vertex: vertex 0 of the second copy is vertex 0 of the first
    W = -V + 2 * V[0]
    F2 = F + len(V)
    F2[F2 == len(V)] = 0
    V2 = np.vstack([V, W])
    keep = np.ones(len(V2), bool)
    keep[len(V)] = False
    remap = np.cumsum(keep) - 1
    F2 = np.vstack([F, remap[F2]])
    # second copy mirrored: fix its winding so only the vertex is the problem
    F2[len(F):] = F2[len(F):, ::-1]
    with pytest.raises(ValueError, match=r"non-manifold at 1 vertices.*" + re.escape(SUPPORTED_CLOSED)):
        sphere_parameterization(V2[keep], F2)


def test_inconsistent_orientation_is_refused():
    V, F = icosphere(2)
    F = F.copy()
    F[5] = F[5, ::-1]
    with pytest.raises(ValueError, match=r"not consistently oriented.*" + re.escape(SUPPORTED_CLOSED)):
        sphere_parameterization(V, F)


def test_shapes_and_unused_vertices_are_refused():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="shape"):
        sphere_parameterization(V[:, :2], F)
    with pytest.raises(ValueError, match="in no face"):
        sphere_parameterization(np.vstack([V, [[5.0, 5.0, 5.0]]]), F)
    U = V / np.linalg.norm(V, axis=1, keepdims=True)
    with pytest.raises(ValueError, match="strength"):
        balance_area(V, F, U, strength=2.0)
    U[0] = -U[0]
    with pytest.raises(ValueError, match="bijective"):
        balance_area(V, F, U)


def test_capped_lv_fixture_shape():
    V, F = capped_lv(0)
    assert F.shape == (3144, 3)
