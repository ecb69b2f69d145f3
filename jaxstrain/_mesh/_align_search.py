"""The search behind `align`: scan every candidate transform, refine the best, find the runner-up;
with landmarks, fit the transform to them instead."""

from __future__ import annotations

import numpy as np

from ._align_score import TUBE_CLASSES, DiskScorer, TubeScorer, circ, mesh_arrays
from ._landmarks import Landmarks, interp_uv

# Relative gap (runner_up - best) / runner_up below which the alignment is reported ambiguous.
# Measured with "procrustes": the correct alignment won by a gap of 0.26-0.62 on LV tube pairs
# (000 -> 004..020), 0.04-0.25 on LV wall patches (disks), 0.06-0.07 on an asymmetric cylinder;
# exactly symmetric shapes (a circular cylinder) gave gaps <= 1e-4 (sampling noise). 0.02 sits
# 200x above the noise and 2x below the smallest real gap.
AMBIGUOUS_GAP = 0.02
# Two shifts (tube) or boundary offsets (disk) closer than this (circular, in [0, 1)) are the same
# candidate for the runner-up: the runner-up is another discrete class, or a local minimum of
# the score at least this far from the best.
FAR_SHIFT = 0.125
# Landmarks: the largest distance in D (units of the unit square) that a landmark may be from
# its partner after the transform. Measured: true vertex correspondences of LV frame pairs (one
# frame re-meshed) are up to 0.16-0.18 apart in D after the best alignment on the tube (median
# 0.05; the two harmonic maps differ), up to 0.10-0.13 on a wall patch; 0.25 leaves a margin
# over that and still refuses a landmark on the wrong side (0.3-0.5 away).
LANDMARK_TOL = 0.25
# The deformed mesh's own uv is kept (no new uv) when it scores within `rel * score + abs` of
# the best candidate: the identity is then as good by the criterion, and uv the user gave (e.g.
# material coordinates) stay exact. Measured on an analytic cylinder pair with material uv
# (score 0.15): an s shift of 0.002 turns raised the score by 8e-5, 0.01 turns by 1e-3; two
# triangulations of one circular cylinder with material uv scored 0.0058 as given against 0.0056
# for the best (sampling noise, 2e-4).
KEEP_OWN_UV = (1e-3, 3e-4)
# With landmarks, the transform fitted to them is polished by the criterion within this distance
# (turns of s, or of the boundary) where that is clearly better (more than the KEEP_OWN_UV
# margin) and still fits every landmark: landmarks choose the candidate, the surfaces fix it
# precisely. Measured on the analytic cylinder with 3 true vertex pairs (nearest vertices): the
# landmark fit alone was 0.012 turns off the criterion's minimum (about 2 mm).
LANDMARK_POLISH = 1.0 / 16


def _local_minima(curve):
    """Indices of the circular local minima of a 1D score curve."""
    return np.flatnonzero((curve <= np.roll(curve, 1)) & (curve <= np.roll(curve, -1)))


def _runner_up(curves, shifts, best_class, best_shift):
    """Best genuinely different candidate: another class's minimum, or a same-class local minimum
    at least `FAR_SHIFT` from the best. `curves` (n_class, n_shift). **Returns:** (score, class,
    shift), class -1 when there is none."""
    out = (np.inf, -1, 0.0)
    for c, curve in enumerate(curves):
        if c != best_class:
            i = int(np.argmin(curve))
        else:
            mins = _local_minima(curve)
            far = mins[np.abs(circ(shifts[mins] - best_shift)) >= FAR_SHIFT]
            if not far.size:
                continue
            i = int(far[np.argmin(curve[far])])
        if curve[i] < out[0]:
            out = (float(curve[i]), c, float(shifts[i]))
    return out


def _parabola(ym, y0, yp):
    """Offset in (-1, 1) steps of the vertex of the parabola through (-1, ym), (0, y0), (1, yp)."""
    den = ym - 2 * y0 + yp
    if not np.isfinite(den) or den <= 0:
        return 0.0
    return float(np.clip(0.5 * (ym - yp) / den, -1.0, 1.0))


def _refine(objective, x0, step):
    """Minimise a 1D objective (vectorised over candidates) near `x0`: 17 evaluations over
    +-`step`, then the parabola through the best three. **Returns:** `(x, value)`."""
    local = x0 + step * np.linspace(-1, 1, 17)
    sl = objective(local)
    j = int(np.clip(np.argmin(sl), 1, 15))
    x = float(local[j] + (step / 8) * _parabola(sl[j - 1], sl[j], sl[j + 1]))
    val = float(objective(np.array([x]))[0])
    if val > sl.min():
        x, val = float(local[int(np.argmin(sl))]), float(sl.min())
    return float(np.mod(x, 1.0)), val


