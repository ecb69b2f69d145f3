"""Shared test fixtures.

`precision` runs a test once in float32 (the default) and once in float64
(`jax_enable_x64` on for that test only). Use it where precision matters.
"""

import os
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
import jax
import pytest


@pytest.fixture(params=["float32", "float64"])
def precision(request):
    """Yields 'float32' or 'float64'; float64 runs with x64 enabled."""
    if request.param == "float64":
        with jax.enable_x64(True):
            yield request.param
    else:
        yield request.param


def tol(precision, f32, f64):
    """Pick a tolerance by precision."""
    return f32 if precision == "float32" else f64


@pytest.fixture(autouse=True, scope="module")
def _fresh_jax_caches():
    """Drop JAX's compiled programs after each test module.

    One process compiling the whole suite's programs kept every executable loaded, and XLA's CPU
    backend segfaulted in a compile after about 600 tests (its code memory is never returned;
    JAX issue 27201). Programs shared by a module's tests are still compiled once."""
    yield
    jax.clear_caches()


# The long cases, moved to `-m slow` (which CI runs too, `.ci/run`) so that a fresh clone installs
# and runs the default set within its 7 minutes on a 2-core machine. Each number is the case's
# seconds on that machine (idle, cold compilation cache, two xdist workers); the first group was
# measured before XLA's level 0 (conftest's XLA_FLAGS), the others after. A few long cases stay
# in the default set as its representatives: the console script, the STL-copy guard, two meshes
# aligned by default, the Fig. 8 identity, the exact map on the sphere.
SLOW_CASES = {
    "test_notebooks.py::test_notebook_runs[05_closed_surfaces.ipynb]": 75,  # cache off, load ~2.5
    "test_notebooks.py::test_notebook_runs[04_fit_shape_parameter.ipynb]": 48,
    "test_notebooks.py::test_notebook_runs[02_relaxation_figs_8_to_10.ipynb]": 31,
    "test_notebooks.py::test_notebook_runs[01_strain_on_analytic_surfaces.ipynb]": 25,
    # three tracks of the 22-frame beat: 26 s warm cache at load ~3, 59 s at load ~5 (shared)
    "test_notebooks.py::test_notebook_runs[06_heart_beat.ipynb]": 26,
    "test_transformations.py::test_strain_jit_vmap_grad[paper]": 44,
    "test_transformations.py::test_strain_jit_vmap_grad[neighbors]": 22,
    "test_transformations.py::test_sample_circle_and_strain_from_points_jit_vmap_grad": 37,
    "test_transformations.py::test_mesh_surface_methods_under_jit_vmap_grad": 22,
    "similarity/test_implicit.py::test_value_equals_similarity": 34,
    "similarity/test_implicit.py::test_gradient_at_identity_is_small_for_samples": 31,
    "similarity/test_implicit.py::test_uniform_stretch_value_and_gradient_are_analytic[identity]": 27,
    "test_differentiability.py::test_grad_shape_parameters[neighbors-float64-True]": 24,
    "test_differentiability.py::test_grad_shape_parameters[neighbors-float32-True]": 18,
    "test_differentiability.py::test_grad_shape_parameters[analytic-float64-True]": 14,
    "_util/test_programs.py::test_a_second_process_does_not_trace": 24,
    "_util/test_programs.py::test_a_bound_method_of_a_library_module_is_keyed_by_name": 11,
    "cli/test_demo.py::test_parts_run_or_are_explained": 20,
    "mesh/test_align.py::test_default_relax_meets_the_issue_target[lv_tube]": 20,
    "mesh/test_align.py::test_relax_landmarks_attract_and_features_follow_the_alignment": 15,
    "mesh/test_align.py::test_relax_align_none_keeps_the_identity": 15,
    "cli/test_align_cli.py::test_relax_aligns_by_default_and_not_with_align_none": 19,
    "test_benchmarks.py::test_benchmark_rows_are_complete_and_baselines_match[benchmarks.bench_mesh]": 18,
    "_util/test_cache.py::test_opt_out_and_explicit_directory": 16,
    "relax/test_sphere_relax.py::test_pins_hold_their_grid_points": 16,
    "relax/test_sphere_relax.py::test_similarity_on_the_sphere": 12,
    # measured on the shared 2-core machine (busy), one xdist worker
    "similarity/test_similarity_sphere.py::test_independently_meshed_shapes_are_aligned_per_pair": 30,
    "cli/test_cli_sphere.py::test_similarity_of_closed_meshes": 10,
    "strain/test_paper_kernel.py::test_surface_closing_over_a_traced_parameter_uses_jax": 16,
    "test_precision.py::test_relax_outputs_are_in_the_input_coordinates": 14,
    "strain/test_strain.py::test_cylinder_stretched_radially_and_axially[float64-paper]": 12,
    "cli/test_cli_interrupt.py::test_interrupt_while_compiling": 12,
    "cli/test_cli_outputs.py::test_stl_copy_in_relax_and_similarity": 12,
    "docs/test_docs.py::test_mkdocs_build_strict": 10,
    "mesh/test_sphere_locate.py::test_agrees_with_brute_force[lv]": 10,
    "test_properties.py::test_rigid_motion_of_the_deformed_surface_changes_nothing": 10,
    # the second pass: every other default case of 4 s or more (the same run)
    "_util/test_chunks.py::test_mesh_strain_in_chunks_equals_one_call": 4,
    "_util/test_chunks.py::test_paper_strain_and_strain_from_points_in_threads_equal_one_call": 10,
    "_util/test_compile.py::test_import_leaves_optimistix_lineax_igl_scipy_for_first_use": 5,
    "_util/test_linalg.py::test_polar3_gradient_finite_at_identity_and_matches_fd": 4,
    "relax/test_sphere_gradient.py::test_gradient_solver_on_the_sphere": 22,
    # the install plus default tests from a fresh clone measured 7.2 min with these in it
    "relax/test_sphere_gradient.py::test_one_gauss_newton_step_is_the_linear_global_step": 12,
    "similarity/test_similarity_sphere.py::test_entries_are_the_pair_similarities": 10,
    "similarity/test_similarity_sphere.py::test_closed_similarity_does_not_depend_on_numbering_and_pose": 61,
    "relax/test_mixed_holes.py::test_cli_relax_caps_the_kept_tube": 25,
    # measured with an empty compilation cache on 2026-12-24 (the default set took 9.2 min cold,
    # over its 7-minute budget with the install): the longest cases, each covered by a faster
    # one in the default set or kept here
    "similarity/test_similarity_sphere.py::test_closed_similarity_runs_to_relax_tolerance": 54,
    "similarity/test_similarity_sphere.py::test_relaxations_of_one_structure_are_batched": 43,
    "similarity/test_implicit.py::test_isotropic_strain_gradient_is_finite_and_close": 21,
    "mesh/test_holes.py::test_relax_caps_a_tube_whose_strip_relaxation_is_not_accepted": 20,
    "relax/test_stops.py::test_a_landmark_on_a_uniform_pair_is_no_divergence": 20,
    "similarity/test_similarity.py::test_pair_of_meshes_equals_its_matrix_entry": 17,
    "relax/test_mixed_holes.py::test_relax_caps_the_kept_tube_and_transfers_in_input_numbering": 16,
    "relax/test_sphere_landmarks.py::test_relax_warns_in_one_line_that_a_symmetric_shape_is_ambiguous": 14,
    "cli/test_cli_outputs.py::test_stl_round_trip_gives_zero_not_e1_484": 13,
    "relax/test_domain_parity.py::test_similarity_matrix_equals_the_pairs[strip]": 12,
    "similarity/test_similarity_sphere.py::test_surfaces_with_leaves_that_are_no_arrays_run_alone": 12,
    "cli/test_holes.py::test_a_mesh_with_four_holes_is_capped_and_relaxed": 11,
    "cli/test_relax_reference_strain.py::test_npz_has_the_reference_strain_before_and_after": 11,
    "cli/test_cli_sphere.py::test_a_symmetric_closed_shape_is_not_passed_off_as_certain": 11,
    "relax/test_sphere_landmarks.py::test_landmarks_attract_on_the_sphere_without_a_rotation_search_on_one_template": 9,
    "cli/test_track_cli.py::test_a_frame_that_does_not_converge_exits_3_unless_no_strict": 9,
    "cli/test_cli_sphere.py::test_vertex_landmarks_of_a_triangle_soup_are_read_in_the_file_numbering": 9,
    "cli/test_cli_outputs.py::test_relax_vertex_inside_is_false_for_a_vertex_in_no_face[strip]": 9,
    "relax/test_domain_parity.py::test_landmarks_mean_the_same_and_attract[strip]": 8,
    "cli/test_library_parity.py::test_relax_on_the_command_line_is_the_library[LV_ENDOCARDIAL]": 12,
    "strain/test_directional.py::test_batched_fields_jit_vmap_and_grad_agree_with_eager": 12,
    "relax/test_domain_parity.py::test_landmarks_mean_the_same_and_attract[square]": 9,
    "relax/test_sphere_landmarks.py::test_point_landmarks_on_closed_meshes_are_snapped_and_decide_the_copy": 9,
    "test_precision.py::test_closed_pair_far_from_the_origin_keeps_its_positions": 8,
    "strain/test_strain.py::test_gradient_matches_finite_differences[neighbors]": 7,
    "relax/test_relax.py::test_residual_linearises_to_the_global_operator": 7,
    "relax/test_mixed_holes.py::test_track_caps_the_kept_frame": 15,
    "similarity/test_similarity_sphere.py::test_symmetric_and_targets": 2,
    "similarity/test_similarity_sphere.py::test_dask_equals_local": 2,
    # ... and again 7.1 min once: the two longest default cases (cold cache, fresh clone)
    "similarity/test_implicit.py::test_tube_gradient_matches_finite_differences": 26,
    "cli/test_align_cli.py::test_relax_with_landmarks[points]": 19,
    "cli/test_align_cli.py::test_ambiguous_alignment_warns_in_one_line": 5,
    "cli/test_align_cli.py::test_relax_with_landmarks[vertices]": 24,
    "cli/test_align_cli.py::test_strain_and_similarity_report_the_alignment": 22,
    "cli/test_cli.py::test_relax_heart_small": 14,
    "cli/test_cli.py::test_similarity_heart_small": 8,
    "cli/test_cli_outputs.py::test_different_surfaces_pass_the_guard": 5,
    "cli/test_cli_outputs.py::test_far_offset_through_the_domain": 5,
    "cli/test_cli_outputs.py::test_relax_far_offset_unused_vertex_and_why_not_converged": 16,
    "cli/test_cli_outputs.py::test_similarity_csv_is_quoted": 10,
    "cli/test_cli_outputs.py::test_unrepresentable_in_float32_is_refused_naming_float64": 7,
    "cli/test_cli_sphere.py::test_strain_of_closed_meshes": 17,
    "cli/test_demo.py::test_fig1_star_sphere_values": 13,
    "cli/test_demo.py::test_progress_bar_and_float64": 6,
    "mesh/test_align.py::test_cylinder_remeshed_permuted_moved_identity_close": 9,
    "mesh/test_align.py::test_invariant_to_rigid_motion_and_scale[procrustes-tube]": 8,
    "mesh/test_align.py::test_recovers_known_tube_transform[0.3-False-False]": 4,
    "mesh/test_mesh.py::test_jit_vmap_grad": 7,
    "mesh/test_mesh.py::test_two_triangulations_strain_about_zero[analytic]": 4,
    "mesh/test_sphere_locate.py::test_agrees_with_brute_force[star]": 4,
    "mesh/test_sphere_locate.py::test_high_valence_vertex_overflow_path": 4,
    "mesh/test_sphere_locate.py::test_interpolation_is_continuous_across_edges": 5,
    "mesh/test_sphere_locate.py::test_jit_vmap_and_batch_shapes": 5,
    "relax/test_gradient_solver.py::test_converged_map_agrees_with_linear_solver_rings_fixed": 16,
    "relax/test_relax.py::test_fig10_pinned_middle_ring_does_not_move": 5,
    "relax/test_relax.py::test_fig8_identity_recovered_with_rings_fixed[float64]": 4,
    "relax/test_relax.py::test_float32_pair_converges_alone_and_batched": 17,
    "relax/test_relax.py::test_global_step_with_ring_rotation_held_equals_constrained_lstsq": 14,
    "relax/test_relax.py::test_not_converged_reported_or_raised_and_progress": 7,
    "relax/test_relax.py::test_open_patch_sliding_boundary_and_features": 8,
    "relax/test_relax.py::test_stretched_cylinder_through_skew_rings_slide": 5,
    "relax/test_relax.py::test_stretched_cylinder_with_hierarchy": 4,
    "relax/test_relax_heart.py::test_heart_000_to_004_converges_on_long_axis_tube": 16,
    "relax/test_relax_heart.py::test_heart_distance_matrix_all_accepted_on_merged_base_tube": 15,
    "relax/test_relax_heart.py::test_heart_self_map_recovered_on_long_axis_tube": 10,
    "relax/test_relax_heart.py::test_relax_warns_when_a_few_cells_hold_most_of_the_area": 16,
    "relax/test_relax_heart.py::test_rounding_noise_of_a_uniform_strain_is_not_divergence": 9,
    "relax/test_relax_heart.py::test_two_valve_strip_self_map_stops_with_the_least_variation_map": 11,
    "relax/test_sphere_relax.py::test_fig1_star_is_relaxed_toward_even_strain": 8,
    "similarity/test_distributed.py::test_dask_repeated_and_concurrent_calls_on_one_client": 4,
    "similarity/test_implicit.py::test_envelope_gradient_is_not_enough": 10,
    "similarity/test_implicit.py::test_non_convergence_raises": 6,
    "similarity/test_implicit.py::test_shape_parameter_gradient_matches_finite_differences": 24,
    "similarity/test_implicit.py::test_uniform_stretch_value_and_gradient_are_analytic[anisotropic]": 23,
    "similarity/test_similarity.py::test_increases_with_deformation": 7,
    "similarity/test_similarity.py::test_matrix_matches_pairwise_similarity": 9,
    "similarity/test_similarity.py::test_not_converged_raises_or_reports": 7,
    "similarity/test_similarity.py::test_reparameterised_copy_is_near_zero": 7,
    "similarity/test_similarity.py::test_symmetric_is_mean_of_directions": 12,
    "similarity/test_similarity.py::test_uniform_stretch_is_its_strain_energy": 7,
    "strain/test_paper.py::test_matches_independent_numpy_implementation[0]": 4,
    "strain/test_paper.py::test_realignments_reduce_the_bias_of_anisotropic_samples": 7,
    "strain/test_paper_kernel.py::test_kernel_equals_jax_paper_F[float32-4]": 7,
    "strain/test_paper_kernel.py::test_kernel_equals_jax_paper_F[float64-4]": 8,
    "strain/test_paper_kernel.py::test_public_functions_use_the_kernel_and_agree_with_jax[float32]": 5,
    "strain/test_paper_kernel.py::test_public_functions_use_the_kernel_and_agree_with_jax[float64]": 5,
    "strain/test_paper_kernel.py::test_traced_calls_use_jax_and_differentiate": 33,
    "strain/test_sphere_strain.py::test_fig1_sampled_evaluators_match_analytic[neighbors]": 9,
    "strain/test_sphere_strain.py::test_jit_grad_vmap_on_the_sphere": 14,
    "strain/test_sphere_strain.py::test_mesh_strain_on_the_sphere_is_the_per_face_strain": 11,
    "strain/test_sphere_strain.py::test_parametric_jacobian_is_along_the_canonical_frame": 5,
    "strain/test_sphere_strain.py::test_two_meshings_of_the_sphere_domain_compose_with_parametric": 5,
    "strain/test_strain.py::test_cylinder_stretched_radially_and_axially[float32-paper]": 14,
    "strain/test_strain.py::test_evaluators_agree_on_a_general_pair": 5,
    "strain/test_strain.py::test_gradient_zero_at_identity[neighbors]": 6,
    "strain/test_strain.py::test_strain_from_points_matches_strain[neighbors]": 5,
    "strain/test_strain.py::test_traced_radius_and_st": 8,
    "strain/test_strain.py::test_twisted_cylinder_is_simple_shear[float64-paper]": 14,
    "surfaces/test_gridsurface.py::test_strain_matches_analytic_of_original": 9,
    "test_benchmarks.py::test_benchmark_rows_are_complete_and_baselines_match[benchmarks.bench_align]": 5,
    "test_benchmarks.py::test_benchmark_rows_are_complete_and_baselines_match[benchmarks.bench_grid]": 6,
    "test_benchmarks.py::test_run_suite_writes_table_json_and_plot": 11,
    "test_differentiability.py::test_grad_shape_parameters[analytic-float32-True]": 6,
    "test_differentiability.py::test_mesh_strain_grad_vertices[float32]": 9,
    "test_differentiability.py::test_mesh_strain_grad_vertices[float64]": 11,
    # 03_real_heart.ipynb (8 s) stays in the default set: one notebook runs there (README)
    "test_precision.py::test_mesh_surface_far_from_the_origin_is_centred_in_float64": 5,
    "test_properties.py::test_evaluators_agree_on_a_smooth_map": 6,
    "test_properties.py::test_frame_indifference_both_surfaces_moved": 6,
    "test_robustness.py::test_gradients_finite_near_J_zero_and_identity[1.0]": 4,
    "test_robustness.py::test_isotropic_strain_direction_is_defined": 4,
    "test_robustness.py::test_uniform_scale_at_extreme_coordinate_scales[1e-06-paper]": 11,
    "test_transformations.py::test_mesh_strain_checks_fire_when_traced[mesh_strain]": 5,
    "test_transformations.py::test_mesh_strain_jit_vmap_grad[mesh_principal_strains]": 6,
    "test_transformations.py::test_mesh_strain_jit_vmap_grad[mesh_strain]": 11,
    "test_transformations.py::test_relax_jit_and_vmap": 33,
    "test_transformations.py::test_similarity_jit_vmap_and_grad_through_relaxed_energy": 46,
    "test_transformations.py::test_strain_jit_vmap_grad[analytic]": 10,
    # the third pass: 3 to 4 s (the same run)
    "_util/test_cache.py::test_a_cache_the_user_configured_is_kept": 3,
    "_util/test_cache.py::test_default_cache_is_written_under_xdg_cache_home": 4,
    "_util/test_cache.py::test_the_library_cache_keeps_every_program_and_a_programs_folder_beside_it": 3,
    "mesh/test_align.py::test_ambiguity_warning_on_symmetric_cylinder": 3,
    "mesh/test_align.py::test_landmarks_need_meshes_and_valid_modes": 3,
    "mesh/test_mesh.py::test_close_to_parametric_cylinder": 4,
    "mesh/test_mesh.py::test_two_triangulations_strain_about_zero[neighbors]": 4,
    "relax/test_relax_heart.py::test_two_valve_strip_crowds_the_apex_into_a_few_cells": 3,
    "strain/test_paper_kernel.py::test_kernel_any_batch_shape_and_mixed_dtypes": 3,
    "strain/test_paper_kernel.py::test_kernel_equals_jax_paper_F[float32-12]": 4,
    "strain/test_paper_kernel.py::test_kernel_equals_jax_paper_F[float64-12]": 3,
    "strain/test_paper_kernel.py::test_kernel_equals_jax_paper_F[float64-8]": 3,
    "strain/test_paper_kernel.py::test_kernel_every_block_size_and_thread_split[1]": 3,
    "strain/test_paper_kernel.py::test_kernel_every_block_size_and_thread_split[200]": 3,
    "strain/test_paper_kernel.py::test_kernel_every_block_size_and_thread_split[63]": 4,
    "strain/test_paper_kernel.py::test_kernel_every_block_size_and_thread_split[65]": 4,
    "strain/test_sphere_strain.py::test_fig1_analytic_matches_the_closed_form": 3,
    "strain/test_sphere_strain.py::test_fig1_sampled_evaluators_match_analytic[paper]": 3,
    "strain/test_sphere_strain.py::test_mesh_on_the_sphere": 4,
    "strain/test_strain.py::test_convergence_order_two[bent_twisted-neighbors]": 4,
    "strain/test_strain.py::test_gradient_zero_at_identity[analytic]": 3,
    "surfaces/test_sphere_gridsurface.py::test_reproduces_a_smooth_surface_and_its_jacobian": 4,
    "test_transformations.py::test_face_to_vertex_jit_vmap_grad": 4,
    "test_transformations.py::test_strain_from_points_accepts_numpy_and_device_arrays_alike": 3,
    # added with the shape-keyed programs (cold cache, one worker): the epicardium's capping
    # (tests/cli/test_holes.py, 7 s) stays in the default set as its representative
    "mesh/test_transfer.py::test_a_result_is_transferred_through_its_map_alone": 13,
    "surfaces/test_sphere_gridsurface.py::test_float64": 5,
    "_util/test_programs.py::test_arrays_on_another_device_run_there": 4,
    # the demo's heart beat (six frames tracked; 16 s warm cache at load ~2.4); its long axis and
    # regions stay in the default set (test_track_part_finds_the_long_axis_and_thirds)
    "cli/test_demo.py::test_track_part_tracks_the_beat": 16,
    # issue 30 item 13: the square's twin of the strip's case (the same CLI code)
    "cli/test_cli_outputs.py::test_relax_vertex_inside_is_false_for_a_vertex_in_no_face[square]": 10,
    # issue 30 item 5: the relaxation of a mirror image (its alignment stays in the default set)
    "relax/test_sphere_landmarks.py::test_a_mirror_image_of_an_asymmetric_closed_shape_relaxes_to_zero_strain": 20,
    "cli/test_cli_sphere.py::test_strain_of_a_mirror_image_says_so_in_one_line": 13,
}


