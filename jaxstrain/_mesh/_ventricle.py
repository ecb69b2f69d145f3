"""A ventricle surface with two valve rings made into a tube along its long axis.

The LV endocardium of a cardiac model (biv-me, shipped in `jaxstrain/data/heart-bivme`) is an
annulus whose two boundary loops are the mitral and the aortic valve rings, side by side at
the base. Its harmonic strip parameterisation (`MeshSurface(V, F, balance=False).uv`) squeezes the whole
apical pouch into ~0.2% of the parameter domain (measured: on a 16x10 partition one cell holds
30% of the surface, 3 of 160 cells hold half of it), so a relaxation grid cannot resolve it and
`relax` diverges even on the exact self-map. Removing the narrow aorto-mitral bridge (both
valves become one base loop) and cutting out a small apical cap (the second loop) leaves a tube
whose strip parameterisation is even (largest cell 1.7%; notes in `tests/test_relax_heart.py`).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int

from ._checks import check_mesh


def _edge_graph(V, F):
    """Sparse symmetric graph of the mesh edges weighted by their lengths."""
    import scipy.sparse as sp

    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    G = sp.coo_matrix((np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1), (E[:, 0], E[:, 1])), shape=(len(V),) * 2)
    G = G.tocsr()
    return G.maximum(G.T)


def _compact(F, n):
    """The vertices `F` uses and `F` re-indexed to them."""
    used = np.unique(F)
    remap = -np.ones(n, np.int64)
    remap[used] = np.arange(len(used))
    return used, remap[F]


def ventricle_tube(
    V: Float[np.ndarray, "nv 3"],
    F: Int[np.ndarray, "nf 3"],
    bridge: float = 3.0,
    apex_radius: float = 15.0,
) -> tuple[Int[np.ndarray, " nk"], Int[np.ndarray, "nfk 3"]]:
    """Cut a two-valve ventricle surface into a tube along its long axis (no vertices added).

    The faces of the bridge between the two boundary loops (where the geodesic distances to
    the loops sum to less than their minimum plus `bridge`) are removed, so that both valves
    form one base loop, and an apical cap (geodesic radius `apex_radius` around the vertex
    farthest from both loops) is cut out; faces left with all three vertices on a boundary
    ("ears") are removed too. Geodesic distances are along mesh edges, in the units of `V`
    (the shipped heart: millimetres).

    **Arguments:** `V` #V by 3 (any frame: the cut depends only on the geometry of the frame
    you pass, use the reference frame); `F` #F by 3, a manifold annulus (two boundary loops).

    **Returns:** `(keep, F_tube)`: the kept vertex indices (#K,) and the tube's faces
    (#F' by 3) indexing `V[keep]`. Every frame with the same connectivity becomes the same
    tube as `V_frame[keep]`, so vertex i stays the same material point.

    **Raises:** `ValueError` if the mesh does not have exactly two boundary loops, or if
    the result is not a tube (two loops) — e.g. a `bridge` or `apex_radius` so large that the
    cut disconnects the surface.
    """
    from scipy.sparse import csgraph

    from ._param import _boundary_ears, mesh_topology

    V, F = check_mesh(V, F, "V", "F")
    V = np.asarray(V, float)
    for name, value in (("bridge", bridge), ("apex_radius", apex_radius)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive length, got {value!r}")
    loops = mesh_topology(V, F).loops
    if len(loops) != 2:
        raise ValueError(f"F must have exactly two boundary loops (the valve rings), got {len(loops)}")
    G = _edge_graph(V, F)
    dA, dB = (csgraph.dijkstra(G, indices=lp, min_only=True) for lp in loops)
    cut = (dA + dB) < (dA + dB).min() + bridge
    apex = int(np.argmax(np.minimum(dA, dB)))
    cut |= csgraph.dijkstra(G, indices=[apex], min_only=True) < apex_radius
    Fk = F[cut[F].sum(1) < 2]
    fail = (
        f"the cut did not leave a tube; try a smaller bridge={bridge} or apex_radius={apex_radius}"
    )
    for _ in range(20):
        if not len(Fk):
            raise ValueError(f"{fail} (no faces left)")
        used, Fl = _compact(Fk, len(V))
        ears = _boundary_ears(Fk, [used[lp] for lp in mesh_topology(V[used], Fl).loops])
        if not ears.size:
            break
        Fk = np.delete(Fk, ears, axis=0)
    used, Fl = _compact(Fk, len(V))
    topo = mesh_topology(V[used], Fl)
    if len(topo.loops) != 2 or topo.n_components != 1:
        raise ValueError(f"{fail} (got {len(topo.loops)} boundary loops, {topo.n_components} components)")
    return used, Fl
