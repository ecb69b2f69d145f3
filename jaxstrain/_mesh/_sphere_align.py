"""Alignment over the rotations of the sphere, and a reflection (issue 17, item 3).

Two independently parameterised closed surfaces of one object agree on the sphere only up to a
rotation, and a reflection when one map came out mirrored (the algorithm notes, Sec. 8). `relax`
refines a correspondence but cannot find one that is far off, so the orthogonal map `R` is chosen
first: every candidate `R` is scored by how well `reference(p)` and `deformed(R p)` agree on a
set of sample points `p`, by the similarity-invariant Procrustes distance (the open-surface
alignment's default criterion): both point sets centred, area-weighted, scaled to unit RMS, and
`sqrt(1 - rho^2)` with `rho` the largest correlation over proper rotations of R^3 (0: equal up
to a similarity; 1: unrelated). It is blind to rigid motions and a uniform scale of either
surface, so the meshes may sit anywhere in space.

Candidates: about `N_CANDIDATES` rotations spread evenly over SO(3) (super-Fibonacci, Alexa
2022, tiled by the cube's rotations: `_sphere_search.scan_rotations`), each also composed with
the reflection `diag(1, 1, -1)`, all scored at once; the best few distinct candidates
(`FAR_ANGLE` apart or of the other reflection class) are refined together with more samples
(`_sphere_refine.refine`, a batched model-based search over a rotation vector; it replaced a
Nelder-Mead per candidate, ~115 sequential evaluations each). The alignment is ambiguous
when the best two are within `AMBIGUOUS_GAP` (a shape with a symmetry, e.g. an ellipsoid's
180-degree turns), which warns; landmarks decide such cases. A nearly symmetric shape can fool the Procrustes score (measured: a
40k-face potato, truth 0.0399 against its 180-degree turn 0.0404): `relax` then decides among
the alternatives by the strain energy left after a coarse relaxation from each.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import numpy as np

from .._surfaces._rotated import RotatedSphereSurface
from .._surfaces._surface import AbstractSurface
from ._align_search import AMBIGUOUS_GAP
from ._closed import normalize_rows
from ._sphere_refine import refine
from ._sphere_search import (  # noqa: F401  (the last two: importable from here)
    MIRROR,
    SphereScorer,
    procrustes_distance,
    scan_rotations,
    super_fibonacci_rotations,
)

# the scan: ~N_CANDIDATES rotations (x 2 with the reflection), 9 degrees from any rotation on
# average, 17 at most (`scan_rotations`)
N_CANDIDATES = 2400
FAR_ANGLE = np.radians(40.0)  # a runner-up of the same class is at least this far from the best
# (runner_up - best) / runner_up below AMBIGUOUS_GAP: ambiguous (the open-surface alignment's
# threshold: symmetric shapes tie to sampling noise, distinct alignments won by 0.04 or more there)
SAME_BASIN = np.radians(10.0)  # refined alternatives closer than this are one
MAX_ALTERNATIVES = 4  # distinct candidates refined (and offered to relax's energy check)
ALTERNATIVE_FACTOR = 2.5  # ... whose scan score is within this factor of the best
LANDMARK_TOL = np.radians(30.0)  # a landmark farther than this on the sphere refuses a candidate
SCAN_N, REFINE_N = 6, 14  # cubed-sphere sample grids: 216 points for the scan, 1176 to refine
# A mirror image (issue 30 item 5): where the best fit through an improper orthogonal map of R^3,
# refined, is below this fraction of the best proper fit, refined, the deformed surface is taken
# as the reference's mirror image (strain does not change under a reflection of R^3).
MIRROR_3D_FACTOR = 0.5


@dataclass(frozen=True)
class SphereAlignment:
    """What `align_sphere` chose. The aligned deformed surface is `p -> deformed(rotation @ p)`.

    - `rotation` (3, 3): orthogonal, `det = -1` when `reflected`.
    - `score`, `runner_up`: Procrustes distances of the best and of the best genuinely different
      candidate (lower is better); `runner_up_rotation` that candidate's matrix.
    - `ambiguous`: `gap < AMBIGUOUS_GAP`; `n_landmarks`, `landmark_max` (radians on the sphere).
    - `alternatives`: `(R, score)` of the distinct refined candidates (best first): the scan's
      local minima at least `FAR_ANGLE` apart (or of the other class) within
      `ALTERNATIVE_FACTOR` of the best, at most `MAX_ALTERNATIVES`.
    - `decided_by`: `"procrustes"`, or `"relaxation"` when `relax` chose among the alternatives
      by the strain energy after a coarse relaxation from each (`relaxed_energies`, in the order
      of `alternatives`).
    """

    rotation: np.ndarray
    reflected: bool
    score: float
    runner_up: float
    runner_up_rotation: np.ndarray
    ambiguous: bool
    n_landmarks: int = 0
    landmark_max: float = float("nan")
    alternatives: tuple = ()
    decided_by: str = "procrustes"
    relaxed_energies: tuple = ()
    mirror_3d: bool = False

    @property
    def gap(self) -> float:
        """`(runner_up - score) / runner_up`: 0 when they tie, 1 when the best is perfect."""
        if not np.isfinite(self.runner_up) or self.runner_up <= 0:
            return 1.0
        return float((self.runner_up - self.score) / self.runner_up)

    def as_dict(self) -> dict:
        """Plain fields and `gap`, `describe()` (JSON-ready)."""

        def num(x):
            return float(x) if np.isfinite(x) else None

        return {
            "domain": "sphere",
            "rotation": np.asarray(self.rotation, float).tolist(),
            "reflected": bool(self.reflected),
            "score": num(self.score),
            "runner_up": num(self.runner_up),
            "gap": num(self.gap),
            "ambiguous": bool(self.ambiguous),
            "n_landmarks": int(self.n_landmarks),
            "landmark_max": num(self.landmark_max),
            "mirror_3d": bool(self.mirror_3d),
            "describe": self.describe(),
        }

    def describe(self) -> str:
        angle = turn_degrees(self.rotation)
        amb = " AMBIGUOUS" if self.ambiguous else ""
        return (
            f"sphere: rotation by {angle:.1f} deg"
            + (" with a reflection" if self.reflected else "")
            + f"; procrustes {self.score:.4g} (runner-up {self.runner_up:.4g}){amb}"
        )


def rotation_angle(R) -> float:
    """The angle (radians) of a rotation matrix."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def turn_degrees(R) -> float:
    """The angle (degrees) of an orthogonal matrix's rotation: of `R diag(1, 1, -1)` when
    `det R = -1`."""
    R = np.asarray(R, np.float64)
    return float(np.degrees(rotation_angle(R @ MIRROR if np.linalg.det(R) < 0 else R)))


