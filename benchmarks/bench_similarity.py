"""Batch shape similarity: pairs per second, locally and on a Dask LocalCluster (2 workers)."""

from __future__ import annotations

NAME = "similarity"


def unavailable():
    import jaxstrain

    return None if hasattr(jaxstrain, "similarity_matrix") else "jaxstrain.similarity_matrix has not landed"


def run(mode: str = "full", repeats: int = 3) -> list[dict]:
    raise NotImplementedError("similarity benchmark: waiting for jaxstrain.similarity_matrix")
