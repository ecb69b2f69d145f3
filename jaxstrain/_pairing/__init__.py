"""Pairing two surfaces for the relaxation: the public `relax`, the set-up of each domain (the
square and strip's alignment and landmarks, the sphere's alignment search, template pairing and
closest-point start), holes capped on a retry, and the uneven-grid warning. Above `_mesh` and
`_relax`: the relaxation engine (`_relax`) knows no meshes."""

from ._api import relax as relax
