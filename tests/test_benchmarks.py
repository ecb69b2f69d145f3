"""Smoke test of the benchmark suite at tiny sizes: it runs, writes its files, and its baselines agree.

No timed assertions: speed is reported by `python -m benchmarks`, not tested.
"""

import json

import numpy as np
import pytest

from benchmarks import bench_align, bench_grid, bench_locate, bench_mesh, bench_param
from benchmarks.numpy_strain import igl_mesh_strain, numpy_mesh_strain
from benchmarks.problems import RADIAL, tube_mesh
from benchmarks.run import main, run_suite


def test_numpy_and_igl_baselines_agree_with_each_other():
    V_ref, V_def, F = tube_mesh(300)
    rng = np.random.default_rng(0)
    V_def = V_def + 0.01 * rng.standard_normal(V_def.shape)
    a, b = numpy_mesh_strain(V_ref, V_def, F), igl_mesh_strain(V_ref, V_def, F)
    for key in ("E1", "E2", "energy", "J"):
        np.testing.assert_allclose(a[key], b[key], atol=1e-10, err_msg=key)
    # axial directions: equal up to sign
    np.testing.assert_allclose(np.abs(np.sum(a["dir1"] * b["dir1"], -1)), 1.0, atol=1e-6)


def test_tube_mesh_baseline_has_the_analytic_hoop_strain():
    V_ref, V_def, F = tube_mesh(2000)
    E1 = numpy_mesh_strain(V_ref, V_def, F)["E1"]
    # the twist adds shear, so E1 is at least the hoop strain of a secant polygon
    assert np.median(E1) > 0.5 * (RADIAL**2 - 1) - 1e-3


@pytest.mark.parametrize("bench", [bench_mesh, bench_grid, bench_locate, bench_align])
def test_benchmark_rows_are_complete_and_baselines_match(bench):
    if hasattr(bench, "unavailable") and bench.unavailable():
        pytest.skip(bench.unavailable())
    rows = bench.run("tiny", repeats=1)
    assert "float32" in {r["precision"] for r in rows}
    for r in rows:
        assert r["median_s"] > 0 and np.isfinite(r["throughput"])
        assert r["baseline"] or r["speedup"], r["case"]
        if "max_abs_diff_E" in r:  # baseline vs jaxstrain on the same input
            assert r["max_abs_diff_E"] < (1e-3 if r["precision"] == "float32" else 1e-8), r
        if "agreement_with_trifinder" in r:  # same triangle as matplotlib for covered points
            assert r["agreement_with_trifinder"] > 0.999, r


def test_parameterisation_benchmark_rows():
    rows = bench_param.run("tiny", repeats=1)  # NumPy/SciPy, float64
    assert {r["case"] for r in rows} == {
        "harmonic map (balance=False)",
        "even map: harmonic + balance_uv",
    }
    for r in rows:
        assert r["median_s"] > 0 and r["cpu_s"] > 0 and (r["baseline"] or r["speedup"])
        if not r["baseline"]:  # the balanced map is even (the harmonic one is not)
            assert r["cell_share_max_24x20"] < 4.0 < [b for b in rows if b["baseline"]][0][
                "cell_share_max_24x20"
            ], r


def test_run_suite_writes_table_json_and_plot(tmp_path):
    lines = []
    res = run_suite(["mesh_strain"], "tiny", 1, tmp_path, echo=lines.append)
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["machine"]["cores_usable"] >= 1 and data["machine"]["jax"]
    assert len(data["rows"]) == len(res["rows"]) > 0
    assert (tmp_path / "scaling.png").stat().st_size > 0
    assert any(line.startswith("| mesh_strain |") for line in "\n".join(lines).splitlines())


def test_cli_rejects_unknown_benchmark():
    with pytest.raises(SystemExit):
        main(["--only", "no-such-benchmark"])


def _numpy_relax_problem(ns=12, nt=8):
    from benchmarks.problems import grid_surfaces
    from benchmarks.scipy_relax import NumpyRelax

    (ref, dfm), (f, g) = grid_surfaces()
    return (ref, dfm), NumpyRelax(f, g, ns, nt)


def test_numpy_relax_baseline_makes_the_stretched_cylinder_uniform():
    from benchmarks.problems import AXIAL, RADIAL

    _, R = _numpy_relax_problem()
    _, info = R.run()
    E_exact = ((RADIAL**2 - 1) / 2) ** 2 + ((AXIAL**2 - 1) / 2) ** 2
    assert info["variation"][-1] < 1e-4 * info["variation"][0]
    assert abs(info["energy"][-1] - E_exact) < 1e-3 * E_exact
    assert info["iterations"] < 60


@pytest.mark.slow
def test_numpy_relax_baseline_runs_the_same_iteration_as_jaxstrain():
    import jaxstrain

    if not hasattr(jaxstrain, "relax"):
        pytest.skip("jaxstrain.relax has not landed")
    (ref, dfm), R = _numpy_relax_problem()
    res = jaxstrain.relax(ref, dfm, grid=(R.ns, R.nt), throw=False)
    _, info = R.run()
    # same local step (first energy), same fixed point, similar iteration counts
    np.testing.assert_allclose(float(res.history.energy[0]), info["energy"][0], rtol=1e-4)
    np.testing.assert_allclose(float(res.history.energy[-1]), info["energy"][-1], rtol=1e-4)
    assert abs(sum(res.iterations) - info["iterations"]) <= 0.3 * info["iterations"]


def test_relax_worker_runs_the_numpy_baseline_in_a_subprocess():
    from benchmarks.bench_relax import worker

    out = worker({"impl": "numpy", "ns": 8, "nt": 5, "iterations": 2})
    assert out["iterations"] == 2 and out["time_s"] > 0 and out["maxrss_mb"] > 0


@pytest.mark.slow
def test_relax_benchmark_tiny_runs_end_to_end():
    from benchmarks import bench_relax

    if bench_relax.unavailable():
        pytest.skip(bench_relax.unavailable())
    rows = bench_relax.run("tiny", repeats=1)
    jax_rows = [r for r in rows if not r["baseline"]]
    assert jax_rows and all(r["maxrss_mb"] > 0 and r["iterations"] >= 1 for r in jax_rows)
    assert any(r["baseline"] for r in rows)


@pytest.mark.slow
def test_sphere_benchmark_rows():
    """The closed-surface rows at tiny sizes: both run, and the relaxed pair lands on the truth."""
    from benchmarks import bench_sphere

    rows = bench_sphere.run("tiny", repeats=1)
    assert [r["benchmark"] for r in rows] == ["sphere", "sphere"]
    relax_row = rows[-1]
    assert relax_row["error_max_of_diameter"] < 0.02 and relax_row["result"] in (0, 4)
