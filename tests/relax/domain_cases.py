"""One small case per parameter domain (square, strip, sphere) for the parity tests of issue 27:
the same roles filled on each domain, built from the public API only.

- `shape`: a curved, unevenly parameterised `ParametricSurface` (identity, rigid motion).
- `flat`: a shape a diagonal matrix stretches uniformly (a plane patch, a cylinder about z, the
  unit sphere), `skew` a reparameterisation of `D` that keeps the boundary (the wrong start).
- `stretch`: the diagonal of that uniform stretch, `principal` its principal stretches (l1, l2).
- `mesh`: a small `MeshSurface` of the domain's kind (disk, tube, closed) with no symmetry,
  `warp` a smooth deformation of its vertices whose strain varies.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

import jaxstrain as js
from jaxstrain import shapes
from tests.sphere_fixtures import chiral, icosphere

DOMAINS = ("square", "strip", "sphere")


@dataclasses.dataclass(frozen=True, eq=False)
class Case:
    name: str
    grid: object  # relax's grid: (ns, nt), or the cubed sphere's n
    shape: js.ParametricSurface
    flat: js.ParametricSurface
    skew: Callable
    stretch: tuple[float, float, float]
    principal: tuple[float, float]
    loss_axis: int  # the diagonal entry of the stretch that relaxed_energy differentiates
    mesh_arrays: Callable

    @property
    def reference(self):
        """`flat` as a `TransformedSurface`: every pair below has one structure per role."""
        return js.TransformedSurface(self.flat)

    @functools.cached_property
    def skewed(self):
        """`flat` seen through `skew` (one object: its function keys the compiled programs)."""
        return js.reparameterize(self.flat, self.skew)

    def stretched(self, diag):
        """`skewed` stretched by `diag(diag)`."""
        return js.TransformedSurface(self.skewed, jnp.diag(jnp.asarray(diag)))

    def moved(self, R, t):
        return js.TransformedSurface(self.shape, R, t)

    def points(self, n, seed=0):
        """`n` random parameter points of the domain."""
        rng = np.random.default_rng(seed)
        if self.name == "sphere":
            P = rng.normal(size=(n, 3))
            return P / np.linalg.norm(P, axis=1, keepdims=True)
        return rng.uniform(0.05, 0.95, size=(n, 2))

    def gap(self, a, b):
        """Largest distance between parameter points `a` and `b` (`s` wrapped on the strip)."""
        d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
        if self.name == "strip":
            d[..., 0] = (d[..., 0] + 0.5) % 1.0 - 0.5
        return float(np.linalg.norm(d, axis=-1).max())

    @functools.cached_property
    def mesh(self) -> js.MeshSurface:
        return js.MeshSurface(*self.mesh_arrays())

    def warp(self, V, amount=1.0):
        """A smooth deformation of the mesh's vertices whose strain varies over it (sines of 1.3
        periods across the mesh's size `L`, amplitude 1.5% of `L`, on a stretch)."""
        V = np.asarray(V, np.float64)
        c, L = V.mean(axis=0), float(np.ptp(V, axis=0).max())
        X = V - c
        wave = 0.015 * L * np.sin(8.0 * X[:, [1, 2, 0]] / L + 1.0)
        return c + X * (1 + amount * np.array([0.1, 0.0, -0.05])) + amount * wave


def _grid_faces(nx, ny, periodic):
    """Triangles of an nx x ny vertex grid (vertex i * ny + j); on a disk the diagonals alternate
    (nx, ny odd) so that no triangle has its three vertices on the boundary (an ear)."""
    F = []
    for i in range(nx if periodic else nx - 1):
        for j in range(ny - 1):
            a, b = i * ny + j, ((i + 1) % nx) * ny + j
            if periodic or (i + j) % 2 == 0:
                F += [[a, b, b + 1], [a, b + 1, a + 1]]
            else:
                F += [[a, b, a + 1], [b, b + 1, a + 1]]
    return np.array(F, np.int64)


def _disk():
    """A curved sheet without symmetry over the unit square, 11 x 11 vertices. Its four sides
    are about equally long, so the disk map's default corners (quarters of the boundary's
    length) are its corners: where they fall mid-side the map folds a straight side around a
    corner of D, its Jacobian is singular there, and `to_grid_surface` cannot follow it."""
    u = np.linspace(0, 1, 11)
    s, t = (x.ravel() for x in np.meshgrid(u, u, indexing="ij"))
    return np.stack([s, t, 0.25 * s * t + 0.15 * s**2], 1), _grid_faces(11, 11, False)


def _tube():
    """A tube of length 2 whose cross-sections vary without symmetry, 16 x 9 vertices."""
    s, t = (x.ravel() for x in np.meshgrid(np.arange(16) / 16, np.linspace(0, 1, 9), indexing="ij"))
    a = 2 * np.pi * s
    r = 1 + 0.2 * np.cos(a - 0.5) * t + 0.1 * np.sin(2 * a) * (1 - t)
    return np.stack([r * np.cos(a), r * np.sin(a), 2 * t], 1), _grid_faces(16, 9, True)


def _closed():
    """A 162-vertex icosphere made into a twisted, bumped ellipsoid (no symmetry, no mirror)."""
    V, F = icosphere(2)
    return chiral(V / np.linalg.norm(V, axis=1, keepdims=True)), F


@functools.cache
def case(name: str) -> Case:
    """The case of one domain (built once: identical surfaces share compiled programs)."""
    if name == "square":
        return Case(
            name, (12, 8), shapes.ellipsoid_patch(1.0, 1.5, 2.0, 0.5), shapes.plane_patch(1.0, 1.0),
            shapes.skew(0.08, 0.05, periodic_s=False), (1.2, 0.9, 1.0), (1.2, 0.9), 1, _disk,
        )
    if name == "strip":
        return Case(
            name, (12, 8), shapes.bent_twisted_cylinder(1.0, 2.0, 3.0, 0.5),
            shapes.cylinder(1.0, 2.0), shapes.skew(0.08, 0.05),
            (1.2, 1.2, 0.9), (1.2, 0.9), 2, _tube,
        )
    if name == "sphere":
        return Case(
            name, 6, shapes.star_sphere(1.0, 0.2, 6, domain="sphere"),
            shapes.sphere(1.0, domain="sphere"), shapes.sphere_twist(0.15, 0.05),
            (1.1, 1.1, 1.1), (1.1, 1.1), 2, _closed,
        )
    raise ValueError(name)
