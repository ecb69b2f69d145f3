"""Argument checks of the strain evaluators (`strain`, `sample_circle`, `strain_from_points`)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._surfaces._surface import AbstractSurface
from .._util.arrays import device_array


def _check_pair(reference, deformed):
    if not isinstance(reference, AbstractSurface):
        raise ValueError(
            f"reference must be a ParametricSurface or MeshSurface, got {type(reference).__name__}"
        )
    if not isinstance(deformed, AbstractSurface):
        raise ValueError(
            f"deformed must be a ParametricSurface or MeshSurface, got {type(deformed).__name__}"
        )
    if reference.domain != deformed.domain:
        if "sphere" in (reference.domain, deformed.domain):
            raise ValueError(
                "reference and deformed must share the parameter domain: it is "
                f"{reference.domain!r} for reference and {deformed.domain!r} for deformed (a closed "
                "surface lives on the sphere, an open one on the square or the strip)"
            )
        raise ValueError(
            "reference and deformed must share the parameter domain: periodic_s is "
            f"{reference.periodic_s} for reference and {deformed.periodic_s} for deformed"
        )


def _check_samples(samples):
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 4 or samples % 2:
        raise ValueError(f"samples must be an even integer >= 4, got {samples!r}")
    return int(samples)


def _check_broadcast(radius, st):
    batch = tuple(np.shape(st))[:-1]
    try:
        np.broadcast_shapes(tuple(np.shape(radius)), batch)
        ok = len(np.shape(radius)) <= len(batch)
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(
            f"radius must be a scalar or broadcast to the batch shape {batch} of st, got shape {np.shape(radius)}"
        )


def _check_radius(radius):
    """`radius` as an array; `ValueError` if concrete and not positive finite, `error_if` if traced."""
    if isinstance(radius, jax.core.Tracer):
        r = device_array(radius, jnp.result_type(float))
        return eqx.error_if(r, ~jnp.all(jnp.isfinite(r) & (r > 0)), "radius must be positive and finite")
    try:
        r = np.asarray(radius, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"radius must be a positive number or array, got {radius!r}") from err
    if r.size == 0 or not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise ValueError(f"radius must be positive and finite, got {radius!r}")
    return device_array(r, jnp.result_type(float))
