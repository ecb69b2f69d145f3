"""Triangle (or quad) meshes as surfaces on the parameter domain: `MeshSurface`."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._surfaces._domain import grid_points
from .._surfaces._surface import AbstractSurface
from ._checks import check_mesh, check_uv, check_uv_triangles, triangulate, unwrap_triangles
from ._locate import TriangleGrid, build_grid, locate_flat


class MeshSurface(AbstractSurface):
    """A triangle mesh as a surface `f: [0,1]^2 -> R^3` through per-vertex UV coordinates.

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
      mod 1, when `periodic_s`). `None` computes them (`parameterize`): one
      boundary loop -> harmonic map onto the unit square; two loops (a tube) ->
      periodic strip, `t` from loop 0 to loop 1, `s` around.
    - `periodic_s`: `True` for a tube. With `uv=None`, `None` (default) picks it
      from the topology; with user `uv` it defaults to `False`.
    - `resolution`: buckets per side of the location grid (default ~sqrt(#faces)).
    - `corners`, `t0_vertex`, `weights`: passed on to `parameterize` when `uv=None`.

    Queries outside the UV cover (e.g. `t < 0`, or holes) use the nearest
    candidate triangle with linear extrapolation; `locate` reports them with
    `inside=False`.
    """

    V: Float[Array, "nv 3"]
    F: Int[Array, "nf 3"]
    uv: Float[Array, "nv 2"]
    grid: TriangleGrid
    periodic_s: bool = eqx.field(static=True)

    def __init__(
        self,
        V: Float[ArrayLike, "nv 3"],
        F: Int[ArrayLike, "nf 3"] | Int[ArrayLike, "nf 4"],
        uv: Float[ArrayLike, "nv 2"] | None = None,
        periodic_s: bool | None = None,
        *,
        resolution: int | None = None,
        corners=None,
        t0_vertex: int | None = None,
        weights: str = "cotan",
    ):
        F = triangulate(V, F)
        V_np, F_np = check_mesh(V, F, "V", "F")
        if uv is None:
            from ._param import parameterize

            uv_np, periodic = parameterize(
                V_np,
                F_np,
                periodic_s=periodic_s,
                corners=corners,
                t0_vertex=t0_vertex,
                weights=weights,
            )
        else:
            periodic = bool(periodic_s) if periodic_s is not None else False
            uv_np = check_uv(uv, V_np.shape[0], periodic)
        tri_uv, tri_face = unwrap_triangles(uv_np, F_np, periodic)
        check_uv_triangles(tri_uv, tri_face, "uv" if uv is not None else "computed uv")
        dtype = jnp.result_type(float)
        self.V = jnp.asarray(V_np, dtype=dtype)
        self.F = jnp.asarray(F_np, dtype=jnp.int32)
        self.uv = jnp.asarray(uv_np, dtype=dtype)
        self.grid = build_grid(tri_uv, tri_face, resolution)
        self.periodic_s = periodic

    # -- single point (the AbstractSurface interface; vmapped by callers) -----
    def _point(self, st):
        return _evaluate(self, jnp.asarray(st)[None], True, False)["point"][0]

    def _jacobian(self, st):
        return _evaluate(self, jnp.asarray(st)[None], False, True)["jacobian"][0]

    # -- batched, jitted (eager vmap of the location would dispatch op by op) --
    def __call__(self, st: Float[ArrayLike, "... 2"]) -> Float[Array, "... 3"]:
        """Points `f(st)`, shape `st.shape[:-1] + (3,)`."""
        return _points(self, jnp.asarray(st))

    def jacobian(self, st: Float[ArrayLike, "... 2"]) -> Float[Array, "... 3 2"]:
        """Jacobians `[df/ds, df/dt]` (constant per triangle), shape (..., 3, 2)."""
        return _jacobians(self, jnp.asarray(st))

    def point_and_jacobian(self, st):
        """`(f(st), Jf(st))` in one pass."""
        return _points_and_jacobians(self, jnp.asarray(st))

    # -- public -------------------------------------------------------------
    def locate(
        self, st: Float[ArrayLike, "... 2"]
    ) -> tuple[Int[Array, "..."], Float[Array, "... 3"], Bool[Array, "..."]]:
        """Where parameter points fall on the mesh.

        **Returns:** `(face, bary, inside)`: face index into `self.F` (...,),
        barycentric coordinates (..., 3) with respect to `self.F[face]` (they sum
        to 1; negative entries mean linear extrapolation), and `inside` (...,),
        `False` where `st` lies outside the mesh's UV cover (then `face` is the
        nearest candidate triangle).
        """

        return _locate_batch(self, jnp.asarray(st))

    def to_grid_surface(self, shape: tuple[int, int] | None = None):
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

        **Returns:** `GridSurface(points, periodic_s)`.
        """
        from .._surfaces._gridsurface import GridSurface

        if shape is None:
            J = np.asarray(self.jacobian(np.asarray(self.uv)))
            ls, lt = np.median(np.linalg.norm(J, axis=-2), axis=0)  # 3D length per unit s, t
            n = max(len(self.uv) / 2.0, 32.0)
            ms = max(int(round(np.sqrt(n * ls / lt))), 8)
            mt = max(int(round(n / ms)), 4)
            shape = (ms, mt)
        ms, mt = (int(x) for x in shape)
        if ms < 3 or mt < 2:
            raise ValueError(f"shape must be (ms >= 3, mt >= 2), got {shape}")
        st = grid_points(ms, mt, self.periodic_s)
        return GridSurface(self(st), periodic_s=self.periodic_s)

    @property
    def n_faces(self) -> int:
        """Number of triangles."""
        return self.F.shape[-2]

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
        return eqx.tree_at(lambda m: m.V, self, jnp.asarray(V, dtype=self.V.dtype))


def _evaluate(mesh, st, want_point: bool, want_jacobian: bool):
    """Batch evaluation on the flattened points: locate once, then interpolate."""
    batch = st.shape[:-1]
    x = st.reshape(-1, 2).astype(mesh.grid.data.dtype)
    if mesh.periodic_s:
        x = x.at[:, 0].set(jnp.mod(x[:, 0], 1.0))
    tri, bary, inside = locate_flat(mesh.grid, x)
    face = mesh.grid.tri_id[tri]
    c = mesh.V[mesh.F[face]]  # N, 3 (corners), 3 (xyz)
    out = {
        "face": face.reshape(batch),
        "bary": bary.reshape(batch + (3,)),
        "inside": inside.reshape(batch),
    }
    if want_point:
        b = bary.astype(c.dtype)
        p = b[:, 0:1] * c[:, 0] + b[:, 1:2] * c[:, 1] + b[:, 2:3] * c[:, 2]
        out["point"] = p.reshape(batch + (3,))
    if want_jacobian:
        inv = mesh.grid.data[tri, 6:].astype(c.dtype)  # N, 4: row-major 2x2
        e1, e2 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]  # N, 3
        js = e1 * inv[:, 0:1] + e2 * inv[:, 2:3]  # column d/ds of E @ inv
        jt = e1 * inv[:, 1:2] + e2 * inv[:, 3:4]
        out["jacobian"] = jnp.stack([js, jt], axis=-1).reshape(batch + (3, 2))
    return out


@eqx.filter_jit
def _points(mesh, st):
    return _evaluate(mesh, st, True, False)["point"]


@eqx.filter_jit
def _jacobians(mesh, st):
    return _evaluate(mesh, st, False, True)["jacobian"]


@eqx.filter_jit
def _points_and_jacobians(mesh, st):
    out = _evaluate(mesh, st, True, True)
    return out["point"], out["jacobian"]


@eqx.filter_jit
def _locate_batch(mesh, st):
    out = _evaluate(mesh, st, False, False)
    return out["face"], out["bary"], out["inside"]
