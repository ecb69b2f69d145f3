"""An even parameterisation: re-map the unit square or the periodic strip so that area is even.

A harmonic map of a surface whose boundary loops sit side by side (a two-valve
ventricle) squeezes the far side into a sliver of the parameter domain `D`, and a
relaxation grid then cannot resolve it (docs/relaxation.md). Strain does not depend
on the parameterisation, so any bijection `D -> D` may follow the harmonic map.
`balance_uv` finds one, on the mesh itself, by a projected-Newton descent of

    E(uv) = sum_f m_f^2 / A_f  +  mu sum_f m_f Q_f / A_f

(`m_f`: the face's share of the 3D area; `A_f`: its uv area; `Q_f`: the Dirichlet
energy of the face's uv over the 3D triangle). Because the map covers `D` once,
`sum_f A_f = 1`, and by Cauchy-Schwarz the first term is `>= 1` with equality exactly
when every face holds the same share of `D` as of the surface: an equal-area map. The
second term is the MIPS conformal energy (`Q_f / A_f = (K + 1/K) / 2`, `K` the ratio
of the singular values), a small weight `mu` that fixes the many area-preserving
shears. Both terms are barriers (infinite as any `A_f -> 0`) and every line search
stays below the first root of `A_f(uv + a d)`: no uv triangle can flip or collapse.
Boundary vertices slide along the square's sides (corners fixed) or along the strip's
rows `t = 0`, `t = 1`. Nothing in it is specific to hearts.

Why not a raster density-equalising flow (Gastner-Newman / Choi-Rycroft): measured on
the two-valve LV strip, advecting the vertices with the diffused raster density's
velocity bends big, thin uv triangles of the harmonic map shut (a triangle of area
1.2e-3 reached -2.7e-10), so the flow stalls (at 3.6x) or, guarded against such
faces, cannot start; the barrier descent cannot fold by construction and took
14 Newton steps from 100x to 1.2x on the same mesh.
"""

from __future__ import annotations

import numpy as np

from ._balance_energy import BalanceEnergy
from ._distortion import _signed_uv_areas, cell_area_shares, check_arrays

__all__ = ["balance_uv"]


def _boundary_sides(uv, periodic_s, F):
    """Masks of vertices held on a side: (on_s0, on_s1, on_t0, on_t1), from the boundary edges."""
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    und = np.sort(he, axis=1)
    uniq, cnt = np.unique(und, axis=0, return_counts=True)
    bnd = np.zeros(len(uv), bool)
    bnd[uniq[cnt == 1].ravel()] = True
    tol = 1e-6  # as the range check of `check_arrays`; such vertices are snapped onto the line
    s, t = uv[:, 0], uv[:, 1]
    on_t0 = bnd & (t <= tol)
    on_t1 = bnd & (t >= 1 - tol)
    if periodic_s:
        on_s0 = on_s1 = np.zeros(len(uv), bool)
    else:
        on_s0 = bnd & (s <= tol)
        on_s1 = bnd & (s >= 1 - tol)
    if np.any(bnd & ~(on_s0 | on_s1 | on_t0 | on_t1)):
        bad = np.flatnonzero(bnd & ~(on_s0 | on_s1 | on_t0 | on_t1))
        where = "the rows t = 0 or t = 1" if periodic_s else "a side of the unit square"
        raise ValueError(
            f"uv puts {bad.size} boundary vertices off {where} (first {bad[:5].tolist()}); "
            "balance_uv keeps the boundary on the domain's boundary and needs it there to start"
        )
    return on_s0, on_s1, on_t0, on_t1


def _snap(x, sides):
    on_s0, on_s1, on_t0, on_t1 = sides
    x[on_s0, 0] = 0.0
    x[on_s1, 0] = 1.0
    x[on_t0, 1] = 0.0
    x[on_t1, 1] = 1.0
    return x


def _polish(V, F, x, periodic_s, sides, mu, max_iter, grid, max_share, rtol):
    """Projected-Newton descent of `BalanceEnergy`'s energy. **Returns:** `(x, info)`."""
    P = BalanceEnergy(V, F, x, periodic_s, sides, mu)
    p, A, Q, h = P.parts(x)
    E = P.energy(A, Q)
    energies = [E]
    it = 0
    for it in range(1, max_iter + 1):
        D, slope = P.step(x, p, A, Q, h, lam=1e-4)
        if not slope < 0:
            it -= 1
            break
        alpha = min(1.0, 0.9 * P.max_step(p, D))
        while alpha > 1e-12:
            xn = _snap(x + alpha * D, sides)
            pn, An, Qn, hn = P.parts(xn)
            if An.min() > 0:
                En = P.energy(An, Qn)
                if En <= E + 1e-4 * alpha * slope:
                    break
            alpha *= 0.5
        else:
            it -= 1
            break
        decrease = E - En
        x, p, A, Q, h, E = xn, pn, An, Qn, hn, En
        energies.append(E)
        if decrease < 1e-6 * E:
            break
        if decrease < rtol * E:
            sh = cell_area_shares(V, F, x, periodic_s, grid)
            if sh.max() * sh.size <= max_share:
                break
    return x, {"iterations": it, "energy": energies}


