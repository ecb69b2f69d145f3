"""How `relax` assembles its `RelaxResult` (with its `RelaxHistory`)."""

from __future__ import annotations

import jax.numpy as jnp

from .._util.arrays import device_array
from ._types import RelaxHistory, RelaxResult


def assemble(deformed, st, phi, periodic, measured, energies, variations, level_idx, iterations, converged, code,
             alignment=None, surface=None):
    """The `RelaxResult` of a finished run (`surface`: the deformed surface `phi` maps onto)."""
    before, after, P, Q = measured
    phi_out = deformed.wrap(phi)
    history = RelaxHistory(
        energy=jnp.concatenate([device_array(x) for x in energies]),
        variation=jnp.concatenate([device_array(x) for x in variations]),
        level=jnp.concatenate([device_array(x) for x in level_idx]),
    )
    return RelaxResult(
        st=st,
        phi=phi_out,
        ref_points=P,
        def_points=Q,
        strain_before=before,
        strain_after=after,
        history=history,
        iterations=tuple(iterations),
        converged=converged,
        result=code,
        periodic_s=periodic,
        alignment=alignment,
        deformed=surface,
    )


