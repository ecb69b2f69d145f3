"""The refinement behind `align_sphere`: a few candidate orthogonal maps of the sphere refined to
local minima of the Procrustes score, all in the same rounds, one batched evaluation of the
deformed surface per round (issue 26: the Nelder-Mead it replaced took ~115 sequential
evaluations per candidate, most of a re-meshed LV pair's 1.0-1.1 s warm alignment; now the
alignment takes 0.16-0.20 s, 2 shared cores at load ~1: the bench's `align_sphere` row; 0.19-0.25 s
before `SphereScorer.local`'s host work ran beside the device and its calls' keys were reused).

The model (`SphereScorer.local`): the deformed samples at `R exp(delta)` to first order, `B + G
delta`, in the Procrustes score exactly. It is maximised in closed form (`_model_steps`); being
first order in the samples with a large residual (the two spherical maps differ by more than a
rotation), its step falls short of the minimum by a steady factor near it, which the line's gain
learns (`_line_gain`).

Measured against the Nelder-Mead on 10 pairs (re-meshed capped LV frames, a capsule, an
ellipsoid, a chiral shape and its mirror image, a potato, landmarks): the same runner-ups,
ambiguity and mirror decisions; best scores equal within 5e-8 either way (the score's own bumps
at that level, in float64 too). On a degenerate pair (a sphere against an ellipsoid: every
rotation scores within 3e-4 of the best) which local minimum wins is luck: 3e-5 higher there.
"""

from __future__ import annotations

import numpy as np

from ._align_score import fit_distance
from ._sphere_search import SphereScorer, rotvec_exp

TRUST_START, TRUST_MAX = 0.12, 0.6  # radians: the first step (Nelder-Mead's simplex) and the most
STEP_TOL = 1e-5  # radians: a candidate stalls when its step or trust radius is below this
DECREASE_TOL = 1e-9  # ... or the model promises less than this decrease of the score
MAX_ROUNDS = 60
LINE = np.array([0.25, 1.0, 4.0])  # each round tries the model's step times these (x the gain)
GAIN = (0.5, 3.0)
MERGE_ANGLE = np.radians(5.0)  # a candidate this close to a better one of its kind is in its basin
# radians: where the model stalls, probes both ways along the direction in which the samples move
# least (the score's flattest) at these distances (the first two for the alternatives; a lower
# probe restarts the descent, at most MAX_KICKS times)
KICKS, MAX_KICKS = (0.1, 0.03, 0.01, 0.003, 0.001, 0.0003), 4
_DESCEND, _DONE, _MERGED = 0, 1, 2
_TINY = np.finfo(float).tiny


def _orthogonal(M, improper):
    """The orthogonal maps `Q` (..., 3, 3) (det -1 where `improper` (...,)) maximising
    `trace(Q^T M)`."""
    U, _, Vt = np.linalg.svd(M)
    x = np.sign(np.linalg.det(U) * np.linalg.det(Vt)) * np.where(improper, -1.0, 1.0)
    return U * np.stack([np.ones_like(x), np.ones_like(x), x], -1)[..., None, :] @ Vt


def _model_values(model, na, delta, improper):
    """The models' scores (C,) at steps `delta` (C, 3), and the optimal orthogonal maps of R^3."""
    Ms, H = model
    y = np.concatenate([np.ones((len(delta), 1)), delta], axis=1)
    M = np.einsum("ca,caij->cij", y, Ms)
    Q = _orthogonal(M, improper)
    nb = np.sqrt(np.maximum(np.einsum("ca,cab,cb->c", y, H, y), _TINY))
    return fit_distance(np.einsum("cij,cij->c", Q, M) / np.maximum(na * nb, _TINY)), Q


def _model_steps(model, na, improper, radius, iterations: int = 6):
    """The models' best steps `delta` (C, 3) within `radius` (C,), and their scores there.

    For a fixed orthogonal map `Q` of R^3 the correlation is `c . y / (na sqrt(y^T H y))` with
    `y = (1, delta)`, `c_a = trace(Q^T Ms[a])`: largest at `y ~ H^-1 c` (Cauchy-Schwarz), scaled
    to `y_0 = 1`, shortened to the radius (along the segment from 0 it only grows: its
    superlevel sets are convex cones). Alternated with the best `Q` for that `delta`."""
    Ms, H = model
    C = len(H)
    H = H + 1e-12 * np.trace(H, axis1=1, axis2=2)[:, None, None] * np.eye(4)
    delta = np.zeros((C, 3))
    value, Q = _model_values(model, na, delta, improper)
    for _ in range(iterations):
        c = np.einsum("cij,caij->ca", Q, Ms)
        y = np.linalg.solve(H, c[..., None])[..., 0]
        ascent = c[:, 1:] / c[:, :1] - H[:, 0, 1:] / H[:, :1, 0]  # where y_0 <= 0: no finite best
        ascent *= (radius / np.maximum(np.linalg.norm(ascent, axis=1), _TINY))[:, None]
        step = np.where(y[:, :1] > 0, y[:, 1:] / np.where(y[:, :1] > 0, y[:, :1], 1.0), ascent)
        step *= np.minimum(1.0, radius / np.maximum(np.linalg.norm(step, axis=1), _TINY))[:, None]
        v, Qn = _model_values(model, na, step, improper)
        better = v < value
        if not better.any():
            break
        delta, value, Q = (np.where(better[:, None], step, delta), np.where(better, v, value),
                           np.where(better[:, None, None], Qn, Q))
    return delta, value


def _take(model, idx):
    return tuple(m[idx] for m in model)


