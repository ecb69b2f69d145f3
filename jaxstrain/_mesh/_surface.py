"""Triangle (or quad) meshes as surfaces on the parameter domain (square, strip or sphere): `MeshSurface`."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._surfaces._domain import grid_points
from .._surfaces._surface import AbstractSurface
from .._util.arrays import device_array
from .._util.compile import glue_compile_options
from .._util.programs import stored_jit
from ._arrays import mesh_arrays
from ._checks import check_mesh, check_uv, check_uv_triangles, triangulate, unwrap_triangles
from ._locate import TriangleGrid, build_grid, locate_flat
from ._repair_report import RepairReport
from ._sphere_surface import evaluate_sphere, interpolated
from ._surface_input import (
    _capped,
    _centred,
    _check_st,
    _renumber,
    _repaired,
    _sphere_input,
    capped_fields,
    sphere_uv,
)


class MeshSurface(AbstractSurface):
    """A triangle mesh as a surface `f: D -> R^3` through per-vertex parameter coordinates.

    `D` (`self.domain`) is the unit square for a disk, the periodic strip for an open tube and
    the unit sphere for a closed genus-0 mesh (parameter points are then unit 3-vectors and
    `uv` is #V by 3; the Jacobian is taken in the canonical tangent frame of the sphere).

    Evaluating at `st` locates the UV triangle holding `st` (bucket grid, built
    once, usable under `jit`/`vmap`) and interpolates `V` barycentrically; the
    Jacobian `[df/ds, df/dt]` is constant per triangle. Two meshes of one object
    with different vertex counts and connectivity correspond through the
    parameter domain. All array data (`V`, `F`, `uv`, `grid`) are pytree leaves:
    pass meshes into `jax.jit`, differentiate with respect to `V`
    (`eqx.filter_grad`), `jax.vmap` over meshes of equal array shapes (e.g.
    `with_vertices` of one template).

    **Arguments:**

    - `V`: #V by 3 vertex positions (any length unit).
    - `F`: #F by 3 triangles, or #F by 4 quads (split into two triangles each,
      along the shorter diagonal; `self.F` holds the triangles).
    - `uv`: #V by 2 parameter coordinates in `[0,1]^2` (`s` any real, taken
      mod 1, when `periodic_s`), or #V by 3 unit vectors (a bijective map onto the
      sphere, no flipped triangle). `None` computes them: one boundary loop ->
      harmonic map onto the unit square; two loops (a tube) -> periodic strip, `t`
      from loop 0 to loop 1, `s` around (`parameterize`); no boundary (closed,
      connected, manifold, genus 0) -> the unit sphere, a conformal map balanced
      to near-equal area (`sphere_parameterization`).
    - `periodic_s`: `True` for a tube. With `uv=None`, `None` (default) picks it
      from the topology; with user `uv` it defaults to `False`.
    - `resolution`: buckets per side of the location grid (default ~sqrt(#faces)).
    - `corners`, `t0_vertex`, `weights`: passed on to `parameterize` when `uv=None`
      (vertex indices of the input; `weights` also to the spherical map; `corners` and
      `t0_vertex` are for open meshes).
    - `balance`: with `uv=None`, `True` (default) re-maps the harmonic map so that
      equal areas of the surface get near-equal areas of the domain (fold-free, the
      boundary kept on the domain's boundary; see `parameterize`), which a relaxation
      grid needs on surfaces whose harmonic map is very uneven (a two-valve ventricle:
      largest cell of a 24x20 grid 99x its even share -> 1.2x); `False` keeps the
      harmonic map. `distortion()` reports either.
    - `repair`: `"auto"` (default) repairs what mesh files often have and a
      parameterisation cannot take (`repair_mesh`): exact duplicate vertices are merged
      (and vertices in no face dropped), the face orientation made consistent, and
      boundary ears (faces with all three vertices on one boundary loop) split at an
      interior edge's midpoint (new vertices appended); a one-line warning says what was
      done and `self.repair` (a `RepairReport`) records it. `"refuse"` raises a
      `ValueError` naming the faces or vertices instead. With a user `uv` only the
      orientation is repaired (merging or splitting would renumber the vertices `uv`
      refers to). Vertex `i` of the input is vertex `self.vertex_map[i]` of the mesh
      (the identity unless vertices were merged or dropped); per-vertex arrays of the
      mesh map back with `self.repair.to_input(x)`.
    - `holes`: what to do with boundary loops. `"auto"` (default): a tube (two loops) whose strip
      parameterisation has needle cells somewhere (`strip_spread` above 1000: the raw two-valve
      LV's mitral and aortic rings side by side give 1370-2490, which no strip grid can follow)
      and any mesh with more than two loops (the epicardium's valve openings) are capped;
      disks, other tubes and any call that gives `uv`, `periodic_s`, `corners` or `t0_vertex`
      keep their loops. `"cap"`: every loop is closed by a fan around its centre (one vertex
      appended per loop, the fan faces after the input's) and the closed mesh maps to the
      sphere. `"keep"`: never cap. A warning says what was capped and why, and `self.repair`
      records it (`cap_loops`): `transfer_correspondence` and `repair.to_input_faces` give
      points on a cap back on the input's faces (moved to the boundary edge they border), and
      `with_input_vertices` places the centres of another frame. `self.holes` is what was
      decided: `"cap"`, `"keep"`, or `"auto"` for a tube `"auto"` kept on the strip, which
      `relax` relaxes again capped (`capped()`) when its strip relaxation is not accepted.

    Queries outside the UV cover (e.g. `t < 0`, or holes) use the nearest
    candidate triangle with linear extrapolation; `locate` reports them with
    `inside=False`.

    **Coordinates far from the origin:** when the vertices lie far from 0
    compared with their extent (`max |V| > 16 x extent`, e.g. a stage offset of
    1e6 on a cell of size 1e4), float32 would round away their differences, so
    they are centred in float64 first: `origin` (a tuple of 3 floats, else
    `None`) is then subtracted, and `V`, points `mesh(st)` and `to_grid_surface`
    are relative to it (strain is unchanged by translation; `relax` and
    `transfer_correspondence` add `origin` back to the positions they return).
    A `PrecisionWarning` says when the float type still cannot represent the
    mesh (edges shorter than about 1e-4 of the coordinates' size in float32, or
    sizes whose fourth power overflows): enable `jax_enable_x64`.

    **Transformations:** the constructor (checks, parameterisation, location grid)
    needs concrete arrays. The methods (`__call__`, `jacobian`, `point_and_jacobian`,
    `normal`, `frame`, `locate`, `with_vertices`, `to_grid_surface(shape)`) work under
    `jax.jit`, `jax.grad` (with respect to `V`) and `jax.vmap`; when traced they check
    shapes only (`with_vertices` checks the new vertices eagerly when concrete).
    """

    V: Float[Array, "nv 3"]
    F: Int[Array, "nf 3"]
    uv: Float[Array, "nv d"]  # (#V, 3) unit vectors on the sphere
    grid: TriangleGrid  # a SphereLocator on the sphere
    periodic_s: bool = eqx.field(static=True)
    origin: tuple[float, float, float] | None = eqx.field(static=True)
    repair: RepairReport = eqx.field(static=True)
    on_sphere: bool = eqx.field(static=True)
    holes: str = eqx.field(static=True)

    def __init__(
        self,
        V: Float[ArrayLike, "nv 3"],
        F: Int[ArrayLike, "nf 3"] | Int[ArrayLike, "nf 4"],
        uv: Float[ArrayLike, "nv d"] | None = None,
        periodic_s: bool | None = None,
        *,
        resolution: int | None = None,
        corners=None,
        t0_vertex: int | None = None,
        weights: str = "cotan",
        balance: bool = True,
        repair: str = "auto",
        holes: str = "auto",
    ):
        F = triangulate(V, F)
        V_np, F_np, report = _repaired(V, F, repair, uv is not None, corners)
        V_np, F_np = check_mesh(V_np, F_np, "V", "F")
        dtype = jnp.result_type(float)
        V_np, origin = _centred(V_np, F_np, dtype)
        options = dict(periodic_s=periodic_s, corners=corners, t0_vertex=t0_vertex, weights=weights, balance=balance)
        V_np, F_np, report, strip, self.holes = _capped(V_np, F_np, report, holes, uv is not None, options)
        sphere = _sphere_input(uv, F_np, periodic_s, corners, t0_vertex)
        if sphere:
            X, self.grid = sphere_uv(V_np, F_np, report, uv, weights, resolution)
            self.uv = device_array(X, dtype=dtype)
            periodic = False
        else:
            if strip is not None:  # made by holes="auto" to decide (and kept)
                uv_np, periodic = strip
            elif uv is None:
                from ._param import parameterize

                uv_np, periodic = parameterize(
                    V_np,
                    F_np,
                    periodic_s=periodic_s,
                    corners=report.corners,  # the input's corners (or the default), renumbered
                    t0_vertex=None if t0_vertex is None else _renumber(report, t0_vertex, "t0_vertex"),
                    weights=weights,
                    balance=balance,
                )
            else:
                periodic = bool(periodic_s) if periodic_s is not None else False
                uv_np = check_uv(uv, V_np.shape[0], periodic)
            tri_uv, tri_face = unwrap_triangles(uv_np, F_np, periodic)
            check_uv_triangles(tri_uv, tri_face, "uv" if uv is not None else "computed uv")
            self.uv = device_array(uv_np, dtype=dtype)
            self.grid = build_grid(tri_uv, tri_face, resolution)
        self.V = device_array(V_np, dtype=dtype)
        self.origin = origin
        self.F = device_array(F_np, dtype=jnp.int32)
        self.periodic_s = periodic
        self.repair = report
        self.on_sphere = sphere

    # -- single point (the AbstractSurface interface; vmapped by callers) -----
    def _point(self, st):
        return _evaluate(self, device_array(st)[None], True, False)["point"][0]

    def _jacobian(self, st):
        return _evaluate(self, device_array(st)[None], False, True)["jacobian"][0]

    # -- batched, jitted (eager vmap of the location would dispatch op by op) --
    def __call__(self, st: Float[ArrayLike, "... d"]) -> Float[Array, "... 3"]:
        """Points `f(st)`, shape `st.shape[:-1] + (3,)`."""
        return _points(mesh_arrays(self), _check_st(st, self.on_sphere))

    def jacobian(self, st: Float[ArrayLike, "... d"]) -> Float[Array, "... 3 2"]:
        """Jacobians `[df/ds, df/dt]` (constant per triangle), shape (..., 3, 2)."""
        return _jacobians(mesh_arrays(self), _check_st(st, self.on_sphere))

    def point_and_jacobian(self, st):
        """`(f(st), Jf(st))` in one pass."""
        return _points_and_jacobians(mesh_arrays(self), _check_st(st, self.on_sphere))

    # -- public -------------------------------------------------------------
    def locate(
        self, st: Float[ArrayLike, "... d"]
    ) -> tuple[Int[Array, "..."], Float[Array, "... 3"], Bool[Array, "..."]]:
        """Where parameter points fall on the mesh (`st` (..., 3) unit vectors on the sphere).

        **Returns:** `(face, bary, inside)`: face index into `self.F` (...,),
        barycentric coordinates (..., 3) with respect to `self.F[face]` (they sum
        to 1; negative entries mean linear extrapolation), and `inside` (...,),
        `False` where `st` lies outside the mesh's UV cover (then `face` is the
        nearest candidate triangle).
        """

        return _locate_batch(mesh_arrays(self), _check_st(st, self.on_sphere))

    def to_grid_surface(self, shape: tuple[int, int] | int | None = None):
        """A smooth (`C^2`, bicubic) `GridSurface` through samples of this mesh on a parameter grid.

        The mesh is piecewise flat, so its Jacobian jumps across edges; the
        relaxation's linearisation assumes a continuous one and, measured on two
        triangulations of one cylinder, drifts on raw meshes (median strain
        0 -> 0.03-0.06 in 200 iterations) but not on their `GridSurface`s.
        Relax the smooth surfaces and evaluate strain on either.

        **Arguments:** `shape` `(ms, mt)` samples (grid convention of `relax`:
        periodic `s_i = i/ms`, else `i/(ms-1)`; `t_j = j/(mt-1)`); default about
        `#V / 2` samples, at least 8 x 4, in proportion to the mesh's UV extent
        in 3D.

        **Returns:** `GridSurface(points, periodic_s)`. On the sphere (a closed mesh): a
        `SphereGridSurface`, one bicubic patch per cube face, `shape` an integer `m` (samples
        per patch side inside its face; default about `#V / 2` samples in all).

        One compiled program samples the mesh (and one computes the default
        shape). Under `jax.jit`/`jax.vmap`/`jax.grad` pass `shape` (the default
        depends on the mesh's values; `ValueError` otherwise); it is then
        differentiable with respect to `V` (`GridSurface` skips its value checks
        on traced points).
        """
        from .._surfaces._gridsurface import GridSurface

        if self.on_sphere:  # one bicubic patch per cube face, about #V / 2 samples in all
            from .._surfaces._sphere_gridsurface import GHOST, SphereGridSurface

            m = int(shape) if shape is not None else max(int(round(np.sqrt(len(self.uv) / 12.0))), 8)
            return SphereGridSurface.from_surface(self, m + 2 * GHOST)
        if shape is None:
            if isinstance(self.uv, jax.core.Tracer) or isinstance(self.V, jax.core.Tracer):
                raise ValueError(
                    "to_grid_surface: under jax.jit/jax.vmap/jax.grad pass shape=(ms, mt) "
                    "(the default shape depends on the mesh's values)"
                )
            ls, lt = (float(x) for x in _uv_lengths(self))  # 3D length per unit s, t
            n = max(len(self.uv) / 2.0, 32.0)
            ms = max(int(round(np.sqrt(n * ls / lt))), 8)
            mt = max(int(round(n / ms)), 4)
            shape = (ms, mt)
        ms, mt = (int(x) for x in shape)
        if ms < 3 or mt < 2:
            raise ValueError(f"shape must be (ms >= 3, mt >= 2), got {shape}")
        return GridSurface(_grid_samples(self, ms, mt), periodic_s=self.periodic_s)

    @property
    def n_faces(self) -> int:
        """Number of triangles."""
        return self.F.shape[-2]

    @property
    def vertex_map(self) -> np.ndarray:
        """(#V_input,) the mesh vertex of each input vertex (`-1`: dropped, in no face)."""
        return self.repair.vertex_map

    def distortion(self, grid: tuple[int, int] | int = (24, 20)) -> dict:
        """Area and angle distortion of the parameterisation (the map `uv -> 3D`, per face).

        With `s1 >= s2` the singular values of a face's Jacobian and `c` the ratio of the
        total 3D area to the domain's area: area distortion `s1 s2 / c` (1: the face's
        share of the surface equals its share of `D`), angle distortion `s1 / s2` (1:
        conformal).

        **Returns:** a dict of floats: `area_max`, `area_min`, `area_p01`, `area_p99`
        (percentiles weighted by 3D area), `area_log_rms`; `angle_max`, `angle_p99`,
        `angle_median`, `angle_mean`; `cell_share_max`: the largest cell of a relaxation
        grid `grid` (`relax`'s convention) as a multiple of its even share, clipped
        exactly per triangle; `flipped`: faces whose uv orientation is against the majority.
        On the sphere (a closed mesh) the same numbers with spherical areas (`sphere_distortion`):
        `grid` is then the cubed sphere's `n` (an integer; default `relax`'s for this mesh), and
        `cell_share_max` counts each face in the cell nearest its centroid.
        """
        from ._distortion import uv_distortion

        if self.on_sphere:
            from .._surfaces._cubed_sphere import default_sphere_n
            from ._sphere_distortion import sphere_distortion

            n = grid if isinstance(grid, (int, np.integer)) else default_sphere_n(self)
            return sphere_distortion(np.asarray(self.V), np.asarray(self.F), np.asarray(self.uv), n)

        return uv_distortion(
            np.asarray(self.V), np.asarray(self.F), np.asarray(self.uv), self.periodic_s, grid=grid
        )

    def with_vertices(self, V: Float[ArrayLike, "nv 3"]) -> MeshSurface:
        """The same connectivity and UV (so the same correspondence) with new vertex positions.

        Cheap (the location grid is reused) and traceable: use it for frames of
        a sequence with one connectivity, or inside `jax.grad`/`jax.vmap`.
        """
        if not isinstance(V, jax.core.Tracer):
            V_np = np.asarray(V)
            if V_np.shape != tuple(self.V.shape):
                raise ValueError(f"V must have shape {tuple(self.V.shape)}, got {V_np.shape}")
            check_mesh(V_np, np.asarray(self.F), "V", "F")
            if self.origin is not None:  # in float64, before the rounding to V's type
                V = np.asarray(V_np, dtype=np.float64) - np.asarray(self.origin)
        elif self.origin is not None:
            V = V - device_array(self.origin, dtype=V.dtype)
        return eqx.tree_at(lambda m: m.V, self, device_array(V, dtype=self.V.dtype))

    def with_input_vertices(self, V: Float[ArrayLike, "nv_in 3"]) -> MeshSurface:
        """`with_vertices` for a frame in the input's numbering (#V_input by 3): the same
        repair (merged vertices, ear midpoints) applied first, `self.repair.apply(V)`."""
        return self.with_vertices(self.repair.apply(V))

    def capped(self, reason: str = "holes='cap'") -> MeshSurface:
        """This mesh with every boundary loop closed by a fan around its centre, as `holes="cap"`
        caps it (`reason` recorded in `repair.cap_reason`): the repair and `origin` kept, the
        caps added to `repair`, the closed mesh mapped to the sphere (`holes` becomes `"cap"`).
        A closed mesh is returned as it is. `ValueError` if the loops cannot be capped."""
        if self.on_sphere:
            return self
        fields = capped_fields(self, reason)
        mesh = object.__new__(MeshSurface)  # the constructor's fields, without its repair
        for name, value in fields.items():
            object.__setattr__(mesh, name, value)
        return mesh


def _evaluate(mesh, st, want_point: bool, want_jacobian: bool):
    """Batch evaluation on the flattened points: locate once, then interpolate."""
    if mesh.on_sphere:
        return evaluate_sphere(mesh, st, want_point, want_jacobian)
    batch = st.shape[:-1]
    x = st.reshape(-1, 2).astype(mesh.grid.data.dtype)
    if mesh.periodic_s:
        x = x.at[:, 0].set(jnp.mod(x[:, 0], 1.0))
    tri, bary, inside = locate_flat(mesh.grid, x)
    out, c = interpolated(mesh, mesh.grid.tri_id[tri], bary, inside, batch, want_point)
    if want_jacobian:
        inv = mesh.grid.data[tri, 6:].astype(c.dtype)  # N, 4: row-major 2x2
        e1, e2 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]  # N, 3
        js = e1 * inv[:, 0:1] + e2 * inv[:, 2:3]  # column d/ds of E @ inv
        jt = e1 * inv[:, 1:2] + e2 * inv[:, 3:4]
        out["jacobian"] = jnp.stack([js, jt], axis=-1).reshape(batch + (3, 2))
    return out


@stored_jit(compiler_options=glue_compile_options)
def _uv_lengths(mesh):
    """Median 3D length per unit `s` and per unit `t` at the vertices (the default grid shape)."""
    J = _evaluate(mesh, mesh.uv, False, True)["jacobian"]
    return jnp.median(jnp.linalg.norm(J, axis=-2), axis=0)


@stored_jit(compiler_options=glue_compile_options)
def _grid_samples(mesh, ms: int, mt: int):
    """The mesh's points on the `ms x mt` parameter grid (the `relax` grid convention)."""
    st = device_array(grid_points(ms, mt, mesh.periodic_s), mesh.V.dtype)
    return _evaluate(mesh, st, True, False)["point"]


@stored_jit(compiler_options=glue_compile_options)
def _points(mesh, st):
    return _evaluate(mesh, st, True, False)["point"]


@stored_jit(compiler_options=glue_compile_options)
def _jacobians(mesh, st):
    return _evaluate(mesh, st, False, True)["jacobian"]


@stored_jit(compiler_options=glue_compile_options)
def _points_and_jacobians(mesh, st):
    out = _evaluate(mesh, st, True, True)
    return out["point"], out["jacobian"]


@stored_jit(compiler_options=glue_compile_options)
def _locate_batch(mesh, st):
    out = _evaluate(mesh, st, False, False)
    return out["face"], out["bary"], out["inside"]
