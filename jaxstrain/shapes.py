"""The paper's test shapes as `ParametricSurface`s, each with its dimensions as arguments.

Parameter conventions: `st` in `[0,1]^2`. Tubes (cylinders, spheres by
longitude) are periodic in `s` (around) with `t` along the axis. `sphere`,
`ellipsoid` and `star_sphere` also exist on the sphere domain (`domain="sphere"`:
parameter points are unit 3-vectors `p`, regular everywhere, no poles). Units
are whatever the dimensions are given in.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from ._surfaces._surface import ParametricSurface, reparameterize
from ._util.arrays import device_array

# a shape parameter: a number, or a 0-d (possibly traced) array, so that jax.grad can take its derivative
Scalar = float | Float[ArrayLike, ""]

TWO_PI = 2.0 * jnp.pi


def plane_patch(width: Scalar = 1.0, height: Scalar = 1.0) -> ParametricSurface:
    """Flat rectangle `(width * s, height * t, 0)`."""

    def fn(st):
        return jnp.stack([width * st[0], height * st[1], jnp.zeros_like(st[0])])

    return ParametricSurface(fn)


def cylinder(radius: Scalar = 1.0, length: Scalar = 2.0) -> ParametricSurface:
    """Open cylinder about z: `(R cos 2 pi s, R sin 2 pi s, L t)`, periodic in `s`.

    A cylinder stretched by `a` radially and `b` axially is `cylinder(a*R, b*L)`.
    """

    def fn(st):
        a = TWO_PI * st[0]
        return jnp.stack([radius * jnp.cos(a), radius * jnp.sin(a), length * st[1]])

    return ParametricSurface(fn, periodic_s=True)


def bent_cylinder(radius: Scalar = 1.0, length: Scalar = 2.0, bend_radius: Scalar = 3.0) -> ParametricSurface:
    """A cylinder of centreline length `length` bent into a torus section of centreline radius `bend_radius`.

    The ring at `t = 0` coincides with that of `cylinder(radius, length)`; the
    bend is in the x-z plane, outer side at `s = 0`. Compared with the straight
    cylinder the axial stretch is `1 + (radius / bend_radius) cos(2 pi s)` and the
    circumferential stretch 1.
    """

    def fn(st):
        alpha = TWO_PI * st[0]
        theta = length * st[1] / bend_radius
        rho = bend_radius + radius * jnp.cos(alpha)
        return jnp.stack(
            [rho * jnp.cos(theta) - bend_radius, radius * jnp.sin(alpha), rho * jnp.sin(theta)]
        )

    return ParametricSurface(fn, periodic_s=True)


def twisted_cylinder(radius: Scalar = 1.0, length: Scalar = 2.0, twist: Scalar = 0.5) -> ParametricSurface:
    """A cylinder whose rings turn by `twist * t` radians: simple shear `gamma = radius * twist / length`."""

    def fn(st):
        a = TWO_PI * st[0] + twist * st[1]
        return jnp.stack([radius * jnp.cos(a), radius * jnp.sin(a), length * st[1]])

    return ParametricSurface(fn, periodic_s=True)


def bent_twisted_cylinder(
    radius: Scalar = 1.0, length: Scalar = 2.0, bend_radius: Scalar = 3.0, twist: Scalar = 0.5
) -> ParametricSurface:
    """Paper Fig. 9: the cylinder twisted by `twist` radians end to end, then bent."""
    bent = bent_cylinder(radius, length, bend_radius).fn

    def fn(st):
        return bent(jnp.stack([st[0] + twist * st[1] / TWO_PI, st[1]]))

    return ParametricSurface(fn, periodic_s=True)


def _sphere_point(st, axes):
    lon = TWO_PI * st[0]
    colat = jnp.pi * st[1]
    return jnp.stack(
        [
            axes[0] * jnp.sin(colat) * jnp.cos(lon),
            axes[1] * jnp.sin(colat) * jnp.sin(lon),
            axes[2] * jnp.cos(colat),
        ]
    )


def _check_closed_domain(domain):
    if domain not in ("strip", "sphere"):
        raise ValueError(f"domain must be 'strip' (by longitude and colatitude) or 'sphere', got {domain!r}")


def sphere(radius: Scalar = 1.0, domain: str = "strip") -> ParametricSurface:
    """Sphere of `radius`.

    `domain="strip"` (default): by longitude `2 pi s` (periodic) and colatitude `pi t`; the
    poles `t = 0, 1` are singular. `domain="sphere"`: `p -> radius * p` on the unit sphere.
    """
    _check_closed_domain(domain)
    if domain == "sphere":
        return ParametricSurface(lambda p: radius * p, domain="sphere")
    return ParametricSurface(lambda st: _sphere_point(st, (radius, radius, radius)), periodic_s=True)


def ellipsoid(a: Scalar = 1.0, b: Scalar = 1.0, c: Scalar = 1.0, domain: str = "strip") -> ParametricSurface:
    """Ellipsoid `diag(a, b, c)` applied to the unit `sphere(domain=domain)`, same parameterisation."""
    _check_closed_domain(domain)
    if domain == "sphere":
        return ParametricSurface(lambda p: jnp.stack([a * p[0], b * p[1], c * p[2]]), domain="sphere")
    return ParametricSurface(lambda st: _sphere_point(st, (a, b, c)), periodic_s=True)


def _patch_point(st, extent, axes):
    x = (2.0 * st[0] - 1.0) * extent
    y = (2.0 * st[1] - 1.0) * extent
    d = jnp.stack([x, y, jnp.ones_like(x)])
    d = d / jnp.linalg.norm(d)
    return device_array(axes) * d


def sphere_patch(radius: Scalar = 1.0, extent: Scalar = 0.5) -> ParametricSurface:
    """Cap of the sphere around the north pole (0, 0, radius), regular at the pole.

    Central projection of the square `[-extent, extent]^2` at height 1; the pole
    is at `st = (0.5, 0.5)`.
    """
    return ParametricSurface(lambda st: _patch_point(st, extent, (radius, radius, radius)))


def ellipsoid_patch(a: Scalar = 1.0, b: Scalar = 1.0, c: Scalar = 1.0, extent: Scalar = 0.5) -> ParametricSurface:
    """`diag(a, b, c)` applied to `sphere_patch(1, extent)`: the pole region of an ellipsoid."""
    return ParametricSurface(lambda st: _patch_point(st, extent, (a, b, c)))


def star_sphere(
    radius: Scalar = 1.0, amplitude: Scalar = 0.2, lobes: int = 6, domain: str = "strip"
) -> ParametricSurface:
    """Paper Fig. 1: sphere with radius `R (1 + amplitude cos(lobes * lon) sin^2(colat))`.

    Alternating radial expansion (ridges) and compression (creases) around the
    equator, smooth at the poles. Same parameterisation as `sphere(domain=domain)`;
    on the sphere domain the radial factor is written without angles,
    `cos(lobes lon) sin^2(colat) = T_lobes(x / rho) rho^2` (`rho^2 = x^2 + y^2`,
    `T_k` the Chebyshev polynomial), so it is traceable at the poles.
    """
    _check_closed_domain(domain)
    k = int(lobes)
    if domain == "sphere":

        def fn_sphere(p):
            return radius * _star_factor(p, amplitude, k) * p

        return ParametricSurface(fn_sphere, domain="sphere")

    def fn(st):
        unit = _sphere_point(st, (1.0, 1.0, 1.0))
        lon = TWO_PI * st[0]
        colat = jnp.pi * st[1]
        r = radius * (1.0 + amplitude * jnp.cos(lobes * lon) * jnp.sin(colat) ** 2)
        return r * unit

    return ParametricSurface(fn, periodic_s=True)


def _star_factor(p, amplitude: Scalar, lobes: int):
    """`1 + amplitude cos(lobes lon) sin^2(colat)` at a unit vector `p` (3,), without angles."""
    rho2 = p[0] * p[0] + p[1] * p[1]
    pos = rho2 > 1e-30
    rho = jnp.sqrt(jnp.where(pos, rho2, 1.0))
    c = jnp.where(pos, p[0] / rho, 1.0)
    t_prev, t = jnp.ones_like(c), c  # Chebyshev T_0, T_1
    if lobes == 0:
        t = t_prev
    for _ in range(max(lobes - 1, 0)):
        t_prev, t = t, 2.0 * c * t - t_prev
    return 1.0 + amplitude * jnp.where(pos, t, 0.0) * rho2


def skew(amount_s: Scalar = 0.08, amount_t: Scalar = 0.05, periodic_s: bool = True):
    """A smooth reparameterisation `phi` of `[0,1]^2` that is the identity on the rings `t = 0, 1`.

    `phi(s, t) = (s + amount_s sin(pi t) [sin(2 pi s) if not periodic],
    t + amount_t sin(pi t) sin(2 pi s))`. A bijection while
    `amount_t < 1/pi` and `amount_s < 1/(2 pi)`; used to build a wrong initial
    correspondence (paper Fig. 8). Returns a function of one point (2,).
    """

    def phi(st):
        s, t = st[0], st[1]
        bump = jnp.sin(jnp.pi * t)
        ds = amount_s * bump * (1.0 if periodic_s else jnp.sin(2.0 * jnp.pi * s))
        dt = amount_t * bump * jnp.sin(2.0 * jnp.pi * s)
        return jnp.stack([s + ds, t + dt])

    return phi


def skewed(surface: ParametricSurface, amount_s: Scalar = 0.08, amount_t: Scalar = 0.05) -> ParametricSurface:
    """`surface` reparameterised through `skew(...)`: same shape, wrong correspondence."""
    return reparameterize(surface, skew(amount_s, amount_t, surface.periodic_s))


def double_skew(amount_s: Scalar = 0.05, amount_t: Scalar = 0.04):
    """A smooth periodic reparameterisation that is the identity on the rings `t = 0, 1/2, 1`.

    `phi(s, t) = (s + amount_s sin(2 pi t), t + amount_t sin(2 pi t) sin(2 pi s))`;
    a bijection of the periodic strip for these amounts (Jacobian determinant
    >= 1 - 2 pi amount_t - 4 pi^2 amount_s amount_t > 0). Vanishing on the middle
    ring, it lets Fig. 10 pin that ring at its true correspondence.
    """

    def phi(st):
        s, t = st[0], st[1]
        bump = jnp.sin(2.0 * jnp.pi * t)
        return jnp.stack([s + amount_s * bump, t + amount_t * bump * jnp.sin(2.0 * jnp.pi * s)])

    return phi


def star_sphere_strain(p: Float[ArrayLike, "... 3"], amplitude: Scalar = 0.2, lobes: int = 6):
    """Closed-form principal strains `(E1, E2)` of paper Fig. 1, `sphere(R) -> star_sphere(R,
    amplitude, lobes)` on the sphere domain (the radial map `p -> h(p) p`), at unit vectors `p`.

    `C = h^2 I + grad h grad h^T` (`grad` on the unit sphere), so the principal strains are
    `(h^2 + |grad h|^2 - 1) / 2` and `(h^2 - 1) / 2`, with `h = 1 + amplitude cos(lobes lon)
    sin^2(colat)`; independent of `R`. Returns two arrays of shape `p.shape[:-1]`, `E1 >= E2`.
    """
    p = device_array(p)
    colat = jnp.arccos(jnp.clip(p[..., 2], -1.0, 1.0))
    lon = jnp.arctan2(p[..., 1], p[..., 0])
    h = 1.0 + amplitude * jnp.cos(lobes * lon) * jnp.sin(colat) ** 2
    d_colat = 2.0 * amplitude * jnp.cos(lobes * lon) * jnp.sin(colat) * jnp.cos(colat)
    d_lon = amplitude * lobes * jnp.sin(lobes * lon) * jnp.sin(colat)  # (1 / sin colat) d/d lon
    e_grad, e_radial = (h * h + d_colat**2 + d_lon**2 - 1.0) / 2.0, (h * h - 1.0) / 2.0
    return jnp.maximum(e_grad, e_radial), jnp.minimum(e_grad, e_radial)


def _turn(axis: int, angle, p):
    """`p` (3,) turned by `angle` about the coordinate axis `axis`."""
    i, j = [k for k in range(3) if k != axis]
    c, s = jnp.cos(angle), jnp.sin(angle)
    q = [p[0], p[1], p[2]]
    q[i], q[j] = c * p[i] - s * p[j], s * p[i] + c * p[j]
    return jnp.stack(q)


def sphere_twist(twist: Scalar = 0.15, tilt: Scalar = 0.05, inverse: bool = False):
    """A smooth reparameterisation of the unit sphere (the sphere domain's `skew`): a twist about
    z by `twist * z` radians (a rotation field), then a tilt about x by `tilt` radians.

    A bijection for any amounts; `inverse=True` returns its inverse (exact: the twist keeps `z`).
    Used to build a wrong initial correspondence on the sphere. Returns a function of one point
    (3,).
    """
    if inverse:
        return lambda x: (lambda q: _turn(2, -twist * q[2], q))(_turn(0, -tilt, x))
    return lambda p: _turn(0, tilt, _turn(2, twist * p[2], p))
