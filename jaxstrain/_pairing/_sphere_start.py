"""The starts of a relaxation on the sphere: which alignment of the two spherical maps to relax
from (`choose_by_relaxation`, with its ambiguity warning), frames of one template paired vertex by
vertex (`_same_template`, `_on_reference_map`), and the closest-point start of two independently
parameterised closed meshes (`_less_strained_start`)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._relax._levels import run_level_jit
from .._relax._sphere_grid import from_sphere, sphere_grid
from .._relax._steps import RelaxConfig, geometry, host_constraints, local_step
from .._surfaces._rotated import RotatedSphereSurface
from .._util.arrays import device_array
from .._util.compile import fast_jit

CHECK_N, CHECK_ITERATIONS = 8, 60  # the coarse relaxation that decides between alignments
CHECK_FACTOR = 1.5  # alternatives whose Procrustes score is within this factor of the best
CHECK_AMBIGUOUS = 1.25  # energies within this factor: the shape is (nearly) symmetric


def _carried(a, g, b):
    """`b` (k, 3) turned by the smallest rotation taking `a` to `g` (unit vectors (k, 3)): a
    landmark's target moved as far as its reference point was snapped to the grid point `g`
    (first order: after the alignment the start is near the identity), so that the pull is not
    off by up to half a grid cell (as `landmark_features` does on the square)."""
    v, c = np.cross(a, g), np.einsum("ki,ki->k", a, g)
    out = b + np.cross(v, b) + np.cross(v, np.cross(v, b)) / (1.0 + c)[:, None]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _snap(points, x):
    """Indices of the grid points `x` (N, 3) nearest to unit vectors `points` (k, 3)."""
    return np.argmax(np.asarray(points) @ np.asarray(x).T, axis=1)


def _constraints(N, x, pins, feats, dtype):
    mask = np.ones((N, 2))
    if pins is not None and len(pins):
        mask[_snap(pins, x)] = 0
    if feats is not None and len(feats[0]):
        fi, fst, fw = _snap(feats[0], x), feats[1], feats[2]
        if len(feats) > 3 and np.any(feats[3]):  # landmark rows: the target moved as the start
            fst = fst.copy()
            sel = np.asarray(feats[3], bool)
            fst[sel] = _carried(feats[0][sel], np.asarray(x, np.float64)[fi[sel]], fst[sel])
    else:
        fi, fst, fw = np.zeros((0,), np.int64), np.zeros((0, 3)), np.zeros((0,))
    return host_constraints(mask, fi, fst, fw, dtype)


def choose_by_relaxation(reference, deformed, alignment, start=None):
    """Among the alignment's alternatives with a Procrustes score within `CHECK_FACTOR` of the
    best, keep the one whose start relaxes to the least strain energy (a coarse `CHECK_N` grid,
    `CHECK_ITERATIONS` iterations at most): the quantity the method trusts decides where the
    similarity-invariant point fit cannot (a nearly symmetric shape). Warns when the best two
    energies are within `CHECK_AMBIGUOUS` (a symmetric shape: landmarks decide).

    `start(R, g) -> (y, R2)`: each alternative's start on the check grid `g` (chart coordinates
    under the rotation `R2`; `None` for `y = 0`), the one `relax` would take from it (the
    closest points of two meshes, `_less_strained_start`); default the rotation itself. Measured
    on a bent and bulged capsule re-meshed (issue 26): from the rotations the coarse energies
    were 0.069, 0.063, 0.078, 0.048 and the last (an end-to-end copy, 4.4 of a length of 5 from
    the truth) was kept without a warning; from each one's closest points 0.031 (the true one),
    0.039, 0.034, 0.028: a near tie, said as one."""
    import dataclasses
    import warnings

    cands = [R for R, sc in alignment.alternatives if sc <= CHECK_FACTOR * alignment.score]
    if len(cands) < 2:
        if alignment.ambiguous:  # the Procrustes scores tie and nothing else decided
            warnings.warn(ambiguity_words(alignment), UserWarning, stacklevel=3)
        return alignment
    dtype = jnp.result_type(float)
    g = sphere_grid(CHECK_N, dtype)
    cons = _constraints(g.size, np.asarray(g.x), None, None, dtype)
    config = RelaxConfig(max_iterations=CHECK_ITERATIONS, hold_rotation=True)
    energies = []
    for R in cands:
        y, R2 = (None, R) if start is None else start(R, g)
        work = RotatedSphereSurface(deformed, R2)
        _, stats = run_level_jit(reference, work, g.identity() if y is None else y, cons, g, config)
        e = np.asarray(stats["energy"])[: int(stats["iterations"])]
        energies.append(float(np.nanmin(e)) if e.size and np.isfinite(e).any() else np.inf)
    order = np.argsort(energies)
    best = int(order[0])
    ambiguous = energies[int(order[1])] < CHECK_AMBIGUOUS * energies[best]
    out = dataclasses.replace(
        alignment,
        rotation=cands[best],
        reflected=bool(np.linalg.det(cands[best]) < 0),
        ambiguous=bool(ambiguous),
        decided_by="relaxation",
        relaxed_energies=tuple(energies),
    )
    if ambiguous:
        warnings.warn(ambiguity_words(out, cands[int(order[1])]), UserWarning, stacklevel=3)
    return out


def ambiguity_words(alignment, other=None) -> str:
    """One line, in words: which alignments tie (the chosen one and `other`, by default the
    Procrustes runner-up) and what decides (issue 26, item 4)."""
    from .._mesh._sphere_align import turn_degrees

    R = alignment.rotation
    R2 = alignment.runner_up_rotation if other is None else np.asarray(other)
    if alignment.decided_by == "relaxation":
        e = sorted(alignment.relaxed_energies)
        tie = f"{len(e)} alignments relax to similar strain energies ({e[0]:.3g} and {e[1]:.3g})"
    else:
        tie = f"two alignments fit equally well (Procrustes {alignment.score:.4g} and {alignment.runner_up:.4g})"
    other = ""
    if np.all(np.isfinite(R2)):
        D = R.T @ R2
        refl = np.linalg.det(D) < 0
        angle = turn_degrees(D)
        other = f"; the other one is the chosen one turned by {angle:.0f} degrees" + (
            " with a reflection" if refl else ""
        )
    return (
        f"the alignment of the closed surfaces is ambiguous: {tie}, so the shape is (nearly) "
        f"symmetric and the correspondence may be one of its symmetric copies{other}; pass "
        "landmarks (two or more pairs, spread out) to decide"
    )


def _same_template(reference, deformed) -> bool:
    """Two `MeshSurface`s with the same faces (frames of one template) but each its own spherical
    map (built separately): vertex i of one is vertex i of the other (issue 30, item 6; as
    `align` pairs them on disks and tubes and the command line does)."""
    from .._mesh._align import same_faces, traced
    from .._mesh._surface import MeshSurface

    if not (isinstance(reference, MeshSurface) and isinstance(deformed, MeshSurface)):
        return False
    if traced(reference.V, reference.F, reference.uv, deformed.V, deformed.F, deformed.uv):
        return False
    return same_faces(reference, deformed) and not _shared(reference, deformed)


def _on_reference_map(reference, deformed):
    """`deformed`'s vertices on the reference's connectivity and spherical map (in float64 with
    its origin added back: `with_vertices` takes the input's coordinates)."""
    V = np.asarray(deformed.V, np.float64)
    if deformed.origin is not None:
        V = V + np.asarray(deformed.origin, np.float64)
    return reference.with_vertices(V)


def _carried_map(shared, own, phi):
    """Parameters `phi` (N, 3) of the mesh `shared` (the reference's map) carried to the same
    mesh with its own map `own`: the same point of the surface (face and barycentrics), in
    `own`'s parameters."""
    face, bary, _ = shared.locate(phi)
    idx = np.asarray(own.F, np.int64)[np.asarray(face)]
    b = np.asarray(bary, np.float64)
    q = np.einsum("nk,nkd->nd", b, np.asarray(own.uv, np.float64)[idx])
    return device_array(q / np.linalg.norm(q, axis=1, keepdims=True), phi.dtype)


def _shared(reference, deformed) -> bool:
    """Same mesh parameterisation (e.g. `with_vertices` of one mesh): nothing to align. Parametric
    surfaces share the domain as the user wrote it: not aligned either."""
    ru, du = getattr(reference, "uv", None), getattr(deformed, "uv", None)
    if ru is None or du is None:
        return True
    if ru.shape != du.shape or reference.F.shape != deformed.F.shape:
        return False
    return bool(np.array_equal(np.asarray(reference.F), np.asarray(deformed.F)) and np.allclose(ru, du, atol=1e-7))


def _meshes(*surfaces) -> bool:
    from .._mesh._surface import MeshSurface

    return all(isinstance(s, MeshSurface) for s in surfaces)


def _less_strained_start(meshes, reference, deformed, g, R, memo=None):
    """`(y0, R)` of the closest-point start (`closest_point_params`; the orthogonal matrix that
    takes the grid onto those points best becomes the alignment, `y0` the non-rigid rest) where
    its mean grid strain energy is below the rotation start's (`y = 0` under `R`), else
    `(None, R)`: the method's own measure decides. Measured on a capsule (radius 1, length 5,
    one bump) and a re-meshed, permuted, moved copy: the rotation start relaxed to a median
    4.5 from the truth; this start to 0.28 (0.24 with the unbatched rigid fit before). `memo`:
    a `ClosestMemo` of the deformed mesh (`closest_memo`)."""
    from .._mesh._closest_start import closest_point_params, orthogonal_fit

    x = np.asarray(g.x, np.float64)
    phi = closest_point_params(*meshes, R, x, memo=memo)
    R2 = orthogonal_fit(x, phi)
    y = _closest_point_start(phi, g, R2, g.x.dtype)
    zero = jnp.zeros_like(y)
    e_rot = float(_start_energy(reference, RotatedSphereSurface(deformed, R), zero, g))
    e_cp = float(_start_energy(reference, RotatedSphereSurface(deformed, R2), y, g))
    return (y, R2) if e_cp < e_rot else (None, R)


@fast_jit
def _start_energy(reference, work, y, g):
    """The mean strain energy of the grid's local step at `y` (the map `p -> work(p + ...)`)."""
    return local_step(geometry(reference, g), work, y).energy


def closest_starts(meshes, reference, deformed, memo=None):
    """`start(R, g) -> (y, R2)` for `choose_by_relaxation`: the start `relax` takes from the
    alignment `R` of the two `meshes` (`reference`, `deformed`: the surfaces relaxed, e.g. their
    smooth patches), the closest points where they strain less than the rotation. The starts
    share one `ClosestMemo` (`memo`, default a new one): their rigid fits differ only in the
    alignment's start."""
    memo = closest_memo(meshes) if memo is None else memo
    return lambda R, g: _less_strained_start(meshes, reference, deformed, g, R, memo)


def closest_memo(meshes):
    """A `ClosestMemo` of the deformed mesh of `meshes` (reference, deformed): the rigid fits of
    one pair share it."""
    from .._mesh._closest_start import ClosestMemo

    return ClosestMemo.of_mesh(meshes[1])


def _closest_point_start(phi, g, R, dtype):
    """The first level's chart coordinates of the closest-point parameters `phi` in the aligned
    frame (`work(p) = deformed(R p)`), shortened towards the aligned start (`y = 0`) only at the
    points of dual cells that would fold, and held where the chart would be left (the step
    control's `_safe_step`: a closest-point map folds where the surfaces' curvatures differ)."""
    return _fold_free_start(device_array(phi @ np.asarray(R, np.float64), dtype), g)


@fast_jit
def _fold_free_start(phi, g):
    """`_closest_point_start` on the device, one program (`phi` already in the aligned frame):
    traced op by op, its two step-control loops were lowered anew at every call (0.2 s)."""
    from .._relax._core import safe_step as _safe_step
    from .._relax._sphere_grid import sphere_folded_points

    y = from_sphere(phi, g)
    y = jnp.where(jnp.isfinite(y), y, 0.0)
    zero = jnp.zeros_like(y)
    y0, _, ok = _safe_step(zero, y, 12, lambda v: sphere_folded_points(v, g, 0.0))
    return jnp.where(ok, y0, zero)
