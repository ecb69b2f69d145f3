"""`Track`: a sequence of frames in correspondence with a reference frame, and its curves."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._strain import StrainField, area_mean, peak, region_means, strain_rate
from ._smooth import rms_second_difference, second_differences

CURVE_NAMES = ("E1", "E2", "J")
AXIS_NAMES = ("E_ll", "E_cc", "E_lc")


@dataclasses.dataclass(frozen=True, eq=False)
class Track:
    """Every frame of a sequence put in correspondence with a reference frame (`track`).

    **Fields:**

    - `vertex_xyz` (T, #V_ref, 3), float64: where each vertex of the reference (in its input
      numbering) lies in frame k, in frame k's own placement (NaN for input vertices in no face).
      Row `reference` is the reference's own vertices.
    - `strain`: a `StrainField` of batch shape (T, #F_ref): the exact per-face strain of the
      reference mesh mapped by the correspondence, `mesh_strain(reference_V, vertex_xyz[k],
      reference_F)` (frame `reference`: zero strain).
    - `reference_V` (#V_ref, 3), `reference_F` (#F_ref, 3), `face_areas` (#F_ref,): the
      reference mesh and its face areas (the weights of every mean).
    - `times` (T,), `period` (the cycle's length in the unit of `times`, or `None`),
      `periodic`, `reference` (the reference frame's index), `method`.
    - `converged` (T,) bool, `result` (T,) int (`RESULTS` codes), `iterations` (T,) int: of the
      relaxation that gave each frame (the direct `reference -> k`, or the frame-to-frame leg
      arriving at k; for `"blend"` both legs arriving at k: converged where both did, the code
      of the one that did not, their iterations summed); the reference frame is not relaxed
      (code 0, 0 iterations).
    - `results`: per frame the `RelaxResult` (`None` for the reference frame; for `"blend"` the
      pair `(forward, backward)`).
    - `closure`, `closure_max`: for a periodic sequence, the median and max distance (surface
      units) by which the reference vertices miss themselves after following the frame-to-frame
      maps once around the cycle (see `track`); `None` if not periodic. `closure_result`: the
      closing leg's result code.
    - `drift` (T,): the median distance between the composed frame-to-frame and the direct
      positions at each frame (`track(drift=True)`), else `None`.
    - `seconds`: the wall time of the whole track.

    **Smoothness in time:** `smoothness` (a number, surface units), `second_differences()`
    (T, #V_ref) and `vertex_rms_second_difference()` (#V_ref,), from `vertex_xyz` and `times`.
    """

    vertex_xyz: Float[np.ndarray, "T nv 3"]
    strain: StrainField
    reference_V: Float[np.ndarray, "nv 3"]
    reference_F: Int[np.ndarray, "nf 3"]
    face_areas: Float[np.ndarray, " nf"]
    times: Float[np.ndarray, " T"]
    period: float | None
    periodic: bool
    reference: int
    method: str
    converged: Bool[np.ndarray, " T"]
    result: Int[np.ndarray, " T"]
    iterations: Int[np.ndarray, " T"]
    results: tuple
    closure: float | None = None
    closure_max: float | None = None
    closure_result: int | None = None
    drift: Float[np.ndarray, " T"] | None = None
    seconds: float = 0.0

    @property
    def n_frames(self) -> int:
        """T, the number of frames."""
        return int(self.vertex_xyz.shape[0])

    @property
    def smoothness(self) -> float:
        """Temporal smoothness of the trajectories (smaller is smoother): the median over the
        reference vertices of the root mean square over frames of each vertex's second difference
        in time (`second_differences`), in surface units. A cycle wraps around; otherwise the
        first and last frames have none."""
        rms = self.vertex_rms_second_difference()
        rms = rms[np.isfinite(rms)]
        return float(np.median(rms)) if rms.size else float("nan")

    def second_differences(self) -> np.ndarray:
        """(T, #V_ref) length of the second difference in time of each reference vertex's
        tracked position, in surface units: the second divided difference over `times` times the
        squared median frame spacing (on evenly spaced frames `|x_{k-1} - 2 x_k + x_{k+1}|`)."""
        return second_differences(self.vertex_xyz, self.times, self.periodic, self.period)

    def vertex_rms_second_difference(self) -> np.ndarray:
        """(#V_ref,) per reference vertex the RMS over frames of `second_differences`."""
        return rms_second_difference(self.vertex_xyz, self.times, self.periodic, self.period)

    @property
    def all_converged(self) -> bool:
        """Whether every frame's relaxation converged."""
        return bool(np.all(self.converged))

    def axis_strain(self, axis):
        """`StrainField.axis_components` of every frame's per-face strain relative to `axis`
        (e.g. apex to base): an `AxisStrain` of batch shape (T, #F_ref)."""
        return self.strain.axis_components(jnp.asarray(axis, dtype=self.strain.E1.dtype))

    def curves(self, axis=None, labels=None, num_regions: int | None = None) -> dict[str, Array]:
        """Per-frame area-weighted means of the strain over the reference's faces.

        **Arguments:**

        - `axis` (3,): adds the longitudinal / circumferential / shear Green components `E_ll`,
          `E_cc`, `E_lc` relative to it (NaN faces, normal to the axis, left out).
        - `labels`: per-face (#F_ref,) or per-vertex (#V_ref,) integer regions (e.g. segments 0..16;
          -1: none). A face takes its vertices' label where two or three agree, else its first
          vertex's.
        - `num_regions`: as `region_means`.

        **Returns:** a dict of (T,) curves `E1`, `E2`, `J` (and `E_ll`, `E_cc`, `E_lc` with `axis`);
        with `labels` also `<name>_regions` (T, regions) for each.
        """
        values = {name: getattr(self.strain, name) for name in CURVE_NAMES}
        if axis is not None:
            comps = self.axis_strain(axis)
            values.update({name: getattr(comps, name) for name in AXIS_NAMES})
        w = jnp.asarray(self.face_areas, dtype=self.strain.E1.dtype)
        out = {name: area_mean(v, w) for name, v in values.items()}
        if labels is not None:
            face_labels = self.face_labels(labels)
            for name, v in values.items():
                out[f"{name}_regions"] = region_means(v, w, face_labels, num_regions)
        return out

    def face_labels(self, labels) -> np.ndarray:
        """Per-face labels from per-face or per-vertex ones (see `curves`)."""
        labels = np.asarray(labels)
        if labels.ndim != 1 or not np.issubdtype(labels.dtype, np.integer):
            raise ValueError(f"labels must be a 1D integer array, got {labels.dtype} {labels.shape}")
        F = self.reference_F
        if labels.shape[0] == F.shape[0]:
            return labels
        if labels.shape[0] != self.reference_V.shape[0]:
            raise ValueError(
                f"labels must have one entry per face ({F.shape[0]}) or per vertex "
                f"({self.reference_V.shape[0]}) of the reference, got {labels.shape[0]}"
            )
        a, b, c = labels[F[:, 0]], labels[F[:, 1]], labels[F[:, 2]]
        return np.where((b == c) & (a != b), b, a)

    def peak(self, curve, kind: str = "max"):
        """`(value, time to peak)` of a curve (T, ...) over the frames: `jaxstrain.peak` with this
        track's times, the time measured from the reference frame's."""
        value, time = peak(curve, self.times, kind=kind)
        return value, time - self.times[self.reference]

    def rate(self, curve):
        """`jaxstrain.strain_rate` of a curve (T, ...) over this track's times (periodic wraps
        around with `period`), in 1 / (unit of `times`)."""
        return strain_rate(curve, self.times, periodic=self.periodic, period=self.period if self.periodic else None)
