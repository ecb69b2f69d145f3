"""How `relax` assembles its `RelaxResult` (with its `RelaxHistory`), on every domain."""

from __future__ import annotations

import jax.numpy as jnp

from .._util.arrays import device_array
from ._types import RelaxHistory, RelaxResult


def assemble(grid, phi, measured, record, converged, code, *, rotation=None, alignment=None, surface=None):
    """The `RelaxResult` of a finished run on `grid` (the finest level): `phi` the grid's
    parameters on the deformed surface (`grid.parameters` of the unknowns, on the sphere with the
    alignment `rotation` applied), `measured` the last level's `before_after`, `record` its
    `LevelRecord`, `surface` the deformed surface `phi` maps onto."""
    before, after, P, Q = measured
    history = RelaxHistory(
        energy=jnp.concatenate([device_array(x) for x in record.energies]),
        variation=jnp.concatenate([device_array(x) for x in record.variations]),
        level=jnp.concatenate([device_array(x) for x in record.levels]),
    )
    return RelaxResult(
        st=grid.st(phi.dtype),
        phi=phi,
        ref_points=P,
        def_points=Q,
        strain_before=before,
        strain_after=after,
        history=history,
        iterations=tuple(record.iterations),
        converged=converged,
        result=code,
        grid=grid,
        rotation=rotation,
        alignment=alignment,
        deformed=surface,
    )
