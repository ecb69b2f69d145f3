"""Alignment of independently parameterised meshes on the parameter domain: `align`, `Alignment`.

Two `MeshSurface`s of one object, parameterised each on its own (another triangulation, another
vertex order), agree on the parameter domain `D` only up to the choices the parameterisation
made: on a tube the origin of `s` (it moves with the vertex order), the direction of `s` and
which boundary loop is `t = 0`; on a disk where the boundary starts on the square (a continuous
offset along the boundary) and its direction. `relax` refines a correspondence but cannot find
one that is far off (a tube's rings keep their mean rotation), so these are chosen first.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ._align_score import CRITERIA, mesh_arrays
from ._align_search import AMBIGUOUS_GAP, align_disk, align_tube
from ._landmarks import interp_uv, parse_landmarks
from ._surface import MeshSurface

ALIGN_MODES = ("auto", None)


@dataclass(frozen=True)
class Alignment:
    """The transform `align` chose, with its score and the runner-up's.

    The aligned deformed mesh satisfies `aligned(st) = deformed(T(st))`: the reference point
    `reference(st)` starts out corresponding to `deformed(T(st))`.

    - `domain`: `"tube"` (periodic strip), `"disk"` (square) or `"shared"` (the same faces:
      vertex `i` of one mesh is vertex `i` of the other, and the deformed mesh takes the
      reference's uv; nothing is searched).
    - `shift`: tube: the `s` shift `delta` in `[0, 1)` of `T(s, t) = (+-s + delta, t or 1 - t)`;
      disk: the boundary start offset, the fraction of the deformed boundary's arc length (from
      the first vertex of its boundary loop, in loop order) at which the square's corner `(0, 0)`
      sits.
    - `reflected`: tube: `s -> -s`; disk: the boundary runs around the square the other way.
    - `swapped`: tube: the loops are swapped (`t -> 1 - t`); disk: always `False`.
    - `criterion`, `score`: the criterion and the chosen transform's score (lower is better;
      `"procrustes"`: the RMS residual of the best similarity fit of the deformed samples onto the
      reference samples, relative to the reference's RMS size).
    - `runner_up`, `runner_up_transform`: the best genuinely different candidate (another
      discrete class, or a local minimum of the score at least 1/8 away) and its
      `(shift, reflected, swapped)`.
    - `ambiguous`: the two score within `AMBIGUOUS_GAP` (2 %) of each other (with landmarks:
      only when the runner-up fits them too).
    - `n_landmarks`, `landmark_max`: how many landmarks decided, and their largest mismatch in
      `D` after the transform (`nan` without landmarks).
    - `kept`: the deformed mesh's own uv scored as well as the best candidate (within 0.1 % +
      3e-4) and were kept as they are (the identity: e.g. material coordinates on both meshes).
    """

    domain: str
    shift: float
    reflected: bool
    swapped: bool
    criterion: str
    score: float
    runner_up: float
    runner_up_transform: tuple | None
    ambiguous: bool
    n_landmarks: int = 0
    landmark_max: float = float("nan")
    kept: bool = False

    @property
    def gap(self) -> float:
        """`(runner_up - score) / runner_up`: 0 when they tie, 1 when the best is perfect."""
        if not np.isfinite(self.runner_up) or self.runner_up <= 0:
            return 1.0 if np.isfinite(self.score) else 0.0
        return float((self.runner_up - self.score) / self.runner_up)

    def transform(self, st):
        """Tube: `T(st)` (..., 2), reference parameters -> the deformed mesh's own parameters."""
        if self.domain != "tube":
            raise ValueError(f"transform(st) exists only for a tube, this alignment is {self.domain!r}")
        st = np.asarray(st, float)
        s = (-st[..., 0] if self.reflected else st[..., 0]) + self.shift
        t = 1.0 - st[..., 1] if self.swapped else st[..., 1]
        return np.stack([np.mod(s, 1.0), t], axis=-1)

    def describe(self) -> str:
        """One line: the domain, the transform, the score and the runner-up's."""
        if self.domain == "shared":
            return "shared connectivity: vertex i <-> vertex i (the reference's uv)"
        if self.domain == "tube":
            what = f"s shift {self.shift:.4f}" + (", s reflected" if self.reflected else "")
            what += ", loops swapped" if self.swapped else ""
        else:
            what = f"boundary offset {self.shift:.4f}" + (", reversed" if self.reflected else "")
        what += " (own uv kept)" if self.kept else ""
        lm = f", {self.n_landmarks} landmarks" if self.n_landmarks else ""
        amb = ", AMBIGUOUS" if self.ambiguous else ""
        return f"{self.domain}: {what}; {self.criterion} {self.score:.4g} (runner-up {self.runner_up:.4g}{lm}){amb}"

    def as_dict(self) -> dict:
        """Plain fields and `gap`, `describe()` (JSON-ready)."""
        def num(x):
            return float(x) if np.isfinite(x) else None

        return {
            "domain": self.domain, "shift": self.shift, "reflected": self.reflected,
            "swapped": self.swapped, "criterion": self.criterion, "score": num(self.score),
            "runner_up": num(self.runner_up), "gap": num(self.gap), "ambiguous": self.ambiguous,
            "n_landmarks": self.n_landmarks, "landmark_max": num(self.landmark_max), "kept": self.kept,
            "describe": self.describe(),
        }


