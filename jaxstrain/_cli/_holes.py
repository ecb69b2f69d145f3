"""`relax --holes`: open meshes closed by a fan per boundary loop, relaxed on the sphere, and
their outputs given back in the files' vertices and faces."""

from __future__ import annotations

import numpy as np

from .._mesh._caps import STRIP_SPREAD as STRIP_SPREAD  # `--holes auto`'s threshold, the library's
from ._common import InputError, one_line
from ._inputs import MeshInputs, mesh_surfaces


class RepairedMesh:
    """A file's mesh repaired and centred as `MeshSurface` does it, without a parameterisation:
    what capping needs (`V`, `F`, `origin`, `vertex_map`, `repair`) of a mesh that has no
    parameter domain of its own (more than two boundary loops, e.g. the epicardium's four valve
    openings)."""

    domain = "open"

    def __init__(self, V, F):
        import jax.numpy as jnp

        from .._mesh._surface_input import repaired_and_centred

        self.V, self.F, self.origin, self.repair = repaired_and_centred(V, F, jnp.result_type(float))

    @property
    def vertex_map(self) -> np.ndarray:
        return self.repair.vertex_map

    def with_input_vertices(self, V) -> RepairedMesh:
        """Another frame of this template, in the file's numbering: the same repair and, as
        `MeshSurface.with_input_vertices`, the same origin (subtracted in float64, then rounded)."""
        import jax.numpy as jnp

        other = RepairedMesh.__new__(RepairedMesh)
        other.F, other.repair, other.origin = self.F, self.repair, self.origin
        V = np.asarray(self.repair.apply(V), np.float64)
        if self.origin is not None:
            V = V - np.asarray(self.origin)
        other.V = V.astype(jnp.result_type(float))
        return other


def boundary_loops(V, F) -> int:
    """The number of boundary loops of a file's mesh once repaired as `MeshSurface` repairs it
    (0 for a closed one): a file's duplicate vertices (an exporter's seam) would split or join
    loops (a tube with a duplicated seam has one loop as written, two repaired). Quiet: the
    caller's `mesh_surfaces` reports the repair, naming the file."""
    import warnings

    from .._mesh._param import mesh_topology

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh = RepairedMesh(V, F)
    return len(mesh_topology(mesh.V, mesh.F).loops)


def capped_inputs(inputs: MeshInputs) -> MeshInputs:
    """The meshes of `inputs` with every boundary loop closed by a fan (`cap_holes`: one centre
    vertex per loop, appended), as closed `MeshSurface`s on the sphere. What is capped is each
    surface's repaired mesh (duplicates merged, ears split, faces oriented); `file_maps` take
    the files' vertex numbers to it."""
    from .._mesh._closed import cap_holes

    meshes, maps, caps = [], [], []
    for path, surface, (V, _), keep in zip(inputs.paths, inputs.surfaces, inputs.meshes, inputs.keeps, strict=True):
        origin = np.zeros(3) if surface.origin is None else np.asarray(surface.origin, np.float64)
        Vs = (np.asarray(surface.V, np.float64) + origin) / inputs.scale  # back in the file's units
        try:
            V2, F2 = cap_holes(Vs, np.asarray(surface.F))
        except ValueError as err:
            raise InputError(f"{path}: its holes cannot be capped: {one_line(err)}") from err
        meshes.append((V2, F2))
        caps.append(len(V2) - len(Vs))
        to_mesh = np.full(len(V), -1, np.int64)
        to_mesh[keep] = np.asarray(surface.vertex_map)[: len(keep)]
        maps.append(to_mesh)
    out = mesh_surfaces(inputs.paths, meshes)
    out.file_maps, out.capped, out.uncapped = maps, caps, inputs
    return out


def strip_spread(surface) -> float:
    """`_mesh._caps.strip_spread` of a tube's `MeshSurface` (its strip parameterisation)."""
    from .._mesh._caps import strip_spread as spread

    return spread(surface.V, surface.F, surface.uv, surface.periodic_s)


def capped_line(inputs: MeshInputs, why: str) -> list[str]:
    """The line saying that the meshes were closed for the relaxation (none if not); `why`: the
    reason `--holes auto` capped them ("" under `--holes cap`)."""
    if not inputs.capped[0]:
        return []
    why = f"{why}, so " if why else ""
    return [
        f"  holes: {why}each mesh's {inputs.capped[0]} boundary loops were capped (a fan around "
        "each loop's centre) and the closed meshes relaxed on the sphere; vertex outputs are "
        "the file's vertices; the grid covers the caps too (grid_on_cap marks them)"
    ]


def file_faces(uncapped, capped_F, values: dict) -> dict:
    """`face`, `bary`, `xyz` of points on a capped mesh (`capped_F`: its faces, the file's
    repaired faces followed by the cap fans) as points on the file's mesh (`uncapped`: its
    repaired `MeshSurface`). A point on a cap face `(b, a, centre)` moves to its boundary
    edge `a b` along the line from the centre (the ring is where the file's surface ends)."""
    face, bary = values["face"].copy(), values["bary"].copy()
    F0 = np.asarray(uncapped.F)
    on_cap = np.flatnonzero(face >= len(F0))
    if on_cap.size:
        cap = np.asarray(capped_F)[face[on_cap]]  # (b, a, centre)
        w = bary[on_cap, :2] / np.maximum(bary[on_cap, :2].sum(axis=1, keepdims=True), 1e-12)
        # the file face with the directed edge a -> b (the cap's b -> a is its twin)
        owner = {}
        for k in range(3):
            for f, (p, q) in enumerate(zip(F0[:, k].tolist(), F0[:, (k + 1) % 3].tolist(), strict=True)):
                owner[(p, q)] = (f, k)
        for row, (b, a, _), (wb, wa) in zip(on_cap.tolist(), cap.tolist(), w.tolist(), strict=True):
            f, k = owner[(a, b)]
            face[row] = f
            bary[row] = 0.0
            bary[row, k], bary[row, (k + 1) % 3] = wa, wb
    corners = np.asarray(uncapped.V, np.float64)[F0[face]]
    origin = np.zeros(3) if uncapped.origin is None else np.asarray(uncapped.origin, np.float64)
    f, b = uncapped.repair.to_input_faces(face, bary)
    return {"face": f, "bary": b, "xyz": np.einsum("nk,nkx->nx", bary, corners) + origin}
