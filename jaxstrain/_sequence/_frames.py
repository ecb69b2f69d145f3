"""The frames of a sequence as `MeshSurface`s, and the reference's own mesh (input numbering)."""

from __future__ import annotations

import warnings

import numpy as np

from .._mesh import MeshSurface
from .._mesh._caps import one_domain
from .._util.precision import with_origin


def as_frames(surfaces, reference: int) -> tuple[list, np.ndarray, np.ndarray]:
    """`MeshSurface`s of the frames, and the reference's vertices (float64) and faces in its input
    numbering (the rows of `Track.vertex_xyz` and the faces of its strain).

    **Arguments:**

    - `surfaces`: a sequence of `MeshSurface`s or `(V, F)` pairs.
    - `reference`: the reference frame's index.

    **Returns:** `(frames, V_ref, F_ref)`. A `(V, F)` frame with the reference's faces becomes
    `ref.with_input_vertices(V)` (one template: the same uv, so the identity on the parameter domain
    is the template's vertex i <-> vertex i); any other pair its own `MeshSurface(V, F)`.
    """
    items = list(surfaces)
    if len(items) < 2:
        raise ValueError(f"a sequence needs at least 2 frames, got {len(items)}")
    if isinstance(reference, bool) or not isinstance(reference, (int, np.integer)) or not 0 <= reference < len(items):
        raise ValueError(f"reference must be a frame index in [0, {len(items)}), got {reference!r}")
    ref_item = items[reference]
    ref = ref_item if isinstance(ref_item, MeshSurface) else _surface(ref_item, reference)
    V_ref, F_ref = _input_mesh(ref_item, ref)
    frames = []
    for k, item in enumerate(items):
        if k == reference:
            frames.append(ref)
        elif isinstance(item, MeshSurface):
            frames.append(item)
        elif not isinstance(ref_item, MeshSurface) and _same_faces(item, k, F_ref, len(V_ref)):
            frames.append(ref.with_input_vertices(np.asarray(item[0], np.float64)))
        else:
            frames.append(_surface(item, k))
    frames = _one_domain(frames)
    return frames, V_ref, F_ref


def _one_domain(frames: list) -> list:
    """The frames on one parameter domain (`one_domain`: tubes `holes="auto"` kept on the strip
    capped where others were capped); other mixtures are refused."""
    try:
        frames = one_domain(frames)
    except ValueError as err:
        raise ValueError(f"the tubes kept on the strip cannot be capped as the other frames were ({err})") from err
    domains = {f.domain for f in frames}
    if len(domains) > 1:
        raise ValueError(f"the frames are on different parameter domains {sorted(domains)}: they cannot be tracked")
    return frames


def _pair(item, k):
    try:
        V, F = item
        V, F = np.asarray(V, np.float64), np.asarray(F)
    except (TypeError, ValueError):
        raise ValueError(f"frame {k}: expected a MeshSurface or a (V, F) pair, got {type(item).__name__}") from None
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"frame {k}: V must be (#V, 3) and F (#F, 3), got {V.shape} and {F.shape}")
    return V, F


def _surface(item, k) -> MeshSurface:
    V, F = _pair(item, k)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*capped.*")  # the caps' one line, per frame
        try:
            return MeshSurface(V, F)
        except ValueError as err:
            raise ValueError(f"frame {k}: {err}") from err


def _same_faces(item, k, F_ref, nv) -> bool:
    V, F = _pair(item, k)
    return V.shape[0] == nv and F.shape == F_ref.shape and bool(np.array_equal(F, F_ref))


def _input_mesh(item, ref: MeshSurface) -> tuple[np.ndarray, np.ndarray]:
    """The reference as given: `(V, F)` of a pair; of a `MeshSurface` its mesh without the caps'
    fans and centres (a repair that merged or split vertices cannot be undone: pass `(V, F)`)."""
    if not isinstance(item, MeshSurface):
        return _pair(item, -1)
    rep = ref.repair
    n_caps = len(rep.cap_loops)
    n_kept = rep.n_vertices_out - n_caps
    identity = np.array_equal(rep.vertex_map, np.arange(rep.n_vertices_in)) and n_kept == rep.n_vertices_in
    if not identity or len(rep.split_edges):
        raise ValueError(
            "the reference MeshSurface was repaired (merged, dropped or split vertices): pass the "
            "reference frame as a (V, F) pair so that its strain is on the input's faces"
        )
    V = np.asarray(with_origin(ref.V, ref), np.float64)[:n_kept]
    F = np.asarray(ref.F)[: ref.F.shape[0] - len(rep.cap_owner)]
    return V, F
