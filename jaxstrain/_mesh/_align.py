"""Alignment of independently parameterised meshes on the parameter domain: `align`, `Alignment`.

Two `MeshSurface`s of one object, parameterised each on its own (another triangulation, another
vertex order), agree on the parameter domain `D` only up to the choices the parameterisation
made: on a tube the origin of `s` (it moves with the vertex order), the direction of `s` and
which boundary loop is `t = 0`; on a disk where the boundary starts on the square (a continuous
offset along the boundary) and its direction; on a sphere (closed meshes) an orthogonal map of
the sphere (`_sphere_align`). `relax` refines a correspondence but cannot find one that is far
off (a tube's rings keep their mean rotation), so these are chosen first. The result type is
`_alignment.Alignment`.
"""

from __future__ import annotations

import numpy as np

from ._align_score import CRITERIA, mesh_arrays
from ._align_search import align_disk, align_tube
from ._alignment import Alignment, _caller_level, _warn_ambiguous, transform_words  # noqa: F401
from ._landmarks import interp_uv, parse_landmarks
from ._sphere_align import align_closed, warn_if_mirror
from ._surface import MeshSurface

ALIGN_MODES = ("auto", None)


def _check_pair(reference, deformed):
    for name, m in (("reference", reference), ("deformed", deformed)):
        if not isinstance(m, MeshSurface):
            raise ValueError(f"{name} must be a MeshSurface, got {type(m).__name__}")
    if reference.domain != deformed.domain:
        raise ValueError(
            f"reference and deformed must share the parameter domain: it is {reference.domain!r} "
            f"(periodic_s {reference.periodic_s}) for reference and {deformed.domain!r} (periodic_s "
            f"{deformed.periodic_s}) for deformed"
        )


def same_faces(reference, deformed) -> bool:
    """The same vertex count and the same faces (frames of one template: vertex i = vertex i)."""
    if reference.F.shape != deformed.F.shape or reference.V.shape != deformed.V.shape:
        return False
    return bool(np.array_equal(np.asarray(reference.F), np.asarray(deformed.F)))


def _canonical_rows(F) -> np.ndarray:
    """Each face's indices rotated to start at its smallest (the orientation kept)."""
    F = np.asarray(F)
    k = np.argmin(F, axis=1)
    return np.take_along_axis(F, (k[:, None] + np.arange(3)[None]) % 3, axis=1)


def inside_out(F_ref, F_def) -> bool:
    """Whether `F_def` is `F_ref` with every face reversed (row by row, any rotation of each
    row): an inside-out copy of the same connectivity, which `array_equal` does not pair."""
    F_ref, F_def = np.asarray(F_ref), np.asarray(F_def)
    if F_ref.shape != F_def.shape or F_ref.ndim != 2 or F_ref.shape[1] != 3 or not len(F_ref):
        return False
    return bool(np.array_equal(_canonical_rows(F_def), _canonical_rows(F_ref[:, ::-1])))


INSIDE_OUT = (
    "the deformed mesh's faces are the reference's, each reversed (an inside-out copy of the same "
    "connectivity), so vertex i is not paired with vertex i"
)


def _share_uv(reference, deformed):
    """`deformed` with the reference's uv (and location grid): vertex i <-> vertex i."""
    if deformed.uv is reference.uv or np.array_equal(np.asarray(deformed.uv), np.asarray(reference.uv)):
        return deformed
    return reference.with_vertices(deformed.V)


def _shared_alignment(criterion, n_landmarks=0):
    return Alignment("shared", 0.0, False, False, criterion, 0.0, float("inf"), None, False, n_landmarks)


