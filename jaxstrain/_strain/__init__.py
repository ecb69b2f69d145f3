"""Strain between two surfaces: the strain field, the three point evaluators, per-face mesh strain."""

from ._correspondence import correspondence_strain as correspondence_strain
from ._directional import AxisStrain as AxisStrain
from ._evaluate import sample_circle as sample_circle
from ._evaluate import strain as strain
from ._evaluate import strain_from_points as strain_from_points
from ._field import StrainField as StrainField
from ._field import strain_from_F as strain_from_F
from ._io import write_strain as write_strain
from ._mesh_strain import mesh_principal_strains as mesh_principal_strains
from ._mesh_strain import mesh_strain as mesh_strain
from ._summaries import area_mean as area_mean
from ._summaries import peak as peak
from ._summaries import region_means as region_means
from ._summaries import strain_rate as strain_rate
