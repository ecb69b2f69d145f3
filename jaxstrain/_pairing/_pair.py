"""The pair of surfaces `relax` relaxes: two `MeshSurface`s aligned (`align="auto"`), landmarks
turned into feature rows, and the default number of levels."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._mesh._align import align_pair, carry_uv
from .._mesh._landmarks import LANDMARK_WEIGHT, landmark_features
from .._mesh._surface import MeshSurface
from .._relax._setup import check_grid, level_sizes
from .._util.derived import derived

# Levels `relax(levels=None)` uses for two independently parameterised meshes (an alignment was
# searched). Measured on LV tube pairs 000 -> 004/008/012/016/020 (the deformed frame re-meshed,
# permuted, moved; default grid 29x17): median error 1.70/1.29/2.12/1.02/1.81 mm with two levels,
# 1.29/1.82/1.95/1.87/1.78 mm with one (396 iterations on 008, near max_iterations).
ALIGNED_LEVELS = 2
DEFAULT_GRID = (32, 32)  # `relax(grid=None)` unless both surfaces are meshes
# `relax(grid=None)` for two MeshSurfaces: about #V/3 points of the reference (a relaxation grid
# finer than the smooth surface's ~#V/2 samples resolves nothing more), within these bounds, in
# the proportion of the reference's 3D lengths along s and t (cells about square). Measured with
# two levels: LV tube 000 -> 008 (1451 vertices, 29x17) 1.29 mm, against 3.51 mm on 32x32 and
# 1.7-2.7 mm on other grids of 384-640 points; analytic cylinder (816 vertices, 27x10) 1.81 mm,
# against 2.52 mm on 32x32; LV wall patch (150 vertices, 8x8) 1.01 mm.
MESH_GRID_POINTS = (64, 512)


def mesh_grid(reference) -> tuple[int, int]:
    """The default relaxation grid `(ns, nt)` for a `MeshSurface` reference (`MESH_GRID_POINTS`)."""
    J = np.asarray(reference.jacobian(np.asarray(reference.uv)))
    ls, lt = np.median(np.linalg.norm(J, axis=-2), axis=0)  # 3D length per unit s, t
    lo, hi = MESH_GRID_POINTS
    n = float(np.clip(reference.V.shape[0] / 3.0, lo, hi))
    ratio = float(np.clip(ls / lt, 0.1, 10.0)) if lt > 0 and ls > 0 else 1.0
    ns = max(int(round(np.sqrt(n * ratio))), 6 if reference.periodic_s else 5)
    return ns, max(int(round(n / ns)), 5)


def prepare_pair(reference, deformed, align, landmarks, features, grid, levels):
    """Align `deformed` to `reference` (`align_pair`), carry the user's features to the aligned
    mesh's parameters, add the landmarks' feature rows and pick the number of levels.

    **Returns:** `(deformed, alignment, features, grid, levels)`.
    """
    aligned, alignment = align_pair(reference, deformed, align, landmarks)
    if grid is None:
        grid = mesh_grid(reference) if isinstance(reference, MeshSurface) and isinstance(aligned, MeshSurface) else DEFAULT_GRID
    if features is not None and aligned is not deformed:
        try:
            st_ref, st_def, weight = features
        except (TypeError, ValueError):
            raise ValueError(
                "features must be a triple (st_ref (k,2), st_def (k,2), weight scalar or (k,))"
            ) from None
        st_def = np.asarray(st_def, np.float64).reshape(-1, 2)
        features = (st_ref, carry_uv(deformed, aligned, st_def), weight)
    if landmarks is not None:
        ns, nt = check_grid(grid, bool(reference.periodic_s))
        rows = landmark_features(reference, aligned, landmarks, LANDMARK_WEIGHT, grid=(ns, nt))
        if features is None:
            features = rows
        else:
            st_ref, st_def, weight = features
            k = np.asarray(st_ref).reshape(-1, 2).shape[0]
            features = (
                np.concatenate([np.asarray(st_ref, np.float64).reshape(-1, 2), rows[0]]),
                np.concatenate([np.asarray(st_def, np.float64).reshape(-1, 2), rows[1]]),
                np.concatenate([np.broadcast_to(np.asarray(weight, np.float64), (k,)), rows[2]]),
            )
    if levels is None:
        levels = 1
        if alignment is not None and alignment.domain != "shared":
            ns, nt = check_grid(grid, bool(reference.periodic_s))
            try:
                level_sizes(ns, nt, bool(reference.periodic_s), ALIGNED_LEVELS)
                levels = ALIGNED_LEVELS
            except ValueError:  # the grid is too small for two levels
                pass
    return aligned, alignment, features, grid, levels


def smooth_if_mesh(surface, traced: bool = False):
    """A `MeshSurface`'s smooth surface (`to_grid_surface()`: a `GridSurface`, on the sphere a
    `SphereGridSurface`; see `relax(smooth_meshes=...)`); other surfaces unchanged."""
    if not isinstance(surface, MeshSurface):
        return surface
    if traced:  # its default grid shape depends on the mesh's values
        raise ValueError(
            "relax under jax.jit/jax.vmap with a MeshSurface: pass mesh.to_grid_surface(shape) "
            "(or smooth_meshes=False)"
        )
    # once per mesh (a reference relaxed against many frames, a similarity matrix's meshes)
    return derived(surface, ("smooth", jnp.result_type(float)), surface.to_grid_surface, surface.V, surface.uv)
