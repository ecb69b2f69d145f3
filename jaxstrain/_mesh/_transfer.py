"""Correspondence transfer: where the reference mesh's vertices land on the deformed mesh."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._surface import MeshSurface


class MeshCorrespondence(eqx.Module):
    """Corresponding points on the deformed mesh, one per reference vertex.

    Reference vertex `i` (parameter point `reference.uv[i]`) corresponds to the
    deformed-mesh point at parameter `st[i] = phi(reference.uv[i])`, which lies
    in triangle `deformed.F[face[i]]` with barycentric coordinates `bary[i]`
    (`xyz[i] = bary[i] @ deformed.V[deformed.F[face[i]]]`). `inside[i]` is
    `False` where `st[i]` falls outside the deformed mesh's UV cover (then the
    point is extrapolated linearly from the nearest triangle; `bary` has a
    negative entry).
    """

    st: Float[Array, "nv 2"]
    face: Int[Array, " nv"]
    bary: Float[Array, "nv 3"]
    xyz: Float[Array, "nv 3"]
    inside: Bool[Array, " nv"]

    def displacement(self, reference: MeshSurface) -> Float[Array, "nv 3"]:
        """`xyz - reference.V`: the displacement of each reference vertex."""
        return self.xyz - reference.V


def transfer_correspondence(
    reference: MeshSurface, deformed: MeshSurface, phi: Callable | Any | None = None
) -> MeshCorrespondence:
    """Points on `deformed` corresponding to the vertices of `reference`, through `phi` on D.

    **Arguments:**

    - `reference`, `deformed`: `MeshSurface`s on the same parameter domain
      (any connectivity and vertex counts).
    - `phi`: the correspondence map on the parameter domain, reference ->
      deformed: a callable taking (N, 2) parameter points to (N, 2), e.g.
      `RelaxResult.map` from `relax` (a `RelaxResult` itself is accepted), or
      `None` for the identity (the initial correspondence).

    **Returns:** a `MeshCorrespondence` (face index, barycentric coordinates,
    xyz, inside flag per reference vertex). Export it for other tools with
    `write_mesh(path, reference.V, reference.F, point_data={"xyz": c.xyz, ...})`.
    """
    if not isinstance(reference, MeshSurface) or not isinstance(deformed, MeshSurface):
        raise ValueError(
            "reference and deformed must be MeshSurfaces, got "
            f"{type(reference).__name__} and {type(deformed).__name__}"
        )
    if reference.periodic_s != deformed.periodic_s:
        raise ValueError(
            "reference and deformed must share the parameter domain: periodic_s is "
            f"{reference.periodic_s} and {deformed.periodic_s}"
        )
    if phi is not None and not callable(phi):
        if callable(getattr(phi, "map", None)):
            phi = phi.map
        else:
            raise ValueError(f"phi must be callable (st -> st) or None, got {type(phi).__name__}")
    uv = reference.uv
    st = uv if phi is None else jnp.asarray(phi(uv), dtype=uv.dtype)
    if st.shape != uv.shape:
        raise ValueError(
            f"phi must map (N, 2) points to (N, 2), got {tuple(st.shape)} for {uv.shape}"
        )
    if not bool(jnp.all(jnp.isfinite(st))):
        bad = np.flatnonzero(~np.all(np.isfinite(np.asarray(st)), axis=1))
        raise ValueError(f"phi gave NaN or inf at reference vertices {bad[:5].tolist()}")
    st = deformed.wrap(st)
    face, bary, inside = deformed.locate(st)
    xyz = deformed(st)
    return MeshCorrespondence(st=st, face=face, bary=bary, xyz=xyz, inside=inside)