def _ambiguous(score, runner_up):
    return bool(np.isfinite(runner_up) and (runner_up - score) < AMBIGUOUS_GAP * runner_up)


def _landmark_error(best, tol):
    return ValueError(
        f"the landmarks contradict every candidate alignment: {best}, more than the tolerance "
        f"{tol} (in D); check that the pairs correspond, that the landmark order is right and "
        "that both meshes have the same orientation"
    )


def _fields(shift, refl, swap, score, runner_up, runner, ambiguous, lm, lm_max, kept=False):
    return dict(
        shift=float(np.mod(shift, 1.0)), reflected=bool(refl), swapped=bool(swap), score=float(score),
        runner_up=float(runner_up), runner_up_transform=runner, ambiguous=bool(ambiguous),
        n_landmarks=0 if lm is None else len(lm), landmark_max=float(lm_max), kept=bool(kept),
    )


def _polish(objective, x0, score0, fits):
    """The criterion's minimum within +-`LANDMARK_POLISH` of the landmark fit `x0` where it is
    clearly better and `fits(x)` (every landmark within `LANDMARK_TOL`), else `x0`.
    **Returns:** `(x, score)`."""
    xs = x0 + LANDMARK_POLISH * np.linspace(-1, 1, 33)
    x, val = _refine(objective, xs[int(np.argmin(objective(xs)))], LANDMARK_POLISH / 16)
    if not _keep(score0, val) and fits(x):
        return x, val
    return float(np.mod(x0, 1.0)), score0


def _keep(own, score):
    rel, tol = KEEP_OWN_UV
    return bool(np.isfinite(own) and own <= score * (1.0 + rel) + tol)


# ---------------------------------------------------------------------------------------------
# tube


def _tube_points(lm: Landmarks, uv_def, refl, swap):
    """`(q (k, 2), s (k,), t (k,))`: the landmarks' deformed parameters and their reference
    parameters under one tube class (before the shift)."""
    q = interp_uv(uv_def, lm.def_vertices, lm.def_bary, True)
    p = lm.st_ref
    return q, -p[:, 0] if refl else p[:, 0], 1.0 - p[:, 1] if swap else p[:, 1]


def _tube_mismatch(lm: Landmarks, uv_def, refl, swap, shift):
    """Each landmark's distance in D from its partner (k,) under one tube transform."""
    q, ps, pt = _tube_points(lm, uv_def, refl, swap)
    return np.hypot(circ(ps + shift - q[:, 0]), pt - q[:, 1])


def _tube_landmark_fit(lm: Landmarks, uv_def, refl, swap):
    """Best shift for a tube class from the landmarks (circular mean) and each landmark's
    mismatch in D. **Returns:** `(shift, mismatch (k,))`."""
    q, ps, _ = _tube_points(lm, uv_def, refl, swap)
    ang = 2 * np.pi * (q[:, 0] - ps)
    shift = float(np.mod(np.angle(np.exp(1j * ang).sum()) / (2 * np.pi), 1.0))
    return shift, _tube_mismatch(lm, uv_def, refl, swap, shift)


