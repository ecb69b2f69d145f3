"""The parameter domain's grid convention, one function for every grid of the package."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._util.arrays import device_array


def grid_points(ns: int, nt: int, periodic_s: bool = False) -> np.ndarray:
    """Grid points `st` (ns, nt, 2) as a float64 NumPy array, without checks.

    A surface periodic in `s` (a tube) has `s_i = i / ns` (no duplicate seam
    column), otherwise `s_i = i / (ns - 1)`; always `t_j = j / (nt - 1)`.
    """
    s = np.arange(ns) / (ns if periodic_s else ns - 1)
    t = np.arange(nt) / (nt - 1)
    return np.stack(np.meshgrid(s, t, indexing="ij"), axis=-1)


def parameter_grid(ns: int, nt: int, periodic_s: bool = False, dtype=None) -> Float[Array, "ns nt 2"]:
    """Grid points `st` of shape (ns, nt, 2) with the package's grid convention.

    **Arguments:**

    - `ns`, `nt`: number of points along `s` and `t` (each >= 3).
    - `periodic_s`: `True` for a tube: `s_i = i / ns`, otherwise `s_i = i / (ns - 1)`.
    - `dtype`: floating dtype (default: JAX's default float).

    **Returns:** `st[i, j] = (s_i, t_j)`, `t_j = j / (nt - 1)`.
    """
    for name, n in (("ns", ns), ("nt", nt)):
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 3:
            raise ValueError(f"grid: {name} must be an integer >= 3, got {n!r}")
    dtype = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)
    # converted by NumPy: a transfer, no conversion program to compile
    return device_array(grid_points(ns, nt, periodic_s).astype(dtype), dtype=dtype)
