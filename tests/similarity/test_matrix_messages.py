"""The similarity command's warning for relaxations that did not converge: counted per
relaxation (not per matrix entry), one line each with short names."""

import numpy as np

from jaxstrain._cli._similarity_command import not_converged_lines
from jaxstrain._relax._results import ACCEPTED
from jaxstrain._similarity._matrix import assemble_matrix, pair_indices, relaxation_results

FAILED = next(c for c in range(1, 20) if c not in {int(a) for a in ACCEPTED})


def test_symmetric_counts_relaxations_not_entries():
    """3 shapes, --symmetric: 6 relaxations; one failing direction marks two entries of the
    combined matrix but is one relaxation."""
    n = 3
    ii, jj, ref_idx, def_idx = pair_indices(n, None, True)
    code = np.zeros(len(ii), np.int64)
    code[(ii == 0) & (jj == 2)] = FAILED  # the relaxation 0 -> 2 only
    D, R, _ = assemble_matrix(n, n, ii, jj, (np.ones(len(ii)), code, np.ones(len(ii))), True, True, False)
    combined = ~np.isin(R, [int(a) for a in ACCEPTED]) & ~np.eye(n, dtype=bool)
    assert combined.sum() == 2  # [0, 2] and [2, 0] share the relaxation
    directed = relaxation_results(n, n, ii, jj, code)["result_directed"]
    runs = [(i, j, directed[i, j]) for i, j in np.argwhere(~np.isin(directed, [int(a) for a in ACCEPTED]) & ~np.eye(n, dtype=bool))]
    assert [(int(i), int(j)) for i, j, _ in runs] == [(0, 2)]
    names = ["/very/long/path/to/a.obj", "/very/long/path/to/b.obj", "/very/long/path/to/c.obj"]
    lines = not_converged_lines(names, runs, 6, True)
    assert lines[0].startswith("jaxstrain: warning: 1 of 6 relaxations (each pair relaxed both ways")
    assert lines[1].startswith("  [0] a.obj -> [2] c.obj: result ")
    assert len(lines) == 2 and "/very/long" not in "".join(lines)


def test_one_line_per_failed_relaxation():
    runs = [(0, 1, FAILED), (1, 0, FAILED), (2, 0, FAILED)]
    lines = not_converged_lines(["a.obj", "dir/b.obj", "c.obj"], runs, 6, False)
    assert lines[0] == (
        "jaxstrain: warning: 3 of 6 relaxations did not converge; their distances are reported anyway:"
    )
    assert [line.split(":")[0] for line in lines[1:]] == [
        "  [0] a.obj -> [1] b.obj", "  [1] b.obj -> [0] a.obj", "  [2] c.obj -> [0] a.obj"
    ]
