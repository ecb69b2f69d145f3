"""The relaxation's domain interface: what a parameter domain's grid owns.

The relaxation (local step, filter, global step, step control, level loop, result) is written
once, in `_steps`, `_core`, `_levels` and `_run`, against `AbstractGrid`. A grid is one level's
structured grid of points on the domain with 8 neighbours each; arrays on it carry the grid's
point axes first (`grid.shape`: `(ns, nt)` on the square and the strip, `(N,)` on the cubed
sphere), then a neighbour slot (8) where there is one. The unknowns `phi` are 2 numbers per point
(`grid.shape + (2,)`): on the square and the strip the map's point in D, on the sphere the point's
own gnomonic chart coordinate; `grid.identity()` is the identity map.

Implementations: `_grid.SquareGrid` (the square `[0,1]^2` and the strip, periodic in `s`) and
`_sphere_grid.SphereGrid` (the cubed sphere). To add a domain (a disk with holes, a torus), write
its grid, its `make_constraints` (which unknowns the boundary and pins hold, the feature rows'
grid points) and a `relax` set-up that builds `_run.Setup`; nothing else changes.
"""

from __future__ import annotations

import abc

import equinox as eqx


class AbstractGrid(eqx.Module):
    """One level's grid on a parameter domain (see the module docstring)."""

    @property
    @abc.abstractmethod
    def domain(self) -> str:
        """`"square"`, `"strip"`, `"sphere"`: the name results report."""

    @property
    @abc.abstractmethod
    def shape(self) -> tuple[int, ...]:
        """The point axes of arrays on the grid."""

    @abc.abstractmethod
    def st(self, dtype=None):
        """The grid points as reference parameters (points of D, or unit vectors)."""

    @abc.abstractmethod
    def identity(self, dtype=None):
        """The unknowns of the identity map (`shape + (2,)`)."""

    @abc.abstractmethod
    def weights(self, dtype):
        """Neighbour weights (`shape + (8,)`): 1, or 0 where a neighbour does not exist."""

    @abc.abstractmethod
    def quadrature(self, dtype):
        """Each point's share of the domain's measure (`shape`): area weights are
        `|J_1 x J_2|` (the reference Jacobian at `st`) times these."""

    @abc.abstractmethod
    def evaluate(self, surface, phi):
        """`(points (..., 3), Jacobians along the unknowns (..., 3, 2))` of `surface` at `phi`."""

    @abc.abstractmethod
    def points(self, surface, phi):
        """The points of `surface` at `phi` (..., 3)."""

    @abc.abstractmethod
    def parameters(self, phi):
        """`phi` as the surface's parameters (what `RelaxResult.phi` holds)."""

    @abc.abstractmethod
    def neighbours(self, a):
        """The 8 neighbour values: `shape + rest -> shape + (8,) + rest`."""

    @abc.abstractmethod
    def with_neighbours(self, a):
        """Centre and 8 neighbours: `shape + rest -> shape + (9,) + rest`, centre first."""

    @abc.abstractmethod
    def scatter_neighbours(self, b):
        """The transpose of `neighbours`: `out[nbr(p, k)] += b[p, k]`."""

    @abc.abstractmethod
    def reverse_blocks(self, ab):
        """The normal matrix's block `(p, nbr(p, k))` contributed by the rows of `nbr(p, k)`
        (`ab` (..., 8, 2, 2) the per-row `a^T b` blocks): the stencil's transpose."""

    @abc.abstractmethod
    def stencil_apply(self, N, d):
        """`(N d)_p = N[p, 0] d_p + sum_k N[p, k + 1] d_nbr(p, k)` for blocks `N` (..., 9, 2, 2)."""

    @abc.abstractmethod
    def floor(self, fraction, dtype):
        """The fold floor at the start: `fraction` of a reference cell's measure."""

    @abc.abstractmethod
    def smallest_cell(self, phi):
        """The smallest cell measure at `phi` (the floor never exceeds half of it)."""

    @abc.abstractmethod
    def folded(self, phi, floor):
        """Per point: a corner of a cell at or below `floor`, or outside the domain (the step
        control shortens the step there)."""

    @abc.abstractmethod
    def neutral_projector(self, phi, mask):
        """The projector that holds the masked unknowns and the domain's neutral rotation (the
        strip's ring rotation, the sphere's 3 rotations), or `None` where there is none."""

    @abc.abstractmethod
    def prolongate(self, phi, fine):
        """Carry the unknowns `phi` on this grid to the finer grid `fine`."""

    @abc.abstractmethod
    def map_points(self, phi, p, rotation):
        """`RelaxResult.map`: result parameters `phi` interpolated at parameter points `p`."""