def align_tube(reference, deformed, lm: Landmarks | None, criterion):
    """**Returns:** `(uv of the aligned deformed mesh, Alignment fields)`."""
    sc = TubeScorer(reference, deformed)
    _, _, uv = mesh_arrays(deformed)
    lm_max = float("nan")
    if lm is None:
        curves = sc.scan(criterion)
        c, i = np.unravel_index(int(np.argmin(curves)), curves.shape)
        refl, swap = TUBE_CLASSES[c]
        objective = lambda xs: sc.evaluate([(x, refl, swap) for x in xs], criterion)  # noqa: E731
        shift, score = _refine(objective, sc.shifts[i], 1.0 / sc.nf)
        r_score, r_class, r_shift = _runner_up(curves, sc.shifts, c, shift)
        runner = (r_shift, *TUBE_CLASSES[r_class]) if r_class >= 0 else None
        ambiguous = r_class >= 0 and _ambiguous(score, r_score)
        own = float(sc.evaluate([(0.0, False, False)], criterion)[0])
        if _keep(own, score):
            ambiguous = r_class >= 0 and _ambiguous(own, r_score)
            fields = _fields(0.0, False, False, own, r_score, runner, ambiguous, lm, lm_max, kept=True)
            return uv, dict(domain="tube", **fields)
    else:
        fits = [_tube_landmark_fit(lm, uv, r, s) for r, s in TUBE_CLASSES]
        worst = [float(d.max()) for _, d in fits]
        ok = [k for k in range(4) if worst[k] <= LANDMARK_TOL]
        if not ok:
            k = int(np.argmin(worst))
            d, (r, s) = fits[k][1], TUBE_CLASSES[k]
            j = int(np.argmax(d))
            raise _landmark_error(
                f"the best fit (s shift {fits[k][0]:.3f}{', s reflected' if r else ''}"
                f"{', loops swapped' if s else ''}) leaves landmark {j} {d[j]:.3f} from its partner",
                LANDMARK_TOL,
            )
        trans = [(fits[k][0], *TUBE_CLASSES[k]) for k in range(4)]
        scores = sc.evaluate(trans, criterion)
        best = min(ok, key=lambda k: scores[k])
        shift, refl, swap = trans[best]
        objective = lambda xs: sc.evaluate([(x, refl, swap) for x in xs], criterion)  # noqa: E731
        mismatch = lambda x: _tube_mismatch(lm, uv, refl, swap, x)  # noqa: E731
        shift, score = _polish(objective, shift, float(scores[best]), lambda x: mismatch(x).max() <= LANDMARK_TOL)
        worst[best] = float(mismatch(shift).max())
        # the runner-up: another class that fits the landmarks, else the best of the others
        others = [k for k in ok if k != best] or [k for k in range(4) if k != best]
        second = min(others, key=lambda k: scores[k])
        r_score, runner = float(scores[second]), trans[second]
        ambiguous = second in ok and _ambiguous(score, r_score)
        lm_max = worst[best]
    # aligned(st) = deformed(T(st)):  uv' = T^{-1}(uv)
    s_new = np.mod(uv[:, 0] - shift, 1.0)
    if refl:
        s_new = np.mod(-s_new, 1.0)
    t_new = 1.0 - uv[:, 1] if swap else uv[:, 1]
    fields = _fields(shift, refl, swap, score, r_score, runner, ambiguous, lm, lm_max)
    return np.stack([s_new, t_new], 1), dict(domain="tube", **fields)


# ---------------------------------------------------------------------------------------------
# disk


def _disk_mismatch(sc: DiskScorer, lm: Landmarks, thetas, reflected):
    """Mismatch in D (C, k) of each landmark for candidate offsets."""
    uv = sc.uv(thetas, reflected)  # C, nv, 2
    q = np.einsum("kc,nkcd->nkd", lm.def_bary, uv[:, lm.def_vertices])
    return np.linalg.norm(q - lm.st_ref[None], axis=-1)


def _ear_safe(sc: DiskScorer, lm, criterion, uv, theta, refl, score, lm_max):
    """`(uv, theta, score, lm_max)`: the layout as given, or, where it lays a boundary ear (kept
    by `MeshSurface` at the deformed mesh's own corners) on a straight side of the square, which
    makes the ear a zero-area uv triangle, the corners snapped to boundary vertices with the ear
    tips among them (`DiskScorer.snapped`), if that layout keeps every landmark within
    `LANDMARK_TOL`."""
    tips = sc.ear_tips()
    if not tips.size:
        return uv, theta, score, lm_max
    tri = uv[sc.Fd]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    if not (area <= 1e-9 * np.median(area)).any():
        return uv, theta, score, lm_max
    uv2, th2 = sc.snapped(theta, refl, tips)
    if uv2 is None:
        return uv, theta, score, lm_max
    if lm is not None:
        q = np.einsum("kc,kcd->kd", lm.def_bary, uv2[0][lm.def_vertices])
        worst = float(np.linalg.norm(q - lm.st_ref, axis=-1).max())
        if worst > LANDMARK_TOL:
            return uv, theta, score, lm_max
        lm_max = worst
    return uv2[0], th2, float(sc.score_uv(uv2, criterion)[0]), lm_max


def _own_layout(sc: DiskScorer, uv):
    """`(offset, reversed)` of a disk's own uv: the arc fraction of the boundary vertex nearest
    the corner (0, 0) and whether the loop runs clockwise around the square."""
    b = uv[sc.loop]
    q = np.where(b[:, 1] <= 1e-9, b[:, 0], np.where(b[:, 0] >= 1 - 1e-9, 1 + b[:, 1],
                 np.where(b[:, 1] >= 1 - 1e-9, 3 - b[:, 0], 4 - b[:, 1]))) / 4.0
    forward = np.median(circ(np.roll(q, -1) - q)) > 0
    return float(sc.arc[int(np.argmin(np.abs(circ(q))))]), not forward


