"""Strain-based shape similarity: pairs, matrices (local devices or Dask), relaxed energy."""

from ._pairs import similarity as similarity
from ._pairs import similarity_matrix as similarity_matrix
