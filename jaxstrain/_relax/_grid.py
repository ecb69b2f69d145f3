"""The relaxation grid on the parameter domain `D = [0,1]^2`: points, neighbours, folds, interpolation.

Conventions (paper §5): a grid of `ns x nt` points, index `(i, j)`;
a surface periodic in `s` has `s_i = i / ns` (no duplicate seam column),
otherwise `s_i = i / (ns - 1)`; always `t_j = j / (nt - 1)`. Parameter maps
`phi` on the grid are kept *unwrapped* in `s` (continuous across the seam);
wrap them with `surface.wrap` before evaluating a surface.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._util.arrays import device_array
from ._domain import AbstractGrid

# The 8 grid neighbours (di, dj), in a fixed order.
OFFSETS = np.array(
    [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)], dtype=np.int32
)


def neighbour_weights(ns: int, nt: int, periodic_s: bool) -> np.ndarray:
    """(ns, nt, 8) weights: 1 where the neighbour `OFFSETS[k]` exists, 0 across a non-periodic border."""
    i = np.arange(ns)[:, None, None] + OFFSETS[None, None, :, 0]
    j = np.arange(nt)[None, :, None] + OFFSETS[None, None, :, 1]
    ok = (j >= 0) & (j < nt)
    if not periodic_s:
        ok = ok & (i >= 0) & (i < ns)
    return np.broadcast_to(ok, (ns, nt, 8)).astype(np.float64)


def _wrap_pad(a):
    """Pad the first two axes by one cell on each side with wrapped values (roll semantics)."""
    a = jnp.concatenate([a[-1:], a, a[:1]], axis=0)
    return jnp.concatenate([a[:, -1:], a, a[:, :1]], axis=1)


def _slice(padded, di: int | np.integer, dj: int | np.integer, ns: int, nt: int):
    return padded[1 + di : 1 + di + ns, 1 + dj : 1 + dj + nt]


def shift(a, di: int | np.integer, dj: int | np.integer):
    """`a[i + di, j + dj]` on the first two axes (|di|, |dj| <= 1), wrapping; callers mask
    non-periodic wraps. Implemented by padding and slicing (much faster than `jnp.roll` on CPU)."""
    return _slice(_wrap_pad(a), di, dj, a.shape[0], a.shape[1])


def neighbours(a):
    """Stack the 8 neighbour values: (ns, nt, ...) -> (ns, nt, 8, ...)."""
    p = _wrap_pad(a)
    ns, nt = a.shape[:2]
    return jnp.stack([_slice(p, int(di), int(dj), ns, nt) for di, dj in OFFSETS], axis=2)


def with_neighbours(a):
    """Centre and 8 neighbours: (ns, nt, ...) -> (ns, nt, 9, ...), centre first."""
    p = _wrap_pad(a)
    ns, nt = a.shape[:2]
    return jnp.stack([a] + [_slice(p, int(di), int(dj), ns, nt) for di, dj in OFFSETS], axis=2)


def scatter_neighbours(b):
    """Transpose of `neighbours`: (ns, nt, 8, ...) -> (ns, nt, ...), `out[u + k] += b[u, k]`."""
    out = None
    for k, (di, dj) in enumerate(OFFSETS):
        term = shift(b[:, :, k], -int(di), -int(dj))
        out = term if out is None else out + term
    return out


def unwrapped_cells(phi, periodic_s: bool):
    """Corners of every grid cell in D, the periodic seam unwrapped.

    **Returns:** `(p00, p10, p11, p01)`, each (ns or ns-1, nt-1, 2).
    """
    if periodic_s:
        nxt = jnp.roll(phi, -1, axis=0)
        nxt = nxt.at[-1, :, 0].add(1.0)
        p00, p10 = phi[:, :-1], nxt[:, :-1]
        p01, p11 = phi[:, 1:], nxt[:, 1:]
    else:
        p00, p10 = phi[:-1, :-1], phi[1:, :-1]
        p01, p11 = phi[:-1, 1:], phi[1:, 1:]
    return p00, p10, p11, p01


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def cell_areas(phi, periodic_s: bool):
    """Signed areas (..., 4) of the 4 corner triangles of every cell (both diagonal splits) in D.

    All four are positive exactly when the cell is a convex, non-inverted quad.
    """
    p00, p10, p11, p01 = unwrapped_cells(phi, periodic_s)
    return jnp.stack(
        [
            _cross2(p10 - p00, p01 - p00),
            _cross2(p11 - p10, p00 - p10),
            _cross2(p01 - p11, p10 - p11),
            _cross2(p00 - p01, p11 - p01),
        ],
        axis=-1,
    )


def grid_ok(phi, periodic_s: bool, min_area, eps=1e-6):
    """`True` when no cell is inverted (every corner triangle area > `min_area`) and `phi` lies in D."""
    return ~jnp.any(folded_points(phi, periodic_s, min_area, eps))


def folded_points(phi, periodic_s: bool, min_area, eps=1e-6):
    """(ns, nt) `True` at the corners of every cell with a corner triangle of area `<= min_area`
    (inverted or nearly so) and at the points outside D: where a step must be shortened."""
    bad_cell = jnp.any(~(cell_areas(phi, periodic_s) > min_area), axis=-1)  # NaN counts as bad
    ns, nt = phi.shape[:2]
    if periodic_s:
        below = bad_cell | jnp.roll(bad_cell, 1, axis=0)  # cells (i, j) and (i-1, j) at point (i, j)
    else:
        z = jnp.zeros((1, nt - 1), bool)
        below = jnp.concatenate([bad_cell, z]) | jnp.concatenate([z, bad_cell])
    z = jnp.zeros((ns, 1), bool)
    bad = jnp.concatenate([below, z], axis=1) | jnp.concatenate([z, below], axis=1)
    t = phi[..., 1]
    out = (t < -eps) | (t > 1 + eps)
    if not periodic_s:
        s = phi[..., 0]
        out = out | (s < -eps) | (s > 1 + eps)
    return bad | out


def bilinear(values, st, periodic_s: bool):
    """Bilinear interpolation of grid values (ns, nt, ...) at parameter points st (..., 2).

    Periodic in `s` when `periodic_s` (the seam cell joins column ns-1 to column 0).
    """
    ns, nt = values.shape[:2]
    s, t = st[..., 0], st[..., 1]
    if periodic_s:
        x = jnp.mod(s, 1.0) * ns
        i0 = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, ns - 1)
        i1 = jnp.mod(i0 + 1, ns)
    else:
        x = jnp.clip(s, 0.0, 1.0) * (ns - 1)
        i0 = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, ns - 2)
        i1 = i0 + 1
    y = jnp.clip(t, 0.0, 1.0) * (nt - 1)
    j0 = jnp.clip(jnp.floor(y).astype(jnp.int32), 0, nt - 2)
    j1 = j0 + 1
    fx = (x - i0)[(...,) + (None,) * (values.ndim - 2)]
    fy = (y - j0)[(...,) + (None,) * (values.ndim - 2)]
    v00, v10 = values[i0, j0], values[i1, j0]
    v01, v11 = values[i0, j1], values[i1, j1]
    return (1 - fx) * (1 - fy) * v00 + fx * (1 - fy) * v10 + (1 - fx) * fy * v01 + fx * fy * v11


def wrap_delta(d, periodic_s: bool):
    """Differences in D with the `s` part taken into [-1/2, 1/2) on a periodic domain."""
    if not periodic_s:
        return d
    return d.at[..., 0].set(jnp.mod(d[..., 0] + 0.5, 1.0) - 0.5)


def prolongate(phi_coarse, st_coarse, st_fine, periodic_s: bool):
    """Carry `phi - id` from a coarse grid to a finer one (bilinear, periodic in s where needed)."""
    disp = wrap_delta(phi_coarse - st_coarse, periodic_s)
    return st_fine + bilinear(disp, st_fine, periodic_s)


_OPPOSITE = [int(np.flatnonzero((OFFSETS == -o).all(axis=1))[0]) for o in OFFSETS]


class SquareGrid(AbstractGrid):
    """One level's grid on the square `[0,1]^2` or the strip (periodic in `s`): the relaxation's
    domain interface (`_domain.AbstractGrid`) on `ns x nt` points, neighbours by slicing.

    Parameters `phi` (ns, nt, 2) are the map's points in D (`s` unwrapped across the seam);
    the identity is `st`. All fields are static: the grid's arrays are built inside each program
    (constants XLA folds), so two grids of one size key one compiled program.
    """

    ns: int = eqx.field(static=True)
    nt: int = eqx.field(static=True)
    periodic_s: bool = eqx.field(static=True)

    @property
    def domain(self) -> str:
        return "strip" if self.periodic_s else "square"

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ns, self.nt)

    @property
    def size(self) -> int:
        return self.ns * self.nt

    def st(self, dtype=None):
        """The grid points in D (ns, nt, 2): reference parameters, and the identity map."""
        from .._surfaces._domain import parameter_grid

        return parameter_grid(self.ns, self.nt, self.periodic_s, dtype=dtype)

    def identity(self, dtype=None):
        return self.st(dtype)

    def weights(self, dtype):
        return device_array(neighbour_weights(self.ns, self.nt, self.periodic_s), dtype)

    def quadrature(self, dtype):
        """Each point's share of D (ns, nt): the trapezoid rule (every column `1/ns` on the strip;
        the end columns and the rows `t = 0, 1` half a cell)."""
        ws = np.full(self.ns, 1.0 / self.ns) if self.periodic_s else _trapezoid(self.ns)
        return device_array(np.outer(ws, _trapezoid(self.nt)), dtype)

    def evaluate(self, surface, phi):
        """Points (ns, nt, 3) and Jacobians along the parameters (ns, nt, 3, 2) at `phi`."""
        return surface.point_and_jacobian(surface.wrap(phi))

    def points(self, surface, phi):
        return surface(surface.wrap(phi))

    def parameters(self, phi):
        """`phi` as the deformed surface's parameters (`s` wrapped into [0, 1) on the strip)."""
        if not self.periodic_s:
            return phi
        return phi.at[..., 0].set(jnp.mod(phi[..., 0], 1.0))

    neighbours = staticmethod(neighbours)
    with_neighbours = staticmethod(with_neighbours)
    scatter_neighbours = staticmethod(scatter_neighbours)

    @staticmethod
    def reverse_blocks(ab):
        """Block `(p, p + o)` of the normal matrix from the rows of `p + o` (`(a^T b)^T` of the
        opposite slot, read there): (ns, nt, 8, 2, 2)."""
        out = []
        for k, (di, dj) in enumerate(OFFSETS):
            ba = jnp.swapaxes(ab[:, :, _OPPOSITE[k]], -1, -2)
            out.append(shift(ba, int(di), int(dj)))
        return jnp.stack(out, axis=2)

    @staticmethod
    def stencil_apply(N, d):
        """`(N d)_p = sum_o N[p, o] d_{p + OFFSETS9[o]}`."""
        p = _wrap_pad(d)
        ns, nt = d.shape[:2]
        acc = N[:, :, 0, :, 0] * d[..., 0:1] + N[:, :, 0, :, 1] * d[..., 1:2]
        for k, (di, dj) in enumerate(OFFSETS):
            dk = _slice(p, int(di), int(dj), ns, nt)
            acc = acc + N[:, :, k + 1, :, 0] * dk[..., 0:1] + N[:, :, k + 1, :, 1] * dk[..., 1:2]
        return acc

    def floor(self, fraction, dtype):
        """The fold floor: `fraction` of a reference corner triangle's area in D."""
        cell = (1.0 / (self.ns if self.periodic_s else self.ns - 1)) * (1.0 / (self.nt - 1))
        return device_array(fraction * 0.5 * cell, dtype)

    def smallest_cell(self, phi):
        return jnp.min(cell_areas(phi, self.periodic_s))

    def folded(self, phi, floor):
        return folded_points(phi, self.periodic_s, floor)

    def neutral_projector(self, phi, mask):
        """The rings' mean rotation held (`ring_projector`), on the strip only."""
        del phi
        return ring_projector(mask) if self.periodic_s else None

    def prolongate(self, phi, fine: SquareGrid):
        """Carry `phi - id` to the finer grid `fine` (bilinear, periodic in `s` on the strip)."""
        return prolongate(phi, self.st(phi.dtype), fine.st(phi.dtype), self.periodic_s)

    def map_points(self, phi, p, rotation=None):
        """`RelaxResult.map`: `p + bilinear(phi - st)(p)` (`s` wrapped on the strip)."""
        del rotation
        st = self.st(phi.dtype)
        disp = wrap_delta(phi - st, self.periodic_s)
        return self.parameters(p + bilinear(disp, p, self.periodic_s))


def _trapezoid(n: int) -> np.ndarray:
    w = np.full(n, 1.0 / (n - 1))
    w[[0, -1]] *= 0.5
    return w


def ring_projector(mask):
    """Orthogonal projector onto `{d : held unknowns 0, mean s-shift of the free points of each
    boundary ring (t = 0 and t = 1) 0}`: sliding rings redistribute but keep their mean rotation."""

    def project(d):
        d = mask * d
        for j in (0, -1):
            f = mask[:, j, 0]
            m = jnp.sum(f * d[:, j, 0]) / jnp.maximum(jnp.sum(f), 1.0)
            d = d.at[:, j, 0].add(-f * m)
        return d

    return project
