"""What `MeshSurface` does with its input before parameterising: the repair it asks for, vertex
indices renumbered by it, float64 centring of far-away coordinates, which domain a mesh maps to."""

from __future__ import annotations

import numpy as np

from .._util.arrays import device_array
from ._checks import check_mesh


def _repaired(V, F, repair: str, user_uv: bool, corners):
    """`repair_mesh` as `MeshSurface(repair=...)` asks: `(V, F, report)`."""
    import warnings

    from ._repair import repair_mesh
    from ._repair_report import consistently_oriented, identity_report

    if repair not in ("auto", "refuse"):
        raise ValueError(f"repair must be 'auto' or 'refuse', got {repair!r}")
    if user_uv:  # only the orientation: uv refers to the input's vertices
        V2, F2 = check_mesh(V, F, "V", "F", allow_degenerate=True)
        report = identity_report(len(V2), len(F2))
        if not consistently_oriented(F2):
            V2, F2, report = repair_mesh(V, F, ears="keep", merge=False)
    else:
        V2, F2, report = repair_mesh(V, F, corners=corners)
    if report.changed:
        if repair == "refuse":
            raise ValueError(
                f"the mesh needs repair ({report.describe().removeprefix('repaired mesh: ')}); "
                "pass repair='auto' to repair it"
            )
        warnings.warn(report.describe(), stacklevel=_outside_level())
    return V2, F2, report


def _capped(V, F, report, holes: str, user_uv: bool, options: dict):
    """`MeshSurface(holes=...)`: `(V, F, report, strip, decided)`, the mesh capped where `holes`
    asks (`_caps.cap_mesh`, with a warning); where `"auto"` parameterised a tube on the strip to
    decide and kept it, that `(uv, periodic_s)` (else `None`); `decided`: `"cap"`, `"keep"`, or
    `"auto"` for a tube kept on the strip that `relax` may relax again capped. Under `"auto"` a
    mesh that cannot be capped keeps its loops (a warning says why)."""
    import warnings

    from ._caps import STRIP_SPREAD, boundary_loops, cap_mesh, check_holes, puncture, strip_spread

    holes = check_holes(holes)
    if holes == "keep":
        return V, F, report, None, "keep"
    if user_uv:
        if holes == "cap":
            raise ValueError("holes='cap' needs uv=None (the caps add vertices a user uv has no values for)")
        return V, F, report, None, "keep"
    loops = boundary_loops(F)
    chosen = {k: v for k, v in options.items() if k in ("periodic_s", "corners", "t0_vertex") and v is not None}
    punctured = holes == "auto" and not chosen and len(loops) == 1 and puncture(V, F, loops[0])
    if not loops or (holes == "auto" and (chosen or (len(loops) == 1 and not punctured))) or _components(F) > 1:
        return V, F, report, None, "keep"  # (several components: the parameterisation names them)
    strip, reason = None, "holes='cap'"
    if punctured:
        reason = punctured
    elif holes == "auto" and len(loops) > 2:
        reason = f"holes='auto': {len(loops)} boundary loops, more than a tube's two"
    elif holes == "auto":
        from ._param import parameterize

        uv, periodic = parameterize(V, F, weights=options["weights"], balance=options["balance"])
        spread = strip_spread(V, F, uv, periodic)
        strip = (uv, periodic)
        if spread <= STRIP_SPREAD:
            return V, F, report, strip, "auto"
        reason = (
            f"holes='auto': the tube's strip parameterisation's cells vary in shape by a factor "
            f"{spread:.0f}, above {STRIP_SPREAD:.0f}, which a strip grid cannot follow"
        )
    try:
        V2, F2, report2 = cap_mesh(V, F, report, reason)
    except ValueError as err:
        if holes == "cap":
            raise
        warnings.warn(f"MeshSurface: not capped ({reason}): {err}; the loops are kept", stacklevel=_outside_level())
        return V, F, report, strip, "keep"
    warnings.warn(f"MeshSurface: {report2.describe_caps()}", stacklevel=_outside_level())
    return V2, F2, report2, None, "cap"