def balance_uv(
    V,
    F,
    uv,
    periodic_s: bool,
    *,
    grid=(24, 20),
    max_share: float = 1.5,
    angle_weight: float = 0.05,
    max_iterations: int = 40,
    rtol: float = 2e-3,
    return_info: bool = False,
):
    """An area-balanced re-parameterisation of the unit square (disk) or the periodic strip (tube).

    Re-maps the uv points so that every cell of the relaxation grid `grid` holds a
    near-even share of the 3D area, and keeps the map a bijection of `D`: no uv triangle
    flips or collapses (see the module docstring for the energy). The square's boundary
    stays on its sides with the corners fixed; on the strip the rows `t = 0` and `t = 1`
    stay on their lines, `s` stays periodic, and the vertex at `s = 0` on the row `t = 0`
    (where `strip_parameterization` puts one) stays there. Strain does not depend on
    the parameterisation; this only changes how well a grid resolves the surface.

    **Arguments:**

    - `V`: #V by 3 vertex positions; `F`: #F by 3 triangles.
    - `uv`: #V by 2 parameters of a bijective map onto `D` (e.g. `parameterize`), the
      boundary on the boundary of `D`.
    - `periodic_s`: `True` for the strip (`s` periodic), `False` for the square.
    - `grid`: `(ns, nt)` relaxation grid points (package convention: cells are `ns` by
      `nt - 1` on the strip, `ns - 1` by `nt - 1` on the square).
    - `max_share`: the descent stops once the largest cell holds at most this multiple of
      its even share and an iteration lowers the energy by less than `rtol` (relative).
    - `angle_weight`: weight `mu` of the conformal term (larger: better angles, less even
      area; 0.05 gave cells within 1.25x on the LV).
    - `max_iterations`: Newton iterations at most.
    - `return_info`: also return a dict: `iterations` (Newton), `energy` (per iteration),
      `max_share` (the largest cell's share before and after, as a multiple of the even
      share, `cell_area_shares`).

    **Returns:** `uv_balanced` (#V by 2; on the strip `s` in `[0, 1)`), or
    `(uv_balanced, info)` with `return_info`.

    Raises `ValueError` for bad shapes, a `uv` with flipped or degenerate triangles, or
    boundary vertices off the boundary of `D`.
    """
    V, F, uv = check_arrays(V, F, uv, periodic_s)
    periodic_s = bool(periodic_s)
    ns, nt = (int(g) for g in grid)
    if ns < 3 or nt < 3:
        raise ValueError(f"grid must be (ns >= 3, nt >= 3), got {grid}")
    if not max_share >= 1.0:
        raise ValueError(f"max_share must be >= 1 (1 is perfectly even), got {max_share}")
    if not angle_weight > 0:
        raise ValueError(f"angle_weight must be > 0, got {angle_weight}")
    a0 = _signed_uv_areas(uv, F, periodic_s)
    sign = 1.0 if np.sum(a0 > 0) >= np.sum(a0 < 0) else -1.0
    scale = np.median(np.abs(a0))
    if np.any(sign * a0 <= 1e-9 * scale):
        bad = np.flatnonzero(sign * a0 <= 1e-9 * scale)
        raise ValueError(
            f"uv has {bad.size} flipped or degenerate triangles (faces {bad[:5].tolist()}); "
            "balance_uv needs a bijective starting map"
        )
    Fo = F if sign > 0 else F[:, [0, 2, 1]]  # work with positive uv areas
    sides = _boundary_sides(uv, periodic_s, F)
    x, info = _polish(
        V, Fo, uv.copy(), periodic_s, sides, angle_weight, max_iterations, grid, max_share, rtol
    )
    if periodic_s:
        zero = np.flatnonzero(sides[2] & (uv[:, 0] == 0.0))
        if zero.size:
            x[:, 0] -= x[zero[0], 0]
        x[:, 0] = np.mod(x[:, 0], 1.0)
    else:
        x[:, 0] = np.clip(x[:, 0], 0.0, 1.0)
    x[:, 1] = np.clip(x[:, 1], 0.0, 1.0)
    if return_info:
        info["max_share"] = tuple(
            float(sh.max() * sh.size)
            for sh in (cell_area_shares(V, F, u, periodic_s, grid) for u in (uv, x))
        )
        return x, info
    return x
