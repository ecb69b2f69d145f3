"""`RepairReport`: what `repair_mesh` changed, and how per-vertex and per-face results map back."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["RepairReport", "consistently_oriented", "identity_report"]

_EMPTY = np.zeros(0, np.int64)


@dataclass(frozen=True, eq=False)
class RepairReport:
    """What `repair_mesh` (and `MeshSurface(..., repair="auto")`) changed, and how to map back.

    **Fields:**

    - `n_vertices_in`, `n_faces_in`, `n_vertices_out`, `n_faces_out`: sizes before and after.
    - `merged_vertices`: exact duplicate vertices merged into their first occurrence.
    - `unreferenced_vertices`: vertices in no face, dropped.
    - `dropped_faces`: faces dropped because merging left them with a repeated vertex
      (zero area) or made them exact copies of another face.
    - `reversed_faces`: input faces whose orientation was reversed.
    - `ear_faces`: input faces that were boundary ears.
    - `split_edges`: (#splits, 2) edges split at their midpoints, in the numbering after
      merging; new vertex `n_vertices_out - len(split_edges) + k` is the midpoint of
      `split_edges[k]`.
    - `vertex_map`: (#V_in,) the index in the repaired mesh of each input vertex (`-1`:
      dropped, in no face). Vertices keep their order; without merged or dropped vertices
      `vertex_map` is the identity and the midpoints come after the input's vertices.
    - `face_source`: (#F_out,) the input face each repaired face lies in.
    - `face_bary`: (#F_out, 3, 3) row `k`: barycentric coordinates of corner `k` of the
      repaired face with respect to the corners of its input face `F_in[face_source]`.
    - `corners`: on a disk, the repaired mesh's vertices for the square's corners (ears
      meeting at them are harmless and kept); `None` otherwise.
    - `cap_loops`: the boundary loops closed by `MeshSurface(..., holes=...)` (vertex indices of
      the repaired mesh); vertex `n_vertices_out - len(cap_loops) + k` is the centre (the mean)
      of loop `k`, and the fan faces come last. `cap_owner` (#cap faces, 2): for each fan face
      `(b, a, centre)` the mesh face with the boundary edge `a -> b` and the corner of `a` in it.
      `cap_reason`: why they were capped.
    """

    n_vertices_in: int
    n_faces_in: int
    n_vertices_out: int
    n_faces_out: int
    merged_vertices: int = 0
    unreferenced_vertices: int = 0
    dropped_faces: int = 0
    reversed_faces: np.ndarray = field(default_factory=lambda: _EMPTY)
    ear_faces: np.ndarray = field(default_factory=lambda: _EMPTY)
    split_edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    vertex_map: np.ndarray = field(default_factory=lambda: _EMPTY)
    face_source: np.ndarray = field(default_factory=lambda: _EMPTY)
    face_bary: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    corners: tuple | None = None
    cap_loops: tuple = ()
    cap_owner: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    cap_reason: str = ""

    # value semantics: the report is a static field of `MeshSurface`, so two meshes repaired
    # the same way (or not at all) share one compiled program; compared by a digest
    def __post_init__(self):
        import hashlib

        h = hashlib.sha1()
        h.update(
            repr(
                (self.n_vertices_in, self.n_faces_in, self.n_vertices_out, self.n_faces_out)
                + (self.merged_vertices, self.unreferenced_vertices, self.dropped_faces)
                + (self.corners, self.cap_loops)
            ).encode()
        )
        for a in (self.reversed_faces, self.ear_faces, self.split_edges, self.vertex_map, self.cap_owner):
            h.update(np.ascontiguousarray(a, dtype=np.int64).tobytes())
        h.update(np.ascontiguousarray(self.face_source, dtype=np.int64).tobytes())
        h.update(np.ascontiguousarray(self.face_bary, dtype=float).tobytes())
        object.__setattr__(self, "_digest", h.digest())

    def __eq__(self, other):
        return isinstance(other, RepairReport) and self._digest == other._digest

    def __hash__(self):
        return hash(self._digest)

    @property
    def reoriented_faces(self) -> int:
        """Number of faces whose orientation was reversed."""
        return len(self.reversed_faces)

    @property
    def changed(self) -> bool:
        """`True` if anything was repaired."""
        return bool(
            self.merged_vertices
            or self.unreferenced_vertices
            or self.dropped_faces
            or self.reoriented_faces
            or len(self.split_edges)
            or len(self.cap_loops)
        )

    @property
    def renumbered(self) -> bool:
        """`True` if per-vertex arrays of the repaired mesh need `to_input` to match the input."""
        return self.n_vertices_out != self.n_vertices_in or not np.array_equal(
            self.vertex_map, np.arange(self.n_vertices_in)
        )

    def describe(self) -> str:
        """One line saying what was repaired."""
        parts = []
        if self.merged_vertices:
            vm = self.vertex_map
            first = np.zeros(len(vm), bool)
            first[
                np.unique(np.where(vm >= 0, vm, -1 - np.arange(len(vm))), return_index=True)[1]
            ] = True
            parts.append(
                f"merged {self.merged_vertices} duplicate vertices "
                f"(first {np.flatnonzero(~first)[:5].tolist()})"
            )
        if self.unreferenced_vertices:
            parts.append(f"dropped {self.unreferenced_vertices} vertices in no face")
        if self.dropped_faces:
            parts.append(
                f"dropped {self.dropped_faces} faces left degenerate or doubled by the merge"
            )
        if self.reoriented_faces:
            parts.append(
                f"reversed {self.reoriented_faces} faces to a consistent orientation "
                f"(first {self.reversed_faces[:5].tolist()})"
            )
        if len(self.ear_faces) and not len(self.split_edges):
            parts.append(f"kept {len(self.ear_faces)} boundary ears")
        if len(self.split_edges):
            parts.append(
                f"split {len(self.split_edges)} interior edges of {len(self.ear_faces)} boundary "
                f"ears (faces {self.ear_faces[:5].tolist()}; {len(self.split_edges)} new vertices "
                "at the end)"
            )
        if self.cap_loops:
            parts.append(self.describe_caps())
        if not parts:
            return f"mesh needed no repair ({self.n_vertices_in} vertices, {self.n_faces_in} faces)"
        return (
            "repaired mesh: "
            + ", ".join(parts)
            + f"; {self.n_vertices_in} -> {self.n_vertices_out} "
            f"vertices, {self.n_faces_in} -> {self.n_faces_out} faces"
        )

    def describe_caps(self) -> str:
        """One line saying which boundary loops were capped and why ("" if none)."""
        if not self.cap_loops:
            return ""
        why = f" ({self.cap_reason})" if self.cap_reason else ""
        return (
            f"capped {len(self.cap_loops)} boundary loops{why}: a fan around each loop's centre "
            f"({len(self.cap_loops)} new vertices and {len(self.cap_owner)} faces at the end), so "
            "the closed mesh maps to the sphere; results come back on the input's vertices and "
            "faces (holes='keep' keeps the loops open)"
        )

    def apply(self, V) -> np.ndarray:
        """The same repair for another frame `V` (#V_in by 3) of the input's connectivity:
        merged/dropped vertices as in the repair, midpoints of `split_edges` appended."""
        V = np.asarray(V, dtype=float)
        if V.shape != (self.n_vertices_in, 3):
            raise ValueError(
                f"V must have shape ({self.n_vertices_in}, 3) like the repaired input, got {V.shape}"
            )
        n_kept = self.n_vertices_out - len(self.split_edges) - len(self.cap_loops)
        out = np.empty((n_kept, 3))
        keep = self.vertex_map >= 0
        out[self.vertex_map[keep]] = V[keep]  # duplicates write the same value
        for a, b in self.split_edges:  # in order: a later split may use an earlier midpoint
            out = np.concatenate([out, 0.5 * (out[a] + out[b])[None]])
        if self.cap_loops:  # the caps' centres, as `cap_holes` places them
            out = np.concatenate([out, np.stack([out[list(loop)].mean(axis=0) for loop in self.cap_loops])])
        return out

    def to_input(self, x, fill=np.nan) -> np.ndarray:
        """A per-vertex array `x` (#V_out, ...) of the repaired mesh in the input's numbering
        (#V_in, ...): `x[vertex_map]`, `fill` where an input vertex was dropped."""
        x = np.asarray(x)
        if x.shape[:1] != (self.n_vertices_out,):
            raise ValueError(
                f"x must have {self.n_vertices_out} rows (one per vertex of the repaired mesh), "
                f"got shape {x.shape}"
            )
        keep = self.vertex_map >= 0
        dtype = np.result_type(x.dtype, np.asarray(fill).dtype)
        out = np.full((self.n_vertices_in,) + x.shape[1:], fill, dtype=dtype)
        out[keep] = x[self.vertex_map[keep]]
        return out

    def to_input_faces(self, face, bary) -> tuple[np.ndarray, np.ndarray]:
        """Points given as (face, barycentric) on the repaired mesh, as (input face, barycentric
        coordinates with respect to the input face's corners): the same points. A point on a cap
        (`cap_loops`) moves to the boundary edge it borders (`uncap_points`)."""
        face = np.asarray(face)
        bary = np.asarray(bary)
        if len(self.cap_loops):
            from ._caps import uncap_points

            face, bary, _ = uncap_points(self, face, bary)
        return self.face_source[face], np.einsum("...k,...kj->...j", bary, self.face_bary[face])


def identity_report(nv: int, nf: int) -> RepairReport:
    """The report of a mesh that was not changed."""
    return RepairReport(
        nv,
        nf,
        nv,
        nf,
        vertex_map=np.arange(nv),
        face_source=np.arange(nf),
        face_bary=np.tile(np.eye(3), (nf, 1, 1)),
    )


def consistently_oriented(F) -> bool:
    """`True` if no edge is used twice in the same direction (and none by more than two faces)."""
    F = np.asarray(F)
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    _, cnt = np.unique(he, axis=0, return_counts=True)
    return bool(np.all(cnt == 1))
