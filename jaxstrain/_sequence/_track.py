"""`track`: every frame of a sequence of surfaces in correspondence with a reference frame."""

from __future__ import annotations

import contextlib
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .._mesh import transfer_correspondence
from .._pairing import relax
from .._relax import RESULTS
from .._strain import mesh_strain
from .._util.arrays import device_array
from ._dask import check_client, run_tasks
from ._frames import as_frames
from ._maps import (
    VertexMap,
    blend_points,
    leg_order,
    median_distance,
    miss,
    positions,
    relax_leg,
    reparameterise,
    reverse_leg_order,
    same_parameters,
    shares_uv,
)
from ._types import Track

METHODS = ("direct", "direct-warm", "frame-to-frame", "blend")
UNCONVERGED = r"track: \d+ of \d+ frames did not converge"  # the warning's start (a regex)


def track(
    surfaces,
    times=None,
    *,
    reference: int = 0,
    periodic: bool = False,
    method: str = "direct",
    period: float | None = None,
    drift: bool = False,
    progress: bool = False,
    client=None,
    **relax_options,
) -> Track:
    """Put every frame of a sequence of surfaces in correspondence with a reference frame.

    **Arguments:**

    - `surfaces`: T >= 2 frames, each a `MeshSurface` or a `(V, F)` pair (e.g. `read_mesh`'s).
      Pairs with the reference's faces are frames of one template: they become
      `reference.with_input_vertices(V)` (the same uv, so relaxation starts from the template's
      vertex i <-> vertex i and needs no alignment); other frames (other meshings, vertex orders,
      placements) get their own `MeshSurface` and are aligned as pairs are by `relax`.
    - `times` (T,): strictly increasing frame times (default `0, 1, ..., T-1`).
    - `reference`: the reference frame's index (e.g. end-diastole).
    - `periodic`: the sequence is a cycle (a heart beat): frame T-1 is followed by frame 0.
    - `method`:
      - `"direct"` (default): relax `reference -> k` for every frame k.
      - `"direct-warm"`: relax `reference -> k` for every frame, each started from its
        neighbour's map instead of the identity (out from the reference both ways; a cycle is
        split at half the period): the reference mesh moved to where the neighbour's map puts its
        vertices on frame k is the deformed surface of the relaxation, and the relaxed points are
        carried back to frame k through it. Only for frames of the neighbour's template (the
        same faces and uv); other frames start from the identity as in `"direct"`.
      - `"frame-to-frame"`: relax `k -> k+1` (around the cycle from the reference, or out from
        it both ways) and compose: the reference vertices' parameter points are carried leg by leg.
      - `"blend"` (periodic only): compose frame-to-frame legs both ways around the cycle,
        forward `r -> r+1 -> ...` and backward `r -> r-1 -> ...`, and blend the two parameter
        points of each reference vertex at frame k with weights `1 - w_k` (forward) and `w_k`
        (backward), `w_k = (t_k - t_r) / period` wrapped into [0, 1): each frame is dominated by
        the shorter composition, and the trajectories return to the reference at the end of the
        cycle. Twice the legs of `"frame-to-frame"`; `Track.results[k]` is the pair
        `(forward, backward)` of relaxations arriving at k.
    - `period`: the cycle's length in the unit of `times` (periodic only). Default: T with frame
      numbers; with `times`, `t[-1] - t[0]` plus the smallest spacing (frame 0 repeats one
      spacing after the last frame).
    - `drift`: also run what is needed of `"direct"` and `"frame-to-frame"` (not periodic), and
      report `Track.drift`, the per-frame median distance between the composed frame-to-frame
      positions and the direct ones.
    - `progress`: a tqdm bar over the frames.
    - `client`: a `dask.distributed.Client`: the independent relaxations become tasks on its
      workers, in this process's precision: `"direct"` one task per frame, `"blend"` one per way
      around the cycle (the closing leg runs here). The other methods are one chain of legs and
      refuse a client. The result is the same as without one.
    - `relax_options`: passed to every `relax` (`grid`, `levels`, `tol`, `max_iterations`, ...);
      `throw` is always False (each frame's outcome is in `Track.converged` / `Track.result`;
      the frames that did not converge are named in one `UserWarning`).

    **Closure** (periodic): the reference vertices follow the frame-to-frame maps once around the
    cycle, `r -> r+1 -> ... -> r-1 -> r`, and `Track.closure` is the median distance (surface
    units) at which they land from where they started on the reference. The last leg
    `r-1 -> r` is always a relaxation of its own, from where the method put the points on frame
    r-1. Frame-to-frame: every leg is relaxed. Direct: the legs up to frame r-1 are the direct
    maps' own, `m_{k->k+1} = m_{r->k+1} o m_{r->k}^{-1}` (the reference vertices go from where
    `r -> k` put them to where `r -> k+1` puts them), and those telescope, so the closure of a
    direct track measures how far the direct map `r -> r-1` and an independent relaxation back
    `r-1 -> r` disagree: the inverse consistency of the correspondence.

    **Which default:** `"direct"`, from the shipped LV cycle (22 frames of one template,
    periodic, float32, 2-core CPU; docs/sequences.md): the per-frame median distance from the
    template's correspondence is at most 1.75 mm with direct maps (4 frames above 1.5 mm),
    1.74 mm blended (5 frames), 3.24 mm composed frame to frame and 3.48 mm warm-started (the
    start from the neighbour's map carries its error along, where the identity is the template's
    correspondence); the closure 0.03 mm against 0.13 mm blended and 3.0 mm composed.
    `"blend"` gives the smoothest trajectories (`Track.smoothness` 1.78 mm against 2.05 mm
    direct) for 1.6x the iterations.

    **Returns:** a `Track`.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    check_client(client, method)
    relax_options.pop("throw", None)
    start = time.perf_counter()
    frames, V_ref, F_ref = as_frames(surfaces, reference)
    n = len(frames)
    times, period = _times(times, n, periodic, period)
    if method == "blend" and not periodic:
        raise ValueError("method 'blend' blends the compositions both ways around a cycle: it needs periodic=True")
    if method == "blend":
        xyz, info, back = _blend(frames, reference, relax_options, progress, times, period, client)
    elif method == "frame-to-frame":
        xyz, info, back = _frame_to_frame(frames, reference, periodic, relax_options, progress)
    else:
        warm = _warm_order(n, reference, periodic, times, period) if method == "direct-warm" else None
        xyz, info, back = _direct(frames, reference, periodic, relax_options, progress, warm, client)
    closure = (None, None) if back is None else miss(back[0], V_ref)
    drift_curve = None
    if drift:
        composed = xyz if method == "frame-to-frame" else _frame_to_frame(frames, reference, False, relax_options,
                                                                          progress)[0]
        direct = xyz if method == "direct" else _direct(frames, reference, False, relax_options, progress)[0]
        drift_curve = median_distance(composed, direct)
    xyz[reference] = V_ref
    _warn_unconverged(info, reference)
    strain = _strain(V_ref, xyz, F_ref)
    return Track(
        vertex_xyz=xyz, strain=strain, reference_V=V_ref, reference_F=np.asarray(F_ref, np.int64),
        face_areas=_areas(V_ref, F_ref), times=times, period=period, periodic=bool(periodic),
        reference=int(reference), method=method, converged=info["converged"], result=info["result"],
        iterations=info["iterations"], results=tuple(info["results"]), closure=closure[0],
        closure_max=closure[1], closure_result=None if back is None else back[1], drift=drift_curve,
        seconds=time.perf_counter() - start,
    )


def _warn_unconverged(info, reference):
    """One warning naming the frames whose relaxation did not converge (result 1, 2, 3 or 5),
    with what happened: their positions are kept, but a user looping over frames should know."""
    failed = [k for k in range(len(info["converged"])) if k != reference and not info["converged"][k]]
    if failed:
        words = "; ".join(f"frame {k}: {RESULTS(int(info['result'][k])).message}" for k in failed)
        warnings.warn(
            f"track: {len(failed)} of {len(info['converged']) - 1} frames did not converge ({words}); "
            "their positions are the relaxation's returned maps (Track.converged, Track.result)",
            UserWarning, stacklevel=3,
        )


@contextlib.contextmanager
def _progress(total, progress):
    """A tqdm bar over `total` relaxations (None without `progress`), closed at the end."""
    if not progress:
        yield None
        return
    from tqdm.auto import tqdm

    with tqdm(total=total, desc="track", unit="frame") as bar:
        yield bar


def _outputs(frames, r):
    """`(reference, T, positions (T, #V_in, 3), outcomes)`: the reference's own row filled in."""
    ref, n = frames[r], len(frames)
    xyz = np.full((n, ref.repair.n_vertices_in, 3), np.nan)
    xyz[r] = positions(ref, ref, ref.uv)
    info = dict(converged=np.ones(n, bool), result=np.zeros(n, np.int64), iterations=np.zeros(n, np.int64),
                results=[None] * n)
    return ref, n, xyz, info