def mirror_words(al) -> str:
    """One line: the deformed surface was fitted through a reflection of R^3."""
    return (
        "the deformed closed surface is a mirror image of the reference: a reflection of 3D space "
        f"fits it (Procrustes {al.score:.3g}), no rotation does; the correspondence pairs each point "
        "with its mirror point (the strain does not change under a reflection)"
    )


def warn_if_mirror(al, stacklevel: int) -> None:
    """The one-line warning (`mirror_words`) where `al` fitted a mirror image (`stacklevel` as
    for a `warnings.warn` in the caller)."""
    if al.mirror_3d:
        warnings.warn(mirror_words(al), UserWarning, stacklevel=stacklevel + 1)


def _landmark_mismatch(Rs, lm):
    """Largest angle (C,) between `R a_k` and `b_k` over the landmark pairs `(a, b)`."""
    a, b = lm
    Ra = np.einsum("cij,kj->cki", Rs, a)
    return np.arccos(np.clip(np.einsum("cki,ki->ck", Ra, b), -1.0, 1.0)).max(axis=1)


def _contradiction(Rs, lm) -> ValueError:
    """No candidate `Rs` (C, 3, 3) fits the landmarks `lm`: the error names a landmark (the
    command line gives its line): the one pair without which a candidate fits the others, else
    the one the closest candidate leaves furthest from its partner."""
    a, b = lm
    angles = np.arccos(np.clip(np.einsum("cij,kj,ki->ck", Rs, a, b), -1.0, 1.0))  # (C, k)
    head = (
        "landmarks: no rotation or reflection brings every landmark within "
        f"{np.degrees(LANDMARK_TOL):.0f} degrees of its partner on the sphere"
    )
    culprits = [j for j in range(len(a)) if len(a) > 2 and _fits_without(angles, j)]
    if len(culprits) == 1:
        j = culprits[0]
        return ValueError(f"{head}; landmark {j} contradicts the others (they fit without it; check the pair)")
    best = angles[int(np.argmin(angles.max(axis=1)))]
    j = int(np.argmax(best))
    return ValueError(
        f"{head}; the closest leaves landmark {j} {np.degrees(best[j]):.0f} degrees from it (check the pairs)"
    )


