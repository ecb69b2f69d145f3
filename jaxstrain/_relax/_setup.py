"""Argument checks and per-level set-up of `relax` (grids, tolerances, constraints), shared by
the similarity stage."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ._steps import Constraints, RelaxConfig, host_constraints

BOUNDARIES = ("slide", "fixed", "slide-free")


SOLVERS = ("linear", "gradient")


def check_grid(grid, periodic_s: bool = False):
    """`(ns, nt)` from `grid`, each an integer >= 3 (ns >= 4 when `periodic_s`), else `ValueError`."""
    try:
        ns, nt = grid
    except (TypeError, ValueError):
        raise ValueError(f"grid must be a pair (ns, nt) of integers >= 3, got {grid!r}") from None
    for name, n in (("ns", ns), ("nt", nt)):
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 3:
            raise ValueError(f"grid: {name} must be an integer >= 3, got {n!r} (grid={grid!r})")
    if periodic_s and ns < 4:
        raise ValueError(f"grid: ns must be >= 4 on a periodic surface, got {ns}")
    return int(ns), int(nt)


def check_levels(levels) -> int:
    if not isinstance(levels, (int, np.integer)) or isinstance(levels, bool) or levels < 1:
        raise ValueError(f"levels must be an integer >= 1, got {levels!r}")
    return int(levels)


def check_iteration_options(max_iterations, memory, tikhonov):
    """`ValueError` naming `max_iterations` (integer >= 1), `memory` (integer >= 0) or
    `tikhonov` (finite, >= 0) when one is out of range."""
    if not isinstance(max_iterations, (int, np.integer)) or isinstance(max_iterations, bool) or max_iterations < 1:
        raise ValueError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
    if not isinstance(memory, (int, np.integer)) or memory < 0:
        raise ValueError(f"memory must be an integer >= 0, got {memory!r}")
    if not (np.isfinite(tikhonov) and tikhonov >= 0):
        raise ValueError(f"tikhonov must be finite and >= 0, got {tikhonov!r}")


@dataclasses.dataclass(frozen=True)
class RelaxOptions:
    """`relax`'s iteration options, validated once (`RelaxOptions.checked`) and shared by `relax`
    on every domain, the similarity plan and `relaxed_energy`; `config(hold_rotation)` is the
    static `RelaxConfig` of every level."""

    boundary: str
    solver: str
    rtol: float
    atol: float
    max_iterations: int
    memory: int
    tikhonov: float

    @classmethod
    def checked(cls, *, boundary="slide", solver="linear", tol=(1e-6, 1e-12), max_iterations=500, memory=5,
                tikhonov=1e-3, sphere: bool = False) -> RelaxOptions:
        """The options after their checks (a `ValueError` naming the one out of range)."""
        if boundary not in BOUNDARIES:
            raise ValueError(f"boundary must be one of {BOUNDARIES}, got {boundary!r}")
        if sphere and boundary != "slide":
            raise ValueError(
                f"a closed surface has no boundary: boundary must be 'slide' (the default), got {boundary!r}"
            )
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        rtol, atol = check_tol(tol)
        check_iteration_options(max_iterations, memory, tikhonov)
        return cls(boundary, solver, rtol, atol, int(max_iterations), int(memory), float(tikhonov))

    def config(self, hold_rotation: bool) -> RelaxConfig:
        """The static `RelaxConfig` of every level. `hold_rotation`: on the strip
        `boundary="slide"` (each ring's mean rotation held), on the sphere `keep_rotation`."""
        return RelaxConfig(
            max_iterations=self.max_iterations,
            rtol=self.rtol,
            atol=self.atol,
            memory=self.memory,
            tikhonov=self.tikhonov,
            hold_rotation=bool(hold_rotation),
            solver=self.solver,
        )


def level_sizes(ns: int, nt: int, periodic_s: bool, levels: int) -> list[tuple[int, int]]:
    """Grid sizes from coarse to fine: each coarser level halves the cells (`levels` >= 1)."""
    sizes = [(ns, nt)]
    for _ in range(levels - 1):
        cs, ct = sizes[0]
        cs = cs // 2 if periodic_s else (cs - 1) // 2 + 1
        ct = (ct - 1) // 2 + 1
        if cs < (4 if periodic_s else 3) or ct < 3:
            raise ValueError(
                f"levels={levels} is too many for grid ({ns}, {nt}): level {len(sizes)} "
                f"would be ({cs}, {ct}); at most {len(sizes)} levels fit"
            )
        sizes.insert(0, (cs, ct))
    return sizes


def as_points(x, name: str, periodic_s: bool) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1 and arr.shape == (2,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (k, 2), got {np.shape(x)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    lo = arr[:, 1:] if periodic_s else arr
    if arr.size and (lo.min() < -1e-9 or lo.max() > 1 + 1e-9):
        raise ValueError(
            f"{name} must lie in the parameter domain [0,1]^2, got values from {lo.min():.6g} to {lo.max():.6g}"
        )
    return arr


def sphere_points(x, name: str) -> np.ndarray:
    """Unit vectors (k, 3) from points on the sphere (normalised; a single point (3,) is k = 1)."""
    from .._surfaces._sphere import check_sphere_points

    arr = np.asarray(check_sphere_points(np.asarray(x, np.float64), name), np.float64)
    arr = arr[None] if arr.ndim == 1 else arr
    if arr.ndim != 2:
        raise ValueError(f"{name} must have shape (k, 3), got {arr.shape}")
    return arr / np.linalg.norm(arr, axis=1, keepdims=True)


def check_features(features, periodic_s: bool, sphere: bool = False):
    """`(ref points, def points, weights)` of `relax`'s `features`: parameter points of D (k, 2),
    or on the sphere unit vectors (k, 3); `None` stays `None`."""
    if features is None:
        return None
    ref, dfm, k = ("p_ref", "p_def", 3) if sphere else ("st_ref", "st_def", 2)
    try:
        a, b, weight = features
    except (TypeError, ValueError):
        raise ValueError(
            f"features must be a triple ({ref} (k,{k}), {dfm} (k,{k}), weight scalar or (k,))"
        ) from None
    parse = sphere_points if sphere else (lambda x, name: as_points(x, name, periodic_s))
    a, b = parse(a, f"features[0] ({ref})"), parse(b, f"features[1] ({dfm})")
    if a.shape != b.shape:
        raise ValueError(f"features: {ref} and {dfm} must have the same shape, got {a.shape} and {b.shape}")
    w = np.broadcast_to(np.asarray(weight, dtype=np.float64), (a.shape[0],)).copy()
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(f"features[2] (weight) must be finite and >= 0, got {weight!r}")
    return a, b, w


def check_tol(tol):
    if isinstance(tol, (int, float)):
        rtol, atol = float(tol), 1e-12
    else:
        try:
            rtol, atol = (float(v) for v in tol)
        except (TypeError, ValueError):
            raise ValueError(f"tol must be rtol or (rtol, atol), got {tol!r}") from None
    if not (np.isfinite(rtol) and np.isfinite(atol)) or rtol < 0 or atol < 0:
        raise ValueError(f"tol must be non-negative and finite, got {tol!r}")
    return rtol, atol


def _snap(points: np.ndarray, ns: int, nt: int, periodic_s: bool) -> np.ndarray:
    """Flat indices of the grid points nearest to parameter points (k, 2)."""
    if periodic_s:
        i = np.mod(np.rint(np.mod(points[:, 0], 1.0) * ns), ns).astype(np.int64)
    else:
        i = np.rint(points[:, 0] * (ns - 1)).astype(np.int64)
    j = np.rint(points[:, 1] * (nt - 1)).astype(np.int64)
    return i * nt + j


def make_constraints(
    ns: int, nt: int, periodic_s: bool, boundary: str = "slide", pins=None, features=None, dtype=None
) -> Constraints:
    """Constraint arrays for one grid: boundary sliding or fixed, hard pins, feature rows."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    mask = np.ones((ns, nt, 2))
    if boundary not in BOUNDARIES:
        raise ValueError(f"boundary must be one of {BOUNDARIES}, got {boundary!r}")
    if boundary == "fixed":
        mask[:, [0, -1], :] = 0
        if not periodic_s:
            mask[[0, -1], :, :] = 0
    else:
        mask[:, [0, -1], 1] = 0
        if not periodic_s:
            mask[[0, -1], :, 0] = 0
    if pins is not None and len(pins):
        idx = _snap(np.asarray(pins), ns, nt, periodic_s)
        mask.reshape(-1, 2)[idx] = 0
    if features is not None and len(features[0]):
        fi = _snap(features[0], ns, nt, periodic_s)
        fst, fw = features[1], features[2]
    else:
        fi, fst, fw = np.zeros((0,), np.int64), np.zeros((0, 2)), np.zeros((0,))
    return host_constraints(mask, fi, fst, fw, dtype)


def square_levels(sizes, periodic_s: bool, boundary: str, pins, features, dtype):
    """`(grids, constraints)` of the levels `sizes` (coarse to fine) on the square or the strip:
    what `relax`, the similarity plan and `relaxed_energy` relax on."""
    from ._grid import SquareGrid

    grids = tuple(SquareGrid(ls, lt, periodic_s) for ls, lt in sizes)
    constraints = tuple(make_constraints(ls, lt, periodic_s, boundary, pins, features, dtype) for ls, lt in sizes)
    return grids, constraints