def _note(info, k, result):
    info["converged"][k] = bool(result.converged)
    info["result"][k] = int(result.result)
    info["iterations"][k] = int(np.sum(result.iterations))
    info["results"][k] = result


def _direct(frames, r, periodic, options, progress, warm=None, client=None):
    """Relax `r -> k` for every frame (with `client` as Dask tasks); the closing leg `r-1 -> r`
    from the direct map's points. `warm`: `(k, neighbour)` in the order to relax them, each
    frame's relaxation started from the neighbour's map (`_warm_leg`)."""
    ref, n, xyz, info = _outputs(frames, r)
    points, surfaces = [None] * n, [None] * n
    points[r], surfaces[r] = ref.uv, ref
    order = [(k, r) for k in range(n) if k != r] if warm is None else warm
    with _progress(n - 1 + bool(periodic), progress) as bar:
        if warm is None:  # independent frames: here, or one Dask task each
            legs = run_tasks(relax_leg, [(ref, frames[k], ref.uv, options) for k, _ in order], client, bar)
        for i, (k, nb) in enumerate(order):
            if warm is None:
                result, points[k], surfaces[k] = legs[i]
            elif nb != r and shares_uv(surfaces[nb], frames[k]):
                result, points[k], surfaces[k] = _warm_leg(ref, frames[k], points[nb], options)
            else:
                result, points[k], surfaces[k] = relax_leg(ref, frames[k], ref.uv, options)
            _note(info, k, result)
            xyz[k] = positions(ref, surfaces[k], points[k])
            if warm is not None:
                _tick(bar)
        back = _close(frames, r, points[(r - 1) % n], options, bar) if periodic else None
    return xyz, info, back


