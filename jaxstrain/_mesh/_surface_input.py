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


def repaired_and_centred(V, F, dtype):
    """`(V, F, origin, report)` of a mesh as `MeshSurface(V, F)` makes them before it
    parameterises (`repair="auto"`, no `uv`; `V` centred and rounded to `dtype`): for the
    command line's capping, which needs no parameterisation (a mesh with more than two holes
    has none)."""
    V2, F2, report = _repaired(V, F, "auto", False, None)
    V2, F2 = check_mesh(V2, F2, "V", "F")
    V2, origin = _centred(np.asarray(V2, np.float64), F2, dtype)
    return np.asarray(V2, dtype), F2, origin, report


def _capped(V, F, report, holes: str, user_uv: bool, options: dict):
    """`MeshSurface(holes=...)`: `(V, F, report, strip)`, the mesh capped where `holes` asks
    (`_caps.cap_mesh`, with a warning) and, where `"auto"` parameterised a tube on the strip to
    decide and kept it, that `(uv, periodic_s)` (else `None`)."""
    import warnings

    from ._caps import STRIP_SPREAD, boundary_loops, cap_mesh, check_holes, strip_spread

    holes = check_holes(holes)
    if holes == "keep":
        return V, F, report, None
    if user_uv:
        if holes == "cap":
            raise ValueError("holes='cap' needs uv=None (the caps add vertices a user uv has no values for)")
        return V, F, report, None
    loops = boundary_loops(F)
    chosen = {k: v for k, v in options.items() if k in ("periodic_s", "corners", "t0_vertex") and v is not None}
    if not loops or (holes == "auto" and (chosen or len(loops) == 1)) or _components(F) > 1:
        return V, F, report, None  # (several components: the parameterisation names them)
    strip, reason = None, "holes='cap'"
    if holes == "auto" and len(loops) > 2:
        reason = f"holes='auto': {len(loops)} boundary loops, more than a tube's two"
    elif holes == "auto":
        from ._param import parameterize

        uv, periodic = parameterize(V, F, weights=options["weights"], balance=options["balance"])
        spread = strip_spread(V, F, uv, periodic)
        if spread <= STRIP_SPREAD:
            return V, F, report, (uv, periodic)
        reason = (
            f"holes='auto': the tube's strip map shapes its cells {spread:.0f}x apart, above "
            f"{STRIP_SPREAD:.0f}, which a strip grid cannot follow"
        )
    V2, F2, report = cap_mesh(V, F, report, reason)
    warnings.warn(f"MeshSurface: {report.describe_caps()}", stacklevel=_outside_level())
    return V2, F2, report, strip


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