def _fits_without(angles, j: int) -> bool:
    """Whether a candidate brings every landmark but `j` within `LANDMARK_TOL` (`angles` (C, k))."""
    return bool((np.delete(angles, j, axis=1).max(axis=1) < LANDMARK_TOL).any())


def parse_sphere_landmarks(reference, deformed, landmarks):
    """Landmarks as unit vectors `(a, b)` (k, 3) on the two parameter spheres (`b` in the deformed
    surface's own parameters), or `None`.

    Two `MeshSurface`s: vertex pairs in the input's numbering (`MeshSurface.vertex_map`: the
    vertices as given, before any repair merged or dropped some), or 3D points snapped to each
    mesh (closest point on its triangles, refused when far from it), their parameters the
    spherical map interpolated there (issue 30, items 1 and 2), as on disks and tubes. Other
    surfaces: `(p_ref, p_def)` parameter points on the sphere."""
    if landmarks is None:
        return None
    from ._landmarks import interp_uv, parse_landmarks
    from ._surface import MeshSurface

    if isinstance(reference, MeshSurface) and isinstance(deformed, MeshSurface):
        lm = parse_landmarks(reference, deformed, landmarks)
        a = np.asarray(lm.st_ref, np.float64)
        b = interp_uv(np.asarray(deformed.uv, np.float64), lm.def_vertices, lm.def_bary, False)
        return normalize_rows(a), normalize_rows(b)
    if not (isinstance(landmarks, tuple) and len(landmarks) == 2):
        raise ValueError(
            "landmarks: vertex pairs need two MeshSurfaces; for other surfaces on the sphere pass "
            "a pair (p_ref (k, 3), p_def (k, 3)) of parameter points (unit vectors)"
        )
    a, b = (np.asarray(x, np.float64) for x in landmarks)
    if (
        a.ndim != 2
        or a.shape[1] != 3
        or a.shape != b.shape
        or not np.all(np.isfinite(a))
        or not np.all(np.isfinite(b))
    ):
        raise ValueError(
            f"landmarks must be two (k, 3) arrays of parameter points, got {a.shape} and {b.shape}"
        )
    return normalize_rows(a), normalize_rows(b)


def _picks(cands, refl, s):
    """Indices of the distinct scan candidates to refine, best first, from the scan scores `s`:
    the best, then each next best at least `FAR_ANGLE` from those picked (or of the other
    reflection class), within `ALTERNATIVE_FACTOR` of the best, at most `MAX_ALTERNATIVES`."""
    picked = []
    for i in np.argsort(s):
        if not np.isfinite(s[i]) or len(picked) == MAX_ALTERNATIVES or s[i] > ALTERNATIVE_FACTOR * s[picked[0] if picked else i]:
            break
        tr = np.einsum("kij,ij->k", cands[picked], cands[i]) if picked else np.zeros(0)
        same = refl[picked] == refl[i] if picked else np.zeros(0, bool)
        if np.any(same & (np.arccos(np.clip((tr - 1) / 2, -1, 1)) < FAR_ANGLE)):
            continue
        picked.append(int(i))
    return picked


def _distinct(refined):
    """The refined candidates `(R, score)`, best first, two that refined into one basin once
    (`None`: one that `refine` merged into a better one's basin)."""
    alternatives = []
    for Ra, sa in sorted((r for r in refined if r is not None), key=lambda a: a[1]):
        if all(np.linalg.det(Rb) * np.linalg.det(Ra) < 0 or rotation_angle(Rb.T @ Ra) > SAME_BASIN
               for Rb, _ in alternatives):
            alternatives.append((Ra, sa))
    return alternatives


@functools.lru_cache(maxsize=4)
def _scan_candidates(n: int):
    """`scan_rotations(n)` and which candidates are reflections, built once (read-only)."""
    reps, cands = scan_rotations(n)
    out = reps, cands, np.linalg.det(cands) < 0
    for a in out:
        a.flags.writeable = False
    return out


