"""Per-face strain: jaxstrain.mesh_strain vs vectorised NumPy vs libigl's gradient operator."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._timing import attach_speedups, measure, row
from benchmarks.numpy_strain import igl_mesh_strain, numpy_mesh_strain
from benchmarks.problems import tube_mesh

NAME = "mesh_strain"
TARGET = {"float32": 30e6}  # faces/s, issue 2 (the kernel)
# issue 18: the public, checked calls at 10^6 faces, float32 (NumPy in: within 1.5x of these)
PUBLIC_TARGET = {"principal": 20e6, "full": 6e6}
NUMPY_FACTOR = 1.5
FULL = (1_000, 10_000, 100_000, 1_000_000)
QUICK = (1_000, 10_000)
TINY = (200,)


def _one_precision(sizes, precision, repeats):
    import jaxstrain
    from jaxstrain._strain._mesh_strain import _mesh_principal, _mesh_strain

    dtype = np.float32 if precision == "float32" else np.float64
    rows = []
    for n in sizes:
        V_ref, V_def, F = tube_mesh(n, dtype)
        nf = F.shape[0]
        dev = (jnp.asarray(V_ref), jnp.asarray(V_def), jnp.asarray(F))
        assert dev[0].dtype == dtype, (dev[0].dtype, dtype)
        kw = {"unit": "faces/s", "precision": precision}
        t = measure(_mesh_principal, *dev, repeats=repeats)
        rows.append(row(NAME, "jaxstrain principal strains E1, E2 (jit, device arrays)", nf, t,
                        target=TARGET.get(precision), **kw))
        t = measure(_mesh_strain, *dev, repeats=repeats)
        rows.append(row(NAME, "jaxstrain full StrainField, 38 values/face (jit, device arrays)",
                        nf, t, **kw))
        # what a user calls: the public functions, checks included (in the same program)
        big = nf >= 500_000 and precision == "float32"
        for fn, what in ((jaxstrain.mesh_principal_strains, "principal"), (jaxstrain.mesh_strain, "full")):
            goal = PUBLIC_TARGET[what] if big else None
            t = measure(fn, *dev, repeats=repeats)
            rows.append(row(NAME, f"jaxstrain.{fn.__name__} (public, checked, device arrays)", nf, t,
                            target=goal, **kw))
            t = measure(fn, V_ref, V_def, F, repeats=repeats)
            rows.append(row(NAME, f"jaxstrain.{fn.__name__} (public, checked, NumPy arrays)", nf, t,
                            target=goal / NUMPY_FACTOR if goal else None, **kw))
        t = measure(numpy_mesh_strain, V_ref, V_def, F, repeats=repeats)
        ref = numpy_mesh_strain(V_ref, V_def, F)
        got = _mesh_strain(*dev)
        err = float(max(np.abs(ref["E1"] - np.asarray(got.E1)).max(),
                        np.abs(ref["E2"] - np.asarray(got.E2)).max()))
        rows.append(row(NAME, "numpy (vectorised)", nf, t, baseline=True,
                        max_abs_diff_E=err, **kw))
        if precision == "float64":
            t = measure(igl_mesh_strain, V_ref, V_def, F, repeats=repeats)
            ref = igl_mesh_strain(V_ref, V_def, F)
            err = float(np.abs(ref["E1"] - np.asarray(got.E1)).max())
            rows.append(row(NAME, "libigl grad operator (float64)", nf, t, baseline=True,
                            max_abs_diff_E=err, **kw))
    return rows


def run(mode: str = "full", repeats: int = 7) -> list[dict]:
    """Rows for float32 and float64 at the sizes of `mode` ("full", "quick", "tiny")."""
    sizes = {"full": FULL, "quick": QUICK, "tiny": TINY}[mode]
    rows = _one_precision(sizes, "float32", repeats)
    with jax.enable_x64(True):
        rows += _one_precision(sizes, "float64", repeats)
    attach_speedups(rows, "numpy (vectorised)", "numpy")
    igl = [r for r in rows if r["case"].startswith("libigl")]
    for r in rows:  # libigl is float64 only: compare every row with it at the same size
        for b in igl:
            if b["size"] == r["size"] and r is not b:
                r.setdefault("speedup", {})["libigl"] = b["median_s"] / r["median_s"]
    return rows
