"""Triangle meshes: checks, repair and topology, parameterisation, `MeshSurface`, I/O, transfer."""

from ._align import Alignment as Alignment
from ._align import align as align
from ._closed import cap_holes as cap_holes
from ._contours import tube_from_contours as tube_from_contours
from ._io import read_mesh as read_mesh
from ._io import write_mesh as write_mesh
from ._ops import face_to_vertex as face_to_vertex
from ._repair import repair_mesh as repair_mesh
from ._repair_report import RepairReport as RepairReport
from ._surface import MeshSurface as MeshSurface
from ._transfer import MeshCorrespondence as MeshCorrespondence
from ._transfer import transfer_correspondence as transfer_correspondence
from ._ventricle import ventricle_tube as ventricle_tube