def align(
    reference: MeshSurface,
    deformed: MeshSurface,
    landmarks=None,
    *,
    criterion: str = "procrustes",
    warn: bool = True,
) -> tuple[MeshSurface, Alignment]:
    """Align the deformed mesh's parameterisation to the reference's, so that the identity on the
    parameter domain is a good initial correspondence for `relax`.

    Candidates: on a tube every `s` shift (a scan of 256, refined to about 1/2000 by 17
    evaluations and a parabola), `s` reflected or not, loops swapped or not; on a disk every
    start offset of the boundary on the square (a scan of 64, refined likewise) in both
    directions, each the deformed mesh's harmonic map re-solved with that boundary (one
    factorisation, a product per candidate); on a sphere (two closed meshes) the rotations of
    the sphere and a reflection (`align_sphere`: a scan of about 4800 orthogonal maps, the best
    few refined). Each candidate is scored by `criterion` on samples of
    both surfaces and the least wins. The criteria do not depend on a rigid motion or a uniform
    scale of either mesh. Meshes with the same faces (frames of one template) are not searched:
    the deformed mesh takes the reference's uv (`Alignment.domain == "shared"`).

    **Arguments:**

    - `reference`, `deformed`: `MeshSurface`s, both tubes (`periodic_s`), both disks or both
      closed (on the sphere).
    - `landmarks`: `None`, an integer array (k, 2) of (reference vertex, deformed vertex) pairs,
      or a pair `(points_ref (k, 3), points_def (k, 3))` of 3D points, each snapped to its mesh
      (closest point). They fix the alignment: only transforms that bring every landmark within
      `LANDMARK_TOL` (0.25, in units of `D`) of its partner are allowed, the shift (offset) is
      the one that fits the landmarks best, and the criterion picks among the allowed discrete
      classes (e.g. the reflection that one landmark cannot fix). On the sphere: every landmark
      within `LANDMARK_TOL` (30 degrees) of its partner, the criterion deciding among those.
    - `criterion`: `"procrustes"` (default): the similarity-invariant Procrustes distance of the
      sample points; `"affine"`: the residual of the best affine fit (it also removes stretch, so
      it separates candidates more, but it is blind to symmetries up to an affine map). The
      sphere has only `"procrustes"`.
    - `warn`: warn (`UserWarning`) when the alignment is ambiguous (`Alignment.ambiguous`), or on
      the sphere a mirror image (`Alignment.mirror_3d`).

    **Returns:** `(deformed_aligned, alignment)`: a `MeshSurface` with the deformed mesh's `V`,
    `F` and new uv (tube: `T^{-1}(uv)`; disk: the re-solved harmonic map; sphere: `R^T uv`, the
    faces reversed with a reflection, so that `aligned(p) = deformed(R p)`) and the `Alignment`.
    On the sphere `relax` goes further where the Procrustes scores of two alternatives are
    close (a nearly symmetric shape): it keeps the one that relaxes to the least strain energy.

    **Raises:** `ValueError` for meshes on different domains, an unknown criterion, and bad
    landmarks, naming the landmark: an index out of range, NaN, a point far from its mesh, or a
    set that no candidate transform fits within `LANDMARK_TOL`.
    """
    _check_pair(reference, deformed)
    if criterion not in CRITERIA or (reference.on_sphere and criterion != "procrustes"):
        criteria = ("procrustes",) if reference.on_sphere else CRITERIA
        raise ValueError(f"criterion must be one of {criteria}, got {criterion!r}")
    lm = parse_landmarks(reference, deformed, landmarks)  # validated even where not needed
    if same_faces(reference, deformed):
        return _share_uv(reference, deformed), _shared_alignment(criterion, 0 if lm is None else len(lm))
    if reference.on_sphere:
        aligned, al = align_closed(reference, deformed, landmarks)
        if warn:
            _warn(al)
        return aligned, al
    search = align_tube if reference.periodic_s else align_disk
    uv, fields = search(reference, deformed, lm, criterion)
    al = Alignment(criterion=criterion, **fields)
    if warn:
        _warn(al)
    if al.kept:
        return deformed, al
    V, F, _ = mesh_arrays(deformed)
    if not reference.periodic_s:  # the disk's map was re-solved: make it even, as MeshSurface does
        try:
            return MeshSurface(V, F, _balanced(V, F, uv), periodic_s=False), al
        except ValueError:  # e.g. an ear that the new boundary start moved off a corner
            pass
    try:
        aligned = MeshSurface(V, F, uv, periodic_s=reference.periodic_s)
    except ValueError:  # the re-solved cotangent map folded a triangle: Tutte (uniform) weights
        if reference.periodic_s:
            raise
        from ._align_score import DiskScorer

        sc = DiskScorer(reference, deformed, r=2, weights="uniform")
        try:
            aligned = MeshSurface(V, F, sc.from_boundary(uv[sc.loop][None])[0], periodic_s=False)
        except ValueError as err:
            raise ValueError(
                f"align: the deformed mesh's map for the chosen alignment ({al.describe()}) is "
                f"not valid ({err}); pass align=None (each mesh's own uv){' or other landmarks' if al.n_landmarks else ''}"
            ) from err
    return aligned, al


