"""The demo's part on the sphere domain: paper Fig. 1's star shape, relaxed on the cubed sphere."""

from __future__ import annotations

import time
from pathlib import Path

import jax
import numpy as np

from .. import shapes
from .._strain._evaluate import strain
from ._common import stats
from ._parts import FIGURES, _fields

AMPLITUDE, LOBES, SCALE = 0.2, 6, 1.2  # the star of Fig. 1; the deformed star is 1.2 times larger
TWIST, TILT = 0.15, 0.05  # the wrong start: a rotation field about z (0.15 z rad), a 0.05 rad tilt
GRID_N = 12  # 6 * 12^2 points; n = 8 and 10 under-resolve the 6 lobes (the map is not recovered)


def _max_error(field, E1, E2) -> dict:
    return {
        "E1": float(np.abs(np.asarray(field.E1) - E1).max()),
        "E2": float(np.abs(np.asarray(field.E2) - E2).max()),
    }


def part_fig1_sphere(out: Path, quick: bool, progress: bool) -> dict:
    """Fig. 1 on the sphere domain: the star mapped onto a star `SCALE` times larger, seen through
    a smooth twist and tilt, relaxed on the cubed sphere back to the exact map (a similarity, so
    its strain is uniform, `(SCALE^2 - 1) / 2`, and it is the relaxation's fixed point). Also the
    analytic strain of sphere -> star at the grid points against its closed form.

    The same grid in quick mode: coarser ones under-resolve the lobes.
    """
    import jaxstrain

    from .._surfaces._surface import reparameterize
    from ._sphere import sphere_figure

    reference = shapes.star_sphere(1.0, AMPLITUDE, LOBES, domain="sphere")
    target = shapes.star_sphere(SCALE, AMPLITUDE, LOBES, domain="sphere")
    deformed = reparameterize(target, shapes.sphere_twist(TWIST, TILT))
    t0 = time.perf_counter()
    result = jaxstrain.relax(reference, deformed, grid=GRID_N, progress=progress, throw=False)
    jax.block_until_ready(result.phi)
    seconds = time.perf_counter() - t0
    st = np.asarray(result.st)
    exact = jax.vmap(shapes.sphere_twist(TWIST, TILT, inverse=True))(result.st)  # the true phi
    truth = np.asarray(target(exact))

    def point_error(phi) -> float:  # max distance from the exact map, over the deformed radius
        return float(np.linalg.norm(np.asarray(target(phi)) - truth, axis=1).max() / SCALE)

    e = (SCALE**2 - 1.0) / 2.0  # both principal strains of the exact map, everywhere
    before, after = _fields(result.strain_before), _fields(result.strain_after)
    path = out / FIGURES["fig1_sphere"]
    sphere_figure(
        path,
        deformed,
        result,
        {"def_points": np.asarray(result.def_points, np.float64)},
        before,
        after,
        1.0,
        f"Fig. 1 on the sphere: star -> star x {SCALE} seen through a twist ({TWIST} z rad) and "
        f"a tilt ({TILT} rad); relaxed on the cubed sphere (n = {GRID_N})",
    )
    # paper Fig. 1 itself, sphere -> star: the analytic evaluator against the closed form
    radial = strain(
        shapes.sphere(1.0, domain="sphere"),
        shapes.star_sphere(1.0, AMPLITUDE, LOBES, domain="sphere"),
        result.st,
    )
    closed = [np.asarray(x) for x in shapes.star_sphere_strain(st, AMPLITUDE, LOBES)]
    return {
        "grid_n": GRID_N,
        "grid_points": int(st.shape[0]),
        "reference": f"star_sphere(1.0, {AMPLITUDE}, {LOBES})",
        "deformed": f"star_sphere({SCALE}, {AMPLITUDE}, {LOBES}) through sphere_twist({TWIST}, {TILT})",
        "analytic_strain": {"E1": e, "E2": e},
        "strain_error_before": _max_error(result.strain_before, e, e),
        "strain_error_after": _max_error(result.strain_after, e, e),
        "max_point_error_over_radius_before": point_error(result.st),
        "max_point_error_over_radius_after": point_error(result.phi),
        "result": int(result.result),
        "message": result.message,
        "converged": bool(result.converged),
        "iterations": list(result.iterations),
        "relax_seconds": seconds,
        "energy_before": stats(before["energy"]),
        "energy_after": stats(after["energy"]),
        "sphere_to_star_analytic": {
            "E1": stats(radial.E1),
            "E2": stats(radial.E2),
            "max_error_vs_closed_form": _max_error(radial, *closed),
        },
        "figures": [str(path)],
    }