def sphere_uv(V, F, report, uv, weights, resolution):
    """`(X, locator)` of a closed mesh: its spherical map (`uv`, checked, or computed; a capped
    mesh whose map fails says it was capped) and the location structure on it."""
    from .._surfaces._sphere_locate import build_sphere_locator
    from ._sphere_surface import check_sphere_map

    if uv is None:
        from ._sphere_param import sphere_parameterization

        try:
            X = sphere_parameterization(V, F, weights=weights)
        except ValueError as err:
            if not report.cap_loops:
                raise
            raise capped_map_error(report, err) from err
    else:
        X = check_sphere_map(uv, F, V.shape[0])
    return X, build_sphere_locator(X, F, resolution)


def capped_fields(mesh, reason: str) -> dict:
    """The fields of `mesh.capped(reason)`: its repaired vertices (float64, relative to its
    origin) capped by `cap_mesh`, the report extended, the closed mesh's spherical map."""
    import jax.numpy as jnp

    from ._caps import cap_mesh

    V, F, report = cap_mesh(np.asarray(mesh.V, np.float64), np.asarray(mesh.F), mesh.repair, reason)
    X, grid = sphere_uv(V, F, report, None, "cotan", None)
    dtype = mesh.V.dtype
    return dict(
        V=device_array(V, dtype=dtype), F=device_array(F, dtype=jnp.int32), uv=device_array(X, dtype=dtype),
        grid=grid, periodic_s=False, origin=mesh.origin, repair=report, on_sphere=True, holes="cap",
    )


def _components(F) -> int:
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    F = np.asarray(F, np.int64)
    n = int(F.max()) + 1
    rows, cols = F[:, [0, 1, 2]].ravel(), F[:, [1, 2, 0]].ravel()
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    return int(connected_components(graph, directed=False)[0])


def capped_map_error(report, err: Exception) -> ValueError:
    """The error of a capped mesh whose spherical map failed, saying it was capped."""
    return ValueError(
        f"{len(report.cap_loops)} boundary loops were capped ({report.cap_reason or 'holes=cap'}), "
        f"but the closed mesh has no spherical map: {err}"
    )


def _outside_level() -> int:
    """`stacklevel` of the first frame outside this module and equinox (the user's call)."""
    import sys

    frame, level = sys._getframe(1), 1
    while frame is not None and (
        frame.f_code.co_filename == __file__ or "equinox" in frame.f_code.co_filename
    ):
        frame, level = frame.f_back, level + 1
    return level


def _renumber(report, idx, name):
    """Input vertex indices -> mesh vertex indices."""
    idx = np.asarray(idx)
    if (
        not np.issubdtype(idx.dtype, np.integer)
        or np.any(idx < 0)
        or np.any(idx >= len(report.vertex_map))
    ):
        raise ValueError(
            f"{name} must be vertex indices in [0, {len(report.vertex_map) - 1}], got {idx.tolist()}"
        )
    out = report.vertex_map[idx]
    if np.any(out < 0):
        raise ValueError(f"{name} {idx.tolist()} include vertices in no face")
    return out.tolist() if out.ndim else int(out)


def _centred(V: np.ndarray, F: np.ndarray, dtype):
    """`(V relative to its origin, origin or None)`; warns when `dtype` cannot represent it."""
    from .._util.precision import far_origin, warn_if_imprecise

    origin = far_origin(V)
    if origin.any():
        V = np.asarray(V, dtype=np.float64) - origin
    warn_if_imprecise(V, F, dtype, "V", stacklevel=4)
    return V, (tuple(float(x) for x in origin) if origin.any() else None)


def _check_st(st, on_sphere: bool = False):
    st = device_array(st)
    d = 3 if on_sphere else 2
    if st.ndim == 0 or st.shape[-1] != d:
        what = "unit 3-vectors on the sphere" if on_sphere else "parameter points s, t"
        raise ValueError(f"st must have shape (..., {d}) ({what}), got {st.shape}")
    return st


def _sphere_input(uv, F, periodic_s, corners, t0_vertex) -> bool:
    """Whether `MeshSurface` maps the mesh to the sphere: `uv` of unit 3-vectors, or no `uv` and
    no boundary edge (a closed mesh; `sphere_parameterization` checks the rest)."""
    if uv is not None:
        return np.ndim(uv) == 2 and np.shape(uv)[1] == 3
    from ._closed import has_boundary

    if has_boundary(F):
        return False
    if periodic_s or corners is not None or t0_vertex is not None:
        raise ValueError(
            "F is closed (no boundary), so it maps to the sphere; periodic_s, corners and "
            "t0_vertex are for open meshes (a disk or a tube)"
        )
    return True
