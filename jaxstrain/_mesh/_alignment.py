"""The alignment's result, `Alignment`: the transform `align` chose on any parameter domain, its
score and the runner-up's, in words (`describe`, `transform_words`) and in the ambiguity warning."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ._align_search import AMBIGUOUS_GAP


@dataclass(frozen=True)
class Alignment:
    """The transform `align` chose, with its score and the runner-up's.

    The aligned deformed mesh satisfies `aligned(st) = deformed(T(st))`: the reference point
    `reference(st)` starts out corresponding to `deformed(T(st))`.

    - `domain`: `"tube"` (periodic strip), `"disk"` (square), `"sphere"` (closed) or `"shared"`
      (the same faces: vertex `i` of one mesh is vertex `i` of the other, and the deformed mesh
      takes the reference's uv; nothing is searched).
    - `shift`: tube: the `s` shift `delta` in `[0, 1)` of `T(s, t) = (+-s + delta, t or 1 - t)`;
      disk: the boundary start offset, the fraction of the deformed boundary's arc length (from
      the first vertex of its boundary loop, in loop order) at which the square's corner `(0, 0)`
      sits; sphere: the angle in degrees of the rotation `T(p) = R p` (of `R diag(1, 1, -1)`
      when reflected).
    - `reflected`: tube: `s -> -s`; disk: the boundary runs around the square the other way;
      sphere: `det R = -1`.
    - `swapped`: tube: the loops are swapped (`t -> 1 - t`); disk and sphere: always `False`.
    - `criterion`, `score`: the criterion and the chosen transform's score (lower is better;
      `"procrustes"`: the RMS residual of the best similarity fit of the deformed samples onto the
      reference samples, relative to the reference's RMS size).
    - `runner_up`, `runner_up_transform`: the best genuinely different candidate (another
      discrete class, or a local minimum of the score at least 1/8 away) and its
      `(shift, reflected, swapped)` (sphere: a local minimum at least 40 degrees away, or of the
      other reflection class).
    - `ambiguous`: the two score within `AMBIGUOUS_GAP` (2 %) of each other (with landmarks:
      only when the runner-up fits them too).
    - `n_landmarks`, `landmark_max`: how many landmarks decided, and their largest mismatch in
      `D` after the transform (sphere: radians on the sphere; `nan` without landmarks).
    - `kept`: the deformed mesh's own uv scored as well as the best candidate (within 0.1 % +
      3e-4) and were kept as they are (the identity: e.g. material coordinates on both meshes);
      sphere: always `False`.
    - `rotation`: sphere: the orthogonal matrix `R` (3, 3), as nested tuples (`np.asarray` it);
      `None` elsewhere.
    - `mirror_3d`: sphere: the deformed surface is the reference's mirror image (a reflection of
      R^3 fits it, no rotation does; `align_sphere`); `False` elsewhere.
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
    rotation: tuple | None = None
    mirror_3d: bool = False

    @property
    def gap(self) -> float:
        """`(runner_up - score) / runner_up`: 0 when they tie, 1 when the best is perfect."""
        if not np.isfinite(self.runner_up) or self.runner_up <= 0:
            return 1.0 if np.isfinite(self.score) else 0.0
        return float((self.runner_up - self.score) / self.runner_up)

    def transform(self, st):
        """Tube: `T(st)` (..., 2); sphere: `R p` (..., 3): reference parameters -> the deformed
        mesh's own parameters."""
        if self.domain == "sphere":
            return np.asarray(st, float) @ np.asarray(self.rotation, float).T
        if self.domain != "tube":
            raise ValueError(f"transform(st) exists only for a tube or a sphere, this alignment is {self.domain!r}")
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
        elif self.domain == "sphere":
            what = f"rotation by {self.shift:.1f} deg" + (" with a reflection" if self.reflected else "")
            what += " (a mirror image)" if self.mirror_3d else ""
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
            "rotation": None if self.rotation is None else [list(r) for r in self.rotation],
            "mirror_3d": self.mirror_3d, "describe": self.describe(),
        }


def transform_words(domain: str, transform) -> str:
    """A candidate transform `(shift, reflected, swapped)` in words, e.g. "s shifted by 0.5508,
    s reflected, loops swapped" (tube), "boundary offset 0.2500, reversed" (disk) or "rotation by
    180.0 degrees, with a reflection" (sphere)."""
    if transform is None:
        return "none"
    shift, reflected, swapped = transform
    if domain == "tube":
        words = [f"s shifted by {float(shift):.4f}"]
        words += ["s reflected (s -> -s)"] if reflected else ["s not reflected"]
        words += ["loops swapped (t -> 1 - t)"] if swapped else ["loops not swapped"]
    elif domain == "sphere":
        words = [f"rotation by {float(shift):.1f} degrees"]
        words += ["with a reflection"] if reflected else ["without a reflection"]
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