def transform_words(domain: str, transform) -> str:
    """A candidate transform `(shift, reflected, swapped)` in words, e.g. "s shifted by 0.5508,
    s reflected, loops swapped" (tube) or "boundary offset 0.2500, reversed" (disk)."""
    if transform is None:
        return "none"
    shift, reflected, swapped = transform
    if domain == "tube":
        words = [f"s shifted by {float(shift):.4f}"]
        words += ["s reflected (s -> -s)"] if reflected else ["s not reflected"]
        words += ["loops swapped (t -> 1 - t)"] if swapped else ["loops not swapped"]
    else:
        words = [f"boundary offset {float(shift):.4f}"]
        words += ["boundary reversed"] if reflected else ["boundary in the same direction"]
    return ", ".join(words)


def _warn_ambiguous(al: Alignment):
    gap = 100 * al.gap
    if gap >= 0:
        closeness = f"scores within {gap:.1f}% of it"
    else:  # the deformed mesh's own uv were kept, scoring as well as the best within tolerance
        closeness = f"scores {-gap:.1f}% better (the deformed mesh's own uv were kept)"
    warnings.warn(
        f"the alignment of the two parameterisations is ambiguous: the chosen one ({al.describe()}) "
        f"and the runner-up ({transform_words(al.domain, al.runner_up_transform)}), which "
        f"{closeness} ({al.criterion} {al.score:.4g} vs {al.runner_up:.4g}; ambiguous below a "
        f"{100 * AMBIGUOUS_GAP:.0f}% difference), e.g. because the shape is (nearly) symmetric; "
        "pass landmarks=[(reference vertex, deformed vertex), ...] (two or more, spread out) to "
        "settle it",
        stacklevel=_caller_level(),
    )


def _caller_level() -> int:
    """`stacklevel` of the first caller outside the package (`relax`, `strain`, ... call `align`)."""
    import os
    import sys

    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    frame, level = sys._getframe(1), 1  # the caller of this function: `_warn_ambiguous`
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(package + os.sep):
        frame, level = frame.f_back, level + 1
    return level


def _check_pair(reference, deformed):
    for name, m in (("reference", reference), ("deformed", deformed)):
        if not isinstance(m, MeshSurface):
            raise ValueError(f"{name} must be a MeshSurface, got {type(m).__name__}")
    if reference.periodic_s != deformed.periodic_s:
        raise ValueError(
            "reference and deformed must share the parameter domain: periodic_s is "
            f"{reference.periodic_s} for reference and {deformed.periodic_s} for deformed"
        )


