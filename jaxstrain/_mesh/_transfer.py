"""Correspondence transfer: where the reference mesh's vertices land on the deformed mesh."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._util.arrays import device_array
from .._util.compile import glue_compile_options
from .._util.precision import float64_array, with_origin
from .._util.programs import stored_jit
from ._arrays import mesh_arrays
from ._checks import raise_or_error_if
from ._surface import MeshSurface, _evaluate


class MeshCorrespondence(eqx.Module):
    """Corresponding points on the deformed mesh, one per reference vertex.

    Reference vertex `i` (parameter point `reference.uv[i]`) corresponds to the
    deformed-mesh point at parameter `st[i] = phi(reference.uv[i])`, which lies
    in triangle `deformed.F[face[i]]` with barycentric coordinates `bary[i]`
    (`xyz[i] = bary[i] @ deformed.V[deformed.F[face[i]]]`, plus `deformed.origin` if set). `inside[i]` is
    `False` where `st[i]` falls outside the deformed mesh's UV cover (then the
    point is extrapolated linearly from the nearest triangle; `bary` has a
    negative entry).

    With `numbering="input"` (the default of `transfer_correspondence`) row `i` is
    vertex `i` of the reference as it was given (before `MeshSurface`'s repair;
    NaN, face `-1`, `inside=False` for input vertices in no face) and `face`/`bary`
    refer to the deformed mesh's input faces; with `"mesh"` to `reference.V` and
    `deformed.F`. Without repair both are the same. A vertex in no face that the reference kept
    (a user uv is not renumbered) has such a row in both numberings.
    """

    st: Float[Array, "nv d"]  # (nv, 3) unit vectors on the sphere
    face: Int[Array, " nv"]
    bary: Float[Array, "nv 3"]
    xyz: Float[Array, "nv 3"]
    inside: Bool[Array, " nv"]
    numbering: str = eqx.field(static=True, default="mesh")

    def displacement(self, reference: MeshSurface) -> Float[Array, "nv 3"]:
        """`xyz - V`: the displacement of each reference vertex (`V` in this correspondence's
        numbering: `reference.V`, or the input's vertices with `numbering="input"`; both in the
        input coordinates: the meshes' `origin`s added back)."""
        V = with_origin(reference.V, reference)
        if self.numbering == "input":
            V = reference.repair.to_input(np.asarray(V))
        if isinstance(self.xyz, jax.core.Tracer) or isinstance(V, jax.core.Tracer):
            return self.xyz - V
        # on the host in the positions' type: float64 far from the origin (`with_origin`)
        return _same_type(np.asarray(self.xyz) - np.asarray(V), self.xyz)


def transfer_correspondence(
    reference: MeshSurface,
    deformed: MeshSurface,
    phi: Callable | Any | None = None,
    *,
    numbering: str = "input",
) -> MeshCorrespondence:
    """Points on `deformed` corresponding to the vertices of `reference`, through `phi` on D.

    **Arguments:**

    - `reference`, `deformed`: `MeshSurface`s on the same parameter domain
      (any connectivity and vertex counts).
    - `phi`: the correspondence map on the parameter domain, reference ->
      deformed: a callable taking (N, 2) parameter points to (N, 2) (on the sphere
      unit vectors (N, 3) to (N, 3)), e.g.
      `RelaxResult.map` from `relax` (a `RelaxResult` itself is accepted), or
      `None` for the identity (the initial correspondence).
    - `numbering`: `"input"` (default): one row per vertex of the reference as it was
      given to `MeshSurface` (its repair, if any, undone: `reference.vertex_map`), faces
      and barycentric coordinates of the deformed mesh's input faces; `"mesh"`: rows of
      `reference.V`, faces of `deformed.F`. On a mesh capped by `MeshSurface(holes=...)`,
      `"input"` gives no rows for the caps' centres, and a point on a cap of `deformed` is
      moved to the boundary edge it borders (its face an input face, `inside=False`). A
      result of `relax` that capped two `holes="auto"` tubes after their strip relaxation
      (`CappedRelaxResult`) is transferred on the capped meshes it relaxed.
      Where `relax` aligned
      the meshes, its result's `phi` maps onto the aligned mesh
      (`RelaxResult.deformed`), which is then used in place of `deformed` (the
      same vertices and faces); `st` is in its parameters.

    **Returns:** a `MeshCorrespondence` (face index, barycentric coordinates,
    xyz, inside flag per reference vertex). Export it for other tools with
    `write_mesh(path, reference.V, reference.F, point_data={"xyz": c.xyz, ...})`.

    **Checks:** the surfaces' types and domains and `phi`'s output shape always
    (`ValueError`); finite `phi` values in the same compiled program as the
    transfer (`ValueError` naming the vertices on concrete inputs, an
    `equinox.error_if` under `jax.jit`/`jax.vmap`/`jax.grad`). One program:
    works under `jax.jit` and `jax.vmap` (meshes of equal array shapes) and is
    differentiable with respect to the deformed mesh's vertices and `phi`'s arrays
    (the face and barycentric coordinates are piecewise constant / linear in them).
    """
    if not isinstance(reference, MeshSurface) or not isinstance(deformed, MeshSurface):
        raise ValueError(
            "reference and deformed must be MeshSurfaces, got "
            f"{type(reference).__name__} and {type(deformed).__name__}"
        )
    reference, deformed = _capped_pair(reference, deformed, phi)
    if reference.domain != deformed.domain:
        raise ValueError(
            "reference and deformed must share the parameter domain: it is "
            f"{reference.domain!r} and {deformed.domain!r} (periodic_s {reference.periodic_s} and "
            f"{deformed.periodic_s})"
        )
    if numbering not in ("input", "mesh"):
        raise ValueError(f"numbering must be 'input' or 'mesh', got {numbering!r}")
    if phi is not None and not callable(phi):
        if callable(getattr(phi, "map", None)):
            phi = phi.map
        else:
            raise ValueError(f"phi must be callable (st -> st) or None, got {type(phi).__name__}")
    wait_prepared()  # a program compiled ahead (`prepare_transfer`) is in use below
    owner = getattr(phi, "__self__", None)
    deformed = relaxed_surface(deformed, owner)
    if callable(getattr(owner, "map_only", None)) and getattr(phi, "__func__", None) is getattr(type(owner), "map", None):
        phi = owner.map_only().map  # a result's map: the program is keyed by the grid, not the run
    st, face, bary, xyz, inside, bad = _transfer(reference.uv, mesh_arrays(deformed), phi)
    xyz = with_origin(xyz, deformed)  # in the input coordinates (float64 where far from 0)

    def explain():
        rows = np.flatnonzero(~np.all(np.isfinite(np.asarray(st)), axis=1))
        raise ValueError(f"phi gave NaN or inf at reference vertices {rows[:5].tolist()}")

    st, face, bary, xyz, inside = raise_or_error_if(
        (st, face, bary, xyz, inside), bad, ("phi gave NaN or inf at reference vertices",), explain
    )
    st, face, bary, xyz, inside = _unused_rows(reference, st, face, bary, xyz, inside)
    rep_r, rep_d = reference.repair, deformed.repair
    if numbering == "mesh" or not (rep_r.changed or rep_d.changed):  # no renumbering to undo
        return MeshCorrespondence(st=st, face=face, bary=bary, xyz=xyz, inside=inside, numbering=numbering)
    if rep_d.cap_loops:  # points on a cap move to the boundary edge they border, and are outside
        from ._caps import uncap_points

        face, bary, on_cap = uncap_points(rep_d, face, bary)
        V = np.asarray(with_origin(deformed.V, deformed), np.float64)
        moved = np.einsum("nk,nkx->nx", bary, V[np.asarray(deformed.F)[face]])
        xyz = np.where(on_cap[:, None], moved, np.asarray(xyz))
        inside = np.asarray(inside) & ~on_cap
    face, bary = rep_d.to_input_faces(np.asarray(face), np.asarray(bary))
    out = {"st": st, "face": face, "bary": bary, "xyz": xyz, "inside": inside}
    fills = {"face": -1, "inside": False}
    out = {k: rep_r.to_input(np.asarray(v), fills.get(k, np.nan)) for k, v in out.items()}
    out = {k: _same_type(v, xyz) if k == "xyz" else device_array(v) for k, v in out.items()}
    return MeshCorrespondence(**out, numbering="input")


def _unused_rows(reference, st, face, bary, xyz, inside):
    """Rows of reference vertices in no face (kept where `MeshSurface` did not renumber, e.g.
    with a user uv): NaN, face -1, `inside=False`, as for the input's unused vertices; a vertex
    with a uv but in no face has no point on the surface to carry."""
    import jax
    import jax.numpy as jnp

    F = reference.F
    if not isinstance(F, jax.core.Tracer):
        used = np.zeros(np.shape(st)[0], bool)
        used[np.asarray(F).ravel()] = True
        if used.all():  # (every mesh MeshSurface renumbered)
            return st, face, bary, xyz, inside
    else:
        used = jnp.zeros(jnp.shape(st)[0], bool).at[F.ravel()].set(True)
    nan = lambda x: jnp.where(used[:, None], x, jnp.nan)  # noqa: E731
    if isinstance(xyz, np.ndarray):  # float64 positions (`with_origin`) stay float64
        xyz = np.where(np.asarray(used)[:, None], xyz, np.nan)
    else:
        xyz = nan(xyz)
    return nan(st), jnp.where(used, face, -1), nan(bary), xyz, inside & used


def _same_type(value: np.ndarray, like):
    """`value` as a JAX array of `like`'s float type: float64 stays float64 (`with_origin`'s
    positions) also where `jax_enable_x64` is off."""
    if like.dtype == np.float64:
        return float64_array(value)
    return device_array(value)


@stored_jit(compiler_options=glue_compile_options)
def _transfer(uv, deformed, phi):
    """The transfer as one program: `phi` at the reference's `uv`, location and interpolation on
    `deformed` (its `MeshArrays`), and whether `phi` gave non-finite points."""
    st = uv if phi is None else device_array(phi(uv)).astype(uv.dtype)
    if st.shape != uv.shape:
        raise ValueError(
            f"phi must map (N, 2) points to (N, 2), got {tuple(st.shape)} for {uv.shape}"
        )
    bad = ~jnp.all(jnp.isfinite(st))[None]  # (1,) flags for raise_or_error_if
    st = deformed.wrap(st)
    out = _evaluate(deformed, st, True, False)
    return st, out["face"], out["bary"], out["point"], out["inside"], bad  # relative to its origin


_PREPARING: list[threading.Thread] = []


def prepare_transfer(reference: MeshSurface, deformed: MeshSurface, phi) -> None:
    """Compile the transfer of `reference`'s vertices onto `deformed` through maps like `phi`
    (the same shapes and types: e.g. a `GridMap` of the grid before the relaxation has
    given one) on another thread, while the caller goes on; the next `transfer_correspondence`
    waits for it (`wait_prepared`). The command line prepares it while the mesh sampling and
    the relaxation compile (0.3 s less with an empty cache, LV 000 -> 004, one instrumented
    run). Its one run's result is dropped; an error is left for the real call to report."""

    def work():
        try:
            _transfer(reference.uv, mesh_arrays(deformed), phi)
        except Exception:  # noqa: BLE001 - the real call reports what is wrong
            pass

    thread = threading.Thread(target=work, name="prepare transfer", daemon=True)
    thread.start()
    _PREPARING.append(thread)


def wait_prepared() -> None:
    """Wait for the transfers `prepare_transfer` started."""
    while _PREPARING:
        _PREPARING.pop().join()


def _capped_pair(reference, deformed, phi):
    """The capped meshes a result of `relax` relaxed in place of the strip meshes it was given
    (`CappedRelaxResult`: `holes="auto"` tubes relaxed again capped, or the one of them that
    `holes="auto"` kept on the strip capped as the other), else the two as given."""
    result = getattr(phi, "__self__", phi)
    capped = getattr(result, "reference", None), getattr(result, "deformed", None)
    given = (reference, deformed)
    if (not getattr(result, "holes", "") or all(getattr(m, "on_sphere", False) for m in given)
            or not all(isinstance(m, MeshSurface) for m in capped + given)):
        return given
    if all(c.repair.n_vertices_in == m.repair.n_vertices_in for c, m in zip(capped, given, strict=True)):
        return capped  # made from these inputs
    return given


def relaxed_surface(deformed, result):
    """The mesh a `RelaxResult`'s `phi` maps onto, where `relax` aligned `deformed` (the same
    vertices and faces, other uv); else `deformed`."""
    from ._align import same_faces

    surface = getattr(result, "deformed", None)
    if not isinstance(surface, MeshSurface) or surface is deformed:
        return deformed
    if same_faces(surface, deformed) and np.array_equal(np.asarray(surface.V), np.asarray(deformed.V)):
        return surface
    return deformed