@pytest.hookimpl(tryfirst=True)  # before `-m 'not slow'` deselects
def pytest_collection_modifyitems(config, items):
    names = {item.nodeid.removeprefix("tests/"): item for item in items}
    whole = not config.option.keyword and all(
        Path(a).resolve() == Path(__file__).parent for a in config.args
    )
    for name in SLOW_CASES:
        if name in names:
            names[name].add_marker(pytest.mark.slow)
        elif whole:  # the whole suite was collected: a renamed or removed case
            raise pytest.UsageError(f"tests/conftest.py: SLOW_CASES names no test: {name}")


def pytest_configure(config):
    # Most of the default set's time is XLA compiling small programs: LLVM's level 0 compiles
    # the relaxation in about 60% of the time (3.7 vs 6.3 s cold here). It rounds differently,
    # which the long float32 relaxations of the slow set feel (Fig. 9 reduced its variation
    # 1.7x instead of 2.4x), so only the default set (`-m 'not slow'`) uses it, and XLA_FLAGS
    # set by the user wins. Set before any JAX backend starts.
    if (config.option.markexpr or "").strip() == "not slow":
        os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0")
    config.addinivalue_line(
        "markers",
        "bad_shapes: passes arrays of wrong shape or dtype on purpose to test the library's own "
        "message, so the jaxtyping checker (on for every other test) is off for it",
    )


@pytest.fixture(autouse=True)
def _shape_checks(request):
    """The jaxtyping hook checks every annotated shape; `bad_shapes` tests turn it off."""
    if request.node.get_closest_marker("bad_shapes") is None:
        yield
        return
    import jaxtyping

    jaxtyping.config.update("jaxtyping_disable", True)
    try:
        yield
    finally:
        jaxtyping.config.update("jaxtyping_disable", False)