def _merge(R, f, improper, state):
    """Candidates that came within `MERGE_ANGLE` of a better one of the same kind (both proper
    or both reflected, fitted through the same class of maps of R^3) stop: `_distinct` would keep
    only the better one of that basin."""
    for c in np.flatnonzero(state == _DESCEND):
        for b in range(len(R)):
            if b == c or state[b] == _MERGED or improper[b] != improper[c] or f[b] > f[c]:
                continue
            D = R[b].T @ R[c]
            angle = np.arccos(np.clip((np.trace(D) - 1) / 2, -1, 1))
            if np.linalg.det(D) > 0 and angle < MERGE_ANGLE:
                state[c] = _MERGED
                break


def _line_gain(alpha, df):
    """The multiple of the model's step where the parabola through `(0, 0)` and the tried
    `(alpha, df)` (score changes) is lowest, within `GAIN`: near a minimum the model (first order
    in the deformed samples, a large residual) is short of it by a steady factor (1 where the
    parabola has no minimum)."""
    X = np.stack([alpha, alpha * alpha], 1)
    if len(alpha) < 2 or not np.all(np.isfinite(df)):
        return 1.0
    b, a = np.linalg.lstsq(X, df, rcond=None)[0]
    return float(np.clip(-b / (2 * a), *GAIN)) if a > 0 else 1.0


def refine(scorer: SphereScorer, starts, improper, allowed):
    """Local minima `(R, score)` of the score near each start `R0` (3, 3) (`improper` (C,) bool
    per start), all refined in the same rounds (`None` for a start that ran into the basin of a
    better one); candidates with `allowed(R)` false (landmarks) are never stepped to.

    A round tries each candidate's model step (`_model_steps`, within its trust radius) times
    `LINE` and its gain (`_line_gain`), keeps the best if it lowers the score, and sets the trust
    radius from it; all of a round's proposals are one batched evaluation. Where the model
    promises no more, the candidate probes `KICKS` both ways along its flattest direction: the
    score of a mesh is bumpy at the scale of its triangles and of the samples crossing their
    edges, and a bump's floor is no minimum of the shape's fit (Nelder-Mead's simplex stepped
    over them: measured on the re-meshed capsule, 6e-4 lower than where the model stalled); a
    lower probe restarts the descent. A candidate that comes within `MERGE_ANGLE` of a better
    one of its kind stops (`_merge`)."""
    R = np.asarray(starts, np.float64).reshape(-1, 3, 3).copy()
    C, na = len(R), scorer.na
    improper = np.broadcast_to(np.asarray(improper, bool), (C,))
    model = scorer.local(R)
    f = _model_values(model, na, np.zeros((C, 3)), improper)[0]
    radius = np.full(C, TRUST_START)
    state = np.full(C, _DESCEND)
    kicks, tried_kick = np.zeros(C, int), np.zeros(C, bool)
    gain, base = np.ones(C), np.ones(C)  # the model's step is multiplied by the gain
    for _ in range(MAX_ROUNDS):
        _merge(R, f, improper, state)
        idx = np.flatnonzero(state == _DESCEND)
        if not len(idx):
            break
        step, value = _model_steps(_take(model, idx), na, improper[idx], radius[idx])
        length = np.linalg.norm(step, axis=1)
        done = (length < STEP_TOL) | (radius[idx] < STEP_TOL) | (f[idx] - value < DECREASE_TOL)
        props, owner, info = [], [], []  # proposals, their candidate, (kind, scale)
        for j, c in enumerate(idx):
            if done[j] and (tried_kick[c] or kicks[c] >= MAX_KICKS):
                state[c] = _DONE
                continue
            if done[j]:
                # the closer probes only for the best of its kind (the others are alternatives,
                # whose scores decide nothing at that level)
                lead = f[c] <= np.min(f[(state != _MERGED) & (improper == improper[c])])
                kicks[c] += 1
                tried_kick[c] = True
                flat = np.linalg.eigh(model[1][c][1:, 1:])[1][:, 0]  # the samples move least
                turns = [s * k * flat for k in (KICKS if lead else KICKS[:2]) for s in (1, -1)]
                kind, scales = "kick", [float(np.linalg.norm(t)) for t in turns]
            else:
                scales = list(np.minimum(gain[c] * LINE, TRUST_MAX / length[j]) * length[j])
                turns = [sc / length[j] * step[j] for sc in scales]
                kind = "line"
                base[c] = length[j]
            for t, sc in zip(turns, scales, strict=True):
                P = R[c] @ rotvec_exp(t)
                if allowed(P):
                    props.append(P), owner.append(c), info.append((kind, sc))
            if not any(o == c for o in owner):  # landmarks refuse every proposal
                radius[c] = radius[c] / 4 if kind == "line" else radius[c]
        if not props:
            continue
        tried = scorer.local(np.stack(props))
        owner = np.asarray(owner)
        fp = _model_values(tried, na, np.zeros((len(props), 3)), improper[owner])[0]
        f0 = f.copy()
        for c in np.unique(owner):
            mine = np.flatnonzero(owner == c)
            k = mine[np.argmin(fp[mine])]
            kind, sc = info[k]
            better = fp[k] < f[c] - (DECREASE_TOL if kind == "kick" else 0.0)
            if better:
                R[c], f[c] = props[k], fp[k]
                for m, t in zip(model, tried, strict=True):
                    m[c] = t[k]
            if kind == "kick":  # a lower probe: descend from it (and probe again where it stalls)
                radius[c] = sc if better else radius[c]
                tried_kick[c] = not better
            else:
                radius[c] = min(TRUST_MAX, 2 * sc) if better else min(info[i][1] for i in mine) / 2
                alpha = np.array([info[i][1] for i in mine]) / base[c]
                gain[c] = _line_gain(alpha, fp[mine] - f0[c])
    return [None if state[c] == _MERGED else (R[c], float(f[c])) for c in range(C)]