def _boundary_size(mesh) -> int:
    import igl

    return len(igl.boundary_loop(np.asarray(mesh.F, np.int64)))


def align_disk(reference, deformed, lm: Landmarks | None, criterion, n_scan=64):
    """**Returns:** `(uv of the aligned deformed mesh, Alignment fields)`."""
    sc = DiskScorer(reference, deformed)
    thetas = np.arange(n_scan) / n_scan
    step = 1.0 / n_scan
    lm_max = float("nan")
    if lm is None:
        curves = np.stack([sc.score(thetas, r, criterion, coarse=True) for r in (False, True)])
        c, i = np.unravel_index(int(np.argmin(curves)), curves.shape)
        refl = bool(c)
        theta, score = _refine(lambda th: sc.score(th, refl, criterion), thetas[i], step)
        r_score, r_class, r_theta = _runner_up(curves, thetas, c, theta)
        runner = (r_theta, bool(r_class), False) if r_class >= 0 else None
    else:
        fits = []
        for refl in (False, True):
            rms = lambda t, r=refl: np.sqrt((_disk_mismatch(sc, lm, t, r) ** 2).mean(1))  # noqa: E731
            th, _ = _refine(rms, thetas[int(np.argmin(rms(thetas)))], step)
            fits.append((th, refl, _disk_mismatch(sc, lm, np.array([th]), refl)[0]))
        worst = [float(f[2].max()) for f in fits]
        ok = [k for k in range(2) if worst[k] <= LANDMARK_TOL]
        if not ok:
            k = int(np.argmin(worst))
            th, refl, d = fits[k]
            j = int(np.argmax(d))
            raise _landmark_error(
                f"the best fit (boundary offset {th:.3f}{', reversed' if refl else ''}) leaves "
                f"landmark {j} {d[j]:.3f} from its partner",
                LANDMARK_TOL,
            )
        scores = [float(sc.score(np.array([fits[k][0]]), fits[k][1], criterion)[0]) for k in range(2)]
        best = min(ok, key=lambda k: scores[k])
        theta, refl, score = fits[best][0], fits[best][1], scores[best]
        mismatch = lambda x: _disk_mismatch(sc, lm, np.array([x]), refl)[0]  # noqa: E731
        theta, score = _polish(lambda th: sc.score(th, refl, criterion), theta, score,
                               lambda x: mismatch(x).max() <= LANDMARK_TOL)
        worst[best] = float(mismatch(theta).max())
        r_score, runner = scores[1 - best], (fits[1 - best][0], fits[1 - best][1], False)
        lm_max = worst[best]
    uv = sc.uv(np.array([theta]), refl)[0]
    uv, theta, score, lm_max = _ear_safe(sc, lm, criterion, uv, theta, refl, score, lm_max)
    if lm is None and _boundary_size(reference) == len(sc.loop):
        # The reference's own layout snaps the corners to boundary vertices; the same layout of
        # the deformed mesh (corners near theta) is one more candidate, which wins when both
        # meshes share the triangulation. Tried only when the boundaries have as many vertices:
        # otherwise snapping adds its own half-edge distortion (measured on a re-meshed LV patch:
        # 2.29 mm aligned error with it, 1.90 mm without).
        for v in np.argsort(np.abs(circ(sc.arc - theta)))[:8]:
            uv_snap, th_snap = sc.snapped(sc.arc[v], refl)
            if uv_snap is not None:
                s_snap = float(sc.score_uv(uv_snap, criterion)[0])
                if s_snap < score:
                    uv, theta, score = uv_snap[0], th_snap, s_snap
    if lm is None:
        ambiguous = runner is not None and _ambiguous(score, r_score)
        own_uv = np.asarray(deformed.uv, np.float64)
        own = float(sc.score_uv(own_uv[None], criterion)[0])
        if _keep(own, score):
            ambiguous = runner is not None and _ambiguous(own, r_score)
            theta, refl = _own_layout(sc, own_uv)
            fields = _fields(theta, refl, False, own, r_score, runner, ambiguous, lm, lm_max, kept=True)
            return own_uv, dict(domain="disk", **fields)
    else:
        ambiguous = (1 - best) in ok and _ambiguous(score, r_score)
    fields = _fields(theta, refl, False, score, r_score, runner, ambiguous, lm, lm_max)
    return uv, dict(domain="disk", **fields)
