"""`jaxstrain demo`: figures and summary numbers (quick mode; the full demo is timed in the report)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from jaxstrain._cli._demo import FIGURES, NEEDS_RELAX, PARTS, SUMMARY, relax_available, run_demo
from jaxstrain._cli._main import main

PNG = b"\x89PNG\r\n\x1a\n"


FAST_PARTS = ("fig1", "fig8", "heart")  # every code path: analytic, relax + figure, meshes


@pytest.fixture(scope="module")
def quick_demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    return out, run_demo(out, quick=True, parts=FAST_PARTS)


@pytest.fixture(scope="module")
def quick_demo_all(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo_all")
    return out, run_demo(out, quick=True)


def _check_parts(out, summary, parts):
    done, skipped = set(summary["parts"]), set(summary["skipped"])
    assert done | skipped == set(parts) and not done & skipped
    assert skipped <= NEEDS_RELAX and (not skipped or not relax_available())
    for key in done:
        path = out / FIGURES[key]
        assert path.read_bytes()[:8] == PNG
        assert summary["parts"][key]["figures"] == [str(path)]
    on_disk = json.loads((out / SUMMARY).read_text())
    assert on_disk["parts"].keys() == summary["parts"].keys()


def test_parts_run_or_are_explained(quick_demo):
    _check_parts(*quick_demo, FAST_PARTS)


def test_fig1_star_sphere_values(quick_demo):
    fig1 = quick_demo[1]["parts"]["fig1"]
    # on the equator at a ridge (radius 1.2) and a crease (0.8) the surface is
    # locally a scaled sphere: both principal strains (k^2 - 1) / 2
    for where, k in (("equator_ridge", 1.2), ("equator_crease", 0.8)):
        for e in ("E1", "E2"):
            assert fig1[where][e] == pytest.approx((k**2 - 1) / 2, abs=2e-3)
    assert fig1["E1"]["max"] > 0 > fig1["E2"]["min"]  # stretch and compression both present


def test_heart_numbers(quick_demo):
    heart = quick_demo[1]["parts"]["heart"]
    assert heart["faces"] == 3072
    # area-weighted mean J equals the total area ratio (frame 8 / frame 0, data README: 0.593)
    assert heart["area_weighted_mean_J"] == pytest.approx(heart["total_area_ratio"], rel=1e-5)
    assert heart["total_area_ratio"] == pytest.approx(0.593, abs=1e-3)
    assert heart["E2"]["median"] < 0 and heart["fraction_faces_E2_negative"] > 0.9
    if heart["parameter_domain_view"]:  # the figure says where s and t run anatomically
        t = heart["parameter_directions"]["t"]
        assert t.startswith("t: mitral (0) -> apex (0.") and t.endswith("-> aortic (1)")
        assert "around the LV" in heart["parameter_directions"]["s"]


@pytest.mark.skipif(not relax_available(), reason="needs jaxstrain.relax")
def test_fig8_relaxes_to_identity(quick_demo):
    fig8 = quick_demo[1]["parts"]["fig8"]
    assert fig8["energy_after"]["max"] < 1e-3 * fig8["energy_before"]["max"]
    assert fig8["max_point_error_over_radius"] < 1e-3


@pytest.mark.slow
@pytest.mark.skipif(not relax_available(), reason="needs jaxstrain.relax")
def test_all_parts_quick(quick_demo_all):
    _check_parts(*quick_demo_all, PARTS)
    parts = quick_demo_all[1]["parts"]
    for key in ("fig9", "fig10", "fig12"):
        assert parts[key]["variation_ratio_before_over_after"] > 1.0
    assert parts["fig9"]["mean_energy_outer"] > parts["fig9"]["mean_energy_inner"]
    assert parts["fig10"]["pinned_ring_max_parameter_motion"] < 1e-6
    assert parts["fig10"]["max_parameter_change_by_the_pins"] > 1e-3  # the difference row shows it


@pytest.mark.slow
@pytest.mark.skipif(not relax_available(), reason="needs jaxstrain.relax")
def test_fig1_on_the_sphere_relaxes_back(quick_demo_all):
    """The star through a twist relaxes back to the exact map (measured: max point error 0.14 ->
    5e-5 of the radius, strain within 6e-5 of the analytic 0.22, 41 iterations)."""
    part = quick_demo_all[1]["parts"]["fig1_sphere"]
    assert part["grid_points"] == 6 * part["grid_n"] ** 2
    assert part["result"] == 0 and part["converged"] and part["iterations"][0] > 0
    e = part["analytic_strain"]
    assert e["E1"] == e["E2"] == pytest.approx((1.2**2 - 1) / 2)
    for key in ("E1", "E2"):
        before, after = part["strain_error_before"][key], part["strain_error_after"][key]
        assert before > 0.1 and after < 1e-3 and after < 0.01 * before
        # paper Fig. 1 itself: the analytic evaluator on the cubed sphere against the closed form
        assert part["sphere_to_star_analytic"]["max_error_vs_closed_form"][key] < 1e-4
    assert part["max_point_error_over_radius_before"] > 0.1
    assert part["max_point_error_over_radius_after"] < 1e-3
    assert part["energy_after"]["std"] < 0.01 * part["energy_before"]["std"]
    assert 0 < part["relax_seconds"] <= part["seconds"]


@pytest.fixture(scope="module")
def track_demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo_track")
    return out, run_demo(out, quick=True, parts=("track",))


def test_track_part_finds_the_long_axis_and_thirds():
    from jaxstrain._cli._demo_track import height_regions, long_axis
    from jaxstrain._cli._parts import heart_frame
    from jaxstrain._mesh._io import read_mesh

    V, F = read_mesh(heart_frame(0))
    apex, base = long_axis(V, F)
    length = np.linalg.norm(base - apex)
    assert 60 < length < 120  # an adult LV's endocardial long axis at end-diastole, in mm
    # the apex is the vertex farthest from the base (the centre of the mitral annulus)
    assert np.max(np.linalg.norm(V - base, axis=1)) == pytest.approx(length)
    assert np.min(np.linalg.norm(V - apex, axis=1)) == 0
    regions = height_regions(V, apex, base)
    assert set(np.unique(regions)) == {0, 1, 2}
    height = (V - apex) @ (base - apex) / length**2
    assert height[regions == 0].max() < 1 / 3 <= height[regions == 1].min()
    assert height[regions == 1].max() < 2 / 3 <= height[regions == 2].min()


@pytest.mark.skipif(not relax_available(), reason="needs jaxstrain.relax")
def test_track_part_tracks_the_beat(track_demo):
    out, summary = track_demo
    _check_parts(out, summary, ("track",))
    part = summary["parts"]["track"]
    frames = part["frames"]
    assert frames[0] == 0 and len(frames) == 6 and part["all_converged"]
    assert part["closure_mm"] < 0.5 and part["smoothness_mm"] > 0
    curves = part["curves"]
    assert all(len(curves[k]) == len(frames) for k in ("E1", "E2", "J", "E_ll", "E_cc"))
    assert curves["E1"][0] == pytest.approx(0, abs=1e-6)  # the reference frame
    # end-systole: the smallest cavity surface near frame 8, where the LV shortens and narrows
    assert frames[int(np.argmin(curves["J"]))] == 8 and part["peaks"]["J"]["time_to_peak"] == 8
    assert part["peaks"]["E_ll"]["value"] < -0.05 and part["peaks"]["E_cc"]["value"] < -0.05
    assert set(part["regional_peaks_E_ll"]) == {"apical", "mid", "basal"}
    assert len(part["regional_E_ll"]) == len(frames) and len(part["regional_E_ll"][0]) == 3
    assert min(part["regions"]["vertices"]) > 0
    assert max(part["median_distance_from_template_mm"]) < 2.5
    assert 60 < part["axis"]["length_mm"] < 120  # an adult LV's long axis, in mm


def test_cli_parts_are_the_demo_parts():
    from jaxstrain._cli._main import build_parser

    demo = build_parser()._subparsers._group_actions[0].choices["demo"]
    (parts,) = [a for a in demo._actions if a.dest == "parts"]
    assert tuple(parts.choices) == PARTS


def test_refuses_to_overwrite(quick_demo, capsys):
    out, _ = quick_demo
    before = (out / SUMMARY).read_bytes()
    code = main(["demo", "--out", str(out), "--quick", "--parts", "fig1"])
    err = capsys.readouterr().err
    assert code == 2 and "--overwrite" in err and err.count("\n") == 1
    assert (out / SUMMARY).read_bytes() == before


def test_cli_demo_json(tmp_path, capsys):
    out = tmp_path / "d"
    code = main(["demo", "--out", str(out), "--quick", "--parts", "heart", "--json"])
    stdout = capsys.readouterr().out
    assert code == 0
    summary = json.loads(stdout)
    assert summary["parts"]["heart"]["faces"] == 3072
    assert np.isfinite(summary["seconds"])
    assert (out / FIGURES["heart"]).exists() and (out / SUMMARY).exists()


def test_out_must_be_a_folder(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["demo", "--out", str(f), "--parts", "fig1"]) == 2
    assert "folder" in capsys.readouterr().err


# --------------------------------------------------------------------------- README


README = Path(__file__).resolve().parents[2] / "README.md"


def _code_blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", text, re.S)


def test_readme_quickstart_and_example():
    text = README.read_text(encoding="utf-8")
    quick = text.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    blocks = [b.strip() for b in _code_blocks(quick, "bash")]
    assert blocks[:2] == [
        'pip install -e ".[test]" && jaxstrain demo',
        'pip install -e ".[test]" && pytest',
    ]
    example = _code_blocks(text.split("## Python example", 1)[1], "python")[0]
    assert len(example.strip().splitlines()) <= 15
    assert (README.parent / "docs" / "heart_lv_strain.png").read_bytes()[:8] == PNG
    assert "jax_enable_x64" in text and "reference -> deformed" in text


@pytest.mark.slow
def test_readme_python_example_runs():
    example = _code_blocks(
        README.read_text(encoding="utf-8").split("## Python example", 1)[1], "python"
    )[0]
    namespace: dict = {}
    exec(compile(example, "README example", "exec"), namespace)  # noqa: S102
    after = namespace["result"].strain_after
    assert float(after.E1.mean()) == pytest.approx((1.2**2 - 1) / 2, abs=5e-3)
    assert float(after.E2.mean()) == pytest.approx((0.9**2 - 1) / 2, abs=5e-3)


def test_progress_bar_and_float64(tmp_path, capsys):
    code = main(["demo", "--out", str(tmp_path / "p"), "--quick", "--parts", "heart", "--progress"])
    err = capsys.readouterr().err
    assert code == 0 and "jaxstrain demo" in err  # tqdm bar on stderr
    import jax

    try:
        code = main(
            [
                "demo",
                "--out",
                str(tmp_path / "f"),
                "--quick",
                "--parts",
                "heart",
                "--float64",
                "--json",
            ]
        )
        assert code == 0
        assert json.loads(capsys.readouterr().out)["dtype"] == "float64"
    finally:
        jax.config.update("jax_enable_x64", False)