def _warn(al: Alignment):
    """The alignment's warnings: a mirror image (the sphere), an ambiguous choice."""
    warn_if_mirror(al, _caller_level())
    if al.ambiguous:
        _warn_ambiguous(al)


def _balanced(V, F, uv):
    """The even re-parameterisation of a re-solved disk map (`MeshSurface`'s default), or the
    map as it is where balancing fails."""
    from ._balance import balance_uv

    try:
        return balance_uv(np.asarray(V, float), np.asarray(F), np.asarray(uv, float), False)
    except ValueError:
        return uv


def check_align(mode) -> None:
    """`ValueError` unless `mode` is an `align=` value (`ALIGN_MODES`)."""
    if mode not in ALIGN_MODES:
        raise ValueError(f"align must be 'auto' or None, got {mode!r}")


def traced(*arrays) -> bool:
    import jax

    return any(isinstance(x, jax.core.Tracer) for x in arrays)


def align_pair(reference, deformed, mode="auto", landmarks=None, *, warn=True):
    """What `relax`, `strain` and `similarity` do with `align=mode`, `landmarks=`: align two
    `MeshSurface`s (`mode="auto"`) or keep the identity (`None`); other surfaces pass unchanged.

    Under `jit`/`grad`/`vmap` (traced meshes) nothing can be searched: meshes with the same
    (concrete) faces share the reference's uv, others keep the identity as given (align outside
    the trace with `align` and pass its mesh).

    **Returns:** `(deformed, alignment or None)`.
    """
    check_align(mode)
    meshes = isinstance(reference, MeshSurface) and isinstance(deformed, MeshSurface)
    if landmarks is not None and not meshes:
        raise ValueError(
            "landmarks need two MeshSurfaces (vertex pairs, or 3D points snapped to each mesh); "
            "for other surfaces pass features=(st_ref, st_def, weight)"
        )
    if mode is None or not meshes:
        if meshes and landmarks is not None:
            _check_pair(reference, deformed)
            parse_landmarks(reference, deformed, landmarks)
        return deformed, None
    r, d = reference, deformed
    if not traced(r.V, r.F, r.uv, d.V, d.F, d.uv):
        return align(reference, deformed, landmarks, warn=warn)
    _check_pair(reference, deformed)
    if landmarks is not None:
        raise ValueError(
            "landmarks cannot be used inside jit/grad/vmap (the meshes are traced): call "
            "jaxstrain.align(reference, deformed, landmarks) outside and pass its mesh with align=None"
        )
    if not traced(r.F, d.F, r.uv, d.uv) and same_faces(reference, deformed):
        return _share_uv(reference, deformed), _shared_alignment("procrustes")
    return deformed, None  # traced: nothing can be searched, the identity as given


def carry_uv(source: MeshSurface, target: MeshSurface, st):
    """Parameters `st` (k, 2) of `source` carried to `target`, a mesh with the same `V` and `F`
    and other uv (the aligned mesh): the same point of the surface, in `target`'s parameters."""
    st = np.asarray(st, np.float64)
    face, bary, _ = source.locate(np.asarray(st, np.asarray(source.uv).dtype))
    idx = np.asarray(target.F, np.int64)[np.asarray(face)]
    return interp_uv(np.asarray(target.uv, np.float64), idx, np.asarray(bary, np.float64), target.periodic_s)