def _warm_leg(ref, frame, start_points, options):
    """`ref -> frame` started from a neighbouring frame's map instead of the identity: the
    reference mesh moved to where that map puts its vertices on `frame` (parameters
    `start_points` of `frame`, a frame of the neighbour's template) is the deformed surface, so
    the relaxation's identity is the neighbour's map; the relaxed points on it are then carried
    back to `frame`'s parameters through the start (each point's face and barycentric
    coordinates, applied to `start_points`)."""
    # every mesh vertex (the caps' too, where a point on a cap stays on it)
    corr = transfer_correspondence(ref, frame, VertexMap(jnp.asarray(start_points)).map, numbering="mesh")
    start = ref.with_vertices(np.asarray(corr.xyz, np.float64))
    result = relax(ref, start, throw=False, **options)
    on_start = result.map(ref.uv)
    carried = reparameterise(ref, start, start_points, on_start, bool(frame.periodic_s))
    return result, jnp.asarray(carried, dtype=jnp.asarray(start_points).dtype), frame


def _warm_order(n, r, periodic, times, period):
    """`(k, neighbour)` pairs, out from the reference both ways: each frame warm-started from
    its neighbour toward the reference (a cycle split at half the period after it)."""
    if not periodic:
        return [(k, k - 1) for k in range(r + 1, n)] + [(k, k + 1) for k in range(r - 1, -1, -1)]
    phase = ((np.asarray(times) - times[r]) % period) / period
    ahead = [(r + i) % n for i in range(1, n) if phase[(r + i) % n] <= 0.5]
    behind = [(r - i) % n for i in range(1, n) if phase[(r - i) % n] > 0.5]
    return [(k, (k - 1) % n) for k in ahead] + [(k, (k + 1) % n) for k in behind]


def _frame_to_frame(frames, r, periodic, options, progress):
    """Relax each leg `k -> k+1` (`leg_order`) and carry the reference vertices' points along."""
    ref, n, xyz, info = _outputs(frames, r)
    legs = leg_order(n, r, periodic)
    with _progress(len(legs) + bool(periodic), progress) as bar:
        points, surfaces, results = _compose(frames, r, legs, options, bar)
        for _, b in legs:
            _note(info, b, results[b])
            xyz[b] = positions(ref, surfaces[b], points[b])
        back = None
        if periodic:
            last = (r - 1) % n
            back = _close({last: surfaces[last], r: ref}, r, points[last], options, bar, last)
    return xyz, info, back


def _compose(frames, r, legs, options, bar=None):
    """The reference's parameter points carried along the legs `(a, b)` from frame `r`, each leg
    relaxed: `(points, surfaces, results)`, dicts by frame."""
    points, surfaces, results = {r: frames[r].uv}, {r: frames[r]}, {}
    for a, b in legs:
        results[b], points[b], surfaces[b] = relax_leg(surfaces[a], frames[b], points[a], options)
        _tick(bar)
    return points, surfaces, results