def _same_faces(reference, deformed) -> bool:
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
    factorisation, a product per candidate). Each candidate is scored by `criterion` on samples of
    both surfaces and the least wins. The criteria do not depend on a rigid motion or a uniform
    scale of either mesh. Meshes with the same faces (frames of one template) are not searched:
    the deformed mesh takes the reference's uv (`Alignment.domain == "shared"`).

    **Arguments:**

    - `reference`, `deformed`: `MeshSurface`s, both tubes (`periodic_s`) or both disks.
    - `landmarks`: `None`, an integer array (k, 2) of (reference vertex, deformed vertex) pairs,
      or a pair `(points_ref (k, 3), points_def (k, 3))` of 3D points, each snapped to its mesh
      (closest point). They fix the alignment: only transforms that bring every landmark within
      `LANDMARK_TOL` (0.25, in units of `D`) of its partner are allowed, the shift (offset) is
      the one that fits the landmarks best, and the criterion picks among the allowed discrete
      classes (e.g. the reflection that one landmark cannot fix).
    - `criterion`: `"procrustes"` (default): the similarity-invariant Procrustes distance of the
      sample points; `"affine"`: the residual of the best affine fit (it also removes stretch, so
      it separates candidates more, but it is blind to symmetries up to an affine map).
    - `warn`: warn (`UserWarning`) when the alignment is ambiguous (`Alignment.ambiguous`).

    **Returns:** `(deformed_aligned, alignment)`: a `MeshSurface` with the deformed mesh's `V`,
    `F` and new uv (tube: `T^{-1}(uv)`; disk: the re-solved harmonic map) and the `Alignment`.

    **Raises:** `ValueError` for meshes on different domains, an unknown criterion, and bad
    landmarks, naming the landmark: an index out of range, NaN, a point far from its mesh, or a
    set that no candidate transform fits within `LANDMARK_TOL`.
    """
    _check_pair(reference, deformed)
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    lm = parse_landmarks(reference, deformed, landmarks)  # validated even where not needed
    if _same_faces(reference, deformed):
        return _share_uv(reference, deformed), _shared_alignment(criterion, 0 if lm is None else len(lm))
    search = align_tube if reference.periodic_s else align_disk
    uv, fields = search(reference, deformed, lm, criterion)
    al = Alignment(criterion=criterion, **fields)
    if warn and al.ambiguous:
        _warn_ambiguous(al)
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


def _balanced(V, F, uv):
    """The even re-parameterisation of a re-solved disk map (`MeshSurface`'s default), or the
    map as it is where balancing fails."""
    from ._balance import balance_uv

    try:
        return balance_uv(np.asarray(V, float), np.asarray(F), np.asarray(uv, float), False)
    except ValueError:
        return uv


def _tracer(*arrays) -> bool:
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
    if mode not in ALIGN_MODES:
        raise ValueError(f"align must be 'auto' or None, got {mode!r}")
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
    if not _tracer(r.V, r.F, r.uv, d.V, d.F, d.uv):
        return align(reference, deformed, landmarks, warn=warn)
    _check_pair(reference, deformed)
    if landmarks is not None:
        raise ValueError(
            "landmarks cannot be used inside jit/grad/vmap (the meshes are traced): call "
            "jaxstrain.align(reference, deformed, landmarks) outside and pass its mesh with align=None"
        )
    if not _tracer(r.F, d.F, r.uv, d.uv) and _same_faces(reference, deformed):
        return _share_uv(reference, deformed), _shared_alignment("procrustes")
    return deformed, None  # traced: nothing can be searched, the identity as given


def carry_uv(source: MeshSurface, target: MeshSurface, st):
    """Parameters `st` (k, 2) of `source` carried to `target`, a mesh with the same `V` and `F`
    and other uv (the aligned mesh): the same point of the surface, in `target`'s parameters."""
    st = np.asarray(st, np.float64)
    face, bary, _ = source.locate(np.asarray(st, np.asarray(source.uv).dtype))
    idx = np.asarray(target.F, np.int64)[np.asarray(face)]
    return interp_uv(np.asarray(target.uv, np.float64), idx, np.asarray(bary, np.float64), target.periodic_s)


same_faces, traced = _same_faces, _tracer  # for the relaxation stage (public names)