def align_sphere(reference, deformed, landmarks=None, *, warn: bool = True):
    """Choose the rotation (or reflection) `R` of the sphere for which `deformed(R p)` best matches
    `reference(p)` (module docstring), so that the identity is a good start for `relax`.

    **Arguments:** `reference`, `deformed` surfaces on the sphere; `landmarks` `None`, or for two
    `MeshSurface`s an integer array (k, 2) of (reference vertex, deformed vertex) pairs in the
    input's numbering, or `(points_ref, points_def)` (k, 3) 3D points snapped to each mesh; for
    other surfaces `(p_ref, p_def)` (k, 3) parameter points: only candidates bringing every
    landmark within `LANDMARK_TOL` of its partner on the sphere are allowed; `warn`: warn when
    ambiguous.

    **Returns:** `(deformed_aligned, alignment)`: `RotatedSphereSurface(deformed, R)` and a
    `SphereAlignment`.

    **Raises:** `ValueError` for surfaces off the sphere, bad landmarks, or landmarks no candidate fits.
    """
    for name, s in (("reference", reference), ("deformed", deformed)):
        if not isinstance(s, AbstractSurface) or s.domain != "sphere":
            raise ValueError(f"align_sphere: {name} must be a surface on the sphere domain")
    lm = parse_sphere_landmarks(reference, deformed, landmarks)
    reps, cands, refl = _scan_candidates(N_CANDIDATES)
    ok = np.ones(len(cands), bool) if lm is None else _landmark_mismatch(cands, lm) < LANDMARK_TOL
    if not ok.any():
        raise _contradiction(cands, lm)
    scan = SphereScorer(reference, deformed, SCAN_N)
    fine = SphereScorer(reference, deformed, REFINE_N)

    def allowed(R):
        return lm is None or _landmark_mismatch(R[None], lm)[0] < LANDMARK_TOL

    s, s_mirror = (np.where(ok, x, np.inf) for x in scan.scan(reps))
    picks = _picks(cands, refl, s)
    # a reflection of R^3 may fit better: its candidates refined too (in the same rounds), compared
    mirror_picks = _picks(cands, refl, s_mirror) if np.min(s_mirror) < np.min(s) else []
    starts = [cands[i] for i in picks + mirror_picks]
    refined = refine(fine, starts, np.arange(len(starts)) >= len(picks), allowed)
    alternatives, mirror_3d = _distinct(refined[: len(picks)]), False
    if mirror_picks:
        mirrored = _distinct(refined[len(picks):])
        if mirrored[0][1] < MIRROR_3D_FACTOR * alternatives[0][1]:
            alternatives, mirror_3d = mirrored, True
    R, score = alternatives[0]
    R2, runner = alternatives[1] if len(alternatives) > 1 else (np.full((3, 3), np.nan), np.inf)
    reflected = bool(np.linalg.det(R) < 0)
    gap = (runner - score) / runner if np.isfinite(runner) and runner > 0 else 1.0
    n_lm = 0 if lm is None else len(lm[0])
    lm_max = float("nan") if lm is None else float(_landmark_mismatch(R[None], lm)[0])
    al = SphereAlignment(
        R, reflected, score, float(runner), R2, bool(gap < AMBIGUOUS_GAP), n_lm, lm_max,
        alternatives=tuple((a, float(b)) for a, b in alternatives), mirror_3d=mirror_3d,
    )
    if warn:
        warn_if_mirror(al, 2)
    if warn and al.ambiguous:
        warnings.warn(
            f"align_sphere: the alignment is ambiguous ({al.describe()}; gap {al.gap:.3g} < "
            f"{AMBIGUOUS_GAP}): the shape may have a symmetry; pass landmarks to decide",
            UserWarning,
            stacklevel=2,
        )
    return RotatedSphereSurface(deformed, R), al


def align_closed(reference, deformed, landmarks=None):
    """`align` for two closed `MeshSurface`s: `align_sphere`'s choice (no warning: `align` says
    it), as an `Alignment` (`domain "sphere"`) and the deformed mesh with its map turned.

    **Arguments:** `reference`, `deformed` closed meshes; `landmarks` as for `align`.

    **Returns:** `(turned_map(deformed, R), alignment)`: `aligned(p) = deformed(R p)`.
    """
    from ._alignment import Alignment
    from ._sphere_surface import turned_map

    _, sa = align_sphere(reference, deformed, landmarks, warn=False)
    R, R2 = np.asarray(sa.rotation, np.float64), np.asarray(sa.runner_up_rotation, np.float64)
    runner = (turn_degrees(R2), bool(np.linalg.det(R2) < 0), False) if np.all(np.isfinite(R2)) else None
    al = Alignment(
        "sphere", turn_degrees(R), bool(sa.reflected), False, "procrustes", float(sa.score),
        float(sa.runner_up), runner, bool(sa.ambiguous), int(sa.n_landmarks), float(sa.landmark_max),
        rotation=tuple(map(tuple, R.tolist())), mirror_3d=bool(sa.mirror_3d),
    )
    return turned_map(deformed, R), al