def _blend(frames, r, options, progress, times, period, client=None):
    """Forward `r -> r+1 -> ...` and backward `r -> r-1 -> ...` compositions around the cycle,
    blended at frame k with weights `1 - w_k` and `w_k`, `w_k` the phase of frame k after the
    reference (`(t_k - t_r) / period`, wrapped): near the reference on either side the short
    composition dominates, and the blended trajectory returns to the reference at the end of the
    cycle (as UK Biobank's cardiac pipeline, MIRTK, blends its registrations)."""
    ref, n, xyz, info = _outputs(frames, r)
    ways = (leg_order(n, r, True), reverse_leg_order(n, r))  # forward, backward
    with _progress(2 * (n - 1) + 1, progress) as bar:
        if client is None:
            done = [_compose(frames, r, legs, options, bar) for legs in ways]
        else:  # one Dask task per way, the bar advanced as each finishes
            done = run_tasks(_compose, [(frames, r, legs, options) for legs in ways], client, bar,
                             [len(legs) for legs in ways])
        (pf, sf, rf), (pb, sb, rb) = done
        blended = {}
        for k in range(n):
            if k == r:
                continue
            w = ((times[k] - times[r]) % period) / period
            tube = bool(sf[k].periodic_s)
            back_points = (pb[k] if same_parameters(sb[k], sf[k])
                           else reparameterise(ref, sb[k], sf[k].uv, pb[k], tube))
            mixed = blend_points(pf[k], back_points, w, tube)
            blended[k] = jnp.asarray(mixed, dtype=jnp.asarray(pf[k]).dtype)
            xyz[k] = positions(ref, sf[k], blended[k])
            _note_pair(info, k, rf[k], rb[k])
        last = (r - 1) % n
        back = _close({last: sf[last], r: ref}, r, blended[last], options, bar, last)
    return xyz, info, back


def _note_pair(info, k, forward, backward):
    """Frame k of a blend: converged where both legs arriving at k did; the code of the first
    that did not (else the forward leg's); the iterations of both."""
    _note(info, k, forward)
    info["converged"][k] = bool(forward.converged) and bool(backward.converged)
    if bool(forward.converged) and not bool(backward.converged):
        info["result"][k] = int(backward.result)
    info["iterations"][k] += int(np.sum(backward.iterations))
    info["results"][k] = (forward, backward)


def _close(frames, r, points, options, bar, last=None):
    """The closing leg `r-1 -> r`: `(positions on the reference, result code)`."""
    last = (r - 1) % len(frames) if last is None else last
    ref = frames[r]
    result, back, surface = relax_leg(frames[last], ref, points, options)
    _tick(bar)
    return positions(ref, surface, back), int(result.result)


def _tick(bar):
    if bar is not None:
        bar.update(1)


def _times(times, n, periodic, period):
    if times is None:
        t = np.arange(n, dtype=np.float64)
    else:
        t = np.asarray(times, np.float64)
        if t.shape != (n,):
            raise ValueError(f"times must have one entry per frame ({n},), got {t.shape}")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError(f"times must be finite and strictly increasing, got {t}")
    if not periodic:
        return t, None
    if period is None:
        period = float(n) if times is None else float(t[-1] - t[0] + np.min(np.diff(t)))
    if not float(period) > t[-1] - t[0]:
        raise ValueError(f"period {period} must exceed the span of the times, {t[-1] - t[0]}")
    return t, float(period)


def _areas(V, F):
    F = np.asarray(F)
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)


def _strain(V_ref, xyz, F):
    """The exact per-face strain of every frame (T, #F); NaN for a frame whose tracked mesh has a
    zero-area face (warned)."""
    used = np.zeros(len(V_ref), bool)
    used[np.asarray(F).ravel()] = True
    fields, rounding = [], []
    for k, X in enumerate(xyz):
        X = np.where(used[:, None], X, V_ref)  # input vertices in no face: any finite value
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                fields.append(mesh_strain(V_ref, X, F))
            except ValueError as err:
                warnings.warn(f"track: frame {k}: no strain ({err}); NaN", UserWarning, stacklevel=3)
                fields.append(None)
        for w in caught:  # the float32 rounding note once for the whole sequence, not per frame
            (rounding.append(k) if "represented" in str(w.message) else warnings.warn_explicit(
                w.message, w.category, w.filename, w.lineno))
    if rounding:
        warnings.warn(
            f"track: float32 rounding of the tracked positions gives per-face strain errors of about "
            f"1e-3 on the shortest edges in {len(rounding)} of {len(xyz)} frames; compute in float64 "
            "(jax.config.update('jax_enable_x64', True); --float64 on the command line) for more",
            UserWarning, stacklevel=3,
        )
    like = next(f for f in fields if f is not None)
    nan = jax.tree.map(lambda a: jnp.full_like(a, jnp.nan), like)
    fields = [nan if f is None else f for f in fields]
    # stacked on the host: an eager jnp.stack compiles once per frame count and field shape
    return jax.tree.map(lambda *a: device_array(np.stack([np.asarray(x) for x in a])), *fields)
