"""Triangle meshes: checks and topology, parameterisation, `MeshSurface`, I/O, transfer."""

from ._contours import tube_from_contours as tube_from_contours
from ._io import read_mesh as read_mesh
from ._io import write_mesh as write_mesh
from ._ops import face_to_vertex as face_to_vertex
from ._surface import MeshSurface as MeshSurface
from ._transfer import MeshCorrespondence as MeshCorrespondence
from ._transfer import transfer_correspondence as transfer_correspondence
from ._ventricle import ventricle_tube as ventricle_tube
