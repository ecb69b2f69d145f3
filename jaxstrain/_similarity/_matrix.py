"""The matrix of `similarity_matrix` from its pairs: which pairs to relax, and the entries, codes
and iterations assembled from their values (the square and tube path and the sphere's)."""

from __future__ import annotations

import numpy as np

from .._relax._results import ACCEPTED, RESULT_MESSAGES, combine_codes


def pair_indices(n: int, m: int | None, symmetric: bool):
    """`(ii, jj, ref_idx, def_idx)`: the entries `[ii, jj]` computed and, into the pool of the
    shapes followed by the targets, the pairs relaxed (all ordered pairs `i != j` of the `n`
    shapes when `m` is None; else every shape against each of the `m` targets, and with
    `symmetric` the reverse directions after them)."""
    if m is None:
        ii, jj = np.nonzero(~np.eye(n, dtype=bool))
        return ii, jj, ii, jj
    ii, jj = (x.ravel() for x in np.meshgrid(np.arange(n), np.arange(m), indexing="ij"))
    ref_idx, def_idx = ii, n + jj
    if symmetric:  # the reverse direction targets[j] -> shapes[i] too
        ref_idx, def_idx = np.concatenate([ref_idx, def_idx]), np.concatenate([def_idx, ref_idx])
    return ii, jj, ref_idx, def_idx


def relaxation_results(n: int, m: int, ii, jj, code) -> dict:
    """Each relaxation's own result code (not combined over directions as `result` is with
    `symmetric`): `"result_directed"` (n, m), `[i, j]` the relaxation of the entry's direction
    (all pairs: `shapes[i] -> shapes[j]`, so with `symmetric` the entry `[i, j]` of `result`
    combines `[i, j]` and `[j, i]` here), -1 where none ran; with targets and `symmetric` also
    `"result_reverse"`, `[i, j]` the relaxation `targets[j] -> shapes[i]`."""
    k = len(ii)
    code = np.asarray(code)

    def matrix(c):
        R = np.full((n, m), -1, dtype=np.int64)
        R[ii, jj] = c
        return R

    out = {"result_directed": matrix(code[:k])}
    if len(code) > k:
        out["result_reverse"] = matrix(code[k:])
    return out


def assemble_matrix(n: int, m: int, ii, jj, values, symmetric: bool, all_pairs: bool, throw: bool):
    """`(D, result, iterations)` (n, m) from the per-pair `values` `(distance, result,
    iterations)` in the order of `_pair_indices` (-1 codes and iterations on the diagonal);
    `symmetric` averages the directions. `throw`: `RuntimeError` when an entry did not converge."""
    k = len(ii)

    def matrices(d, c, it):
        D = np.zeros((n, m))
        R = np.full((n, m), -1, dtype=np.int64)
        IT = np.full((n, m), -1, dtype=np.int64)
        D[ii, jj], R[ii, jj], IT[ii, jj] = d, c, it
        return D, R, IT

    dist, code, its = values
    D, R, IT = matrices(dist[:k], code[:k], its[:k])
    if symmetric:
        D2, R2, IT2 = (D.T, R.T, IT.T) if all_pairs else matrices(dist[k:], code[k:], its[k:])
        off = R >= 0
        D = 0.5 * (D + D2)
        R = np.where(off, combine_codes(R, R2, np), R)
        IT = np.where(off, IT + IT2, -1)
    failed = np.argwhere((R >= 0) & ~np.isin(R, ACCEPTED))
    if throw and len(failed):
        i, j = failed[0]
        raise RuntimeError(
            f"similarity_matrix: {len(failed)} of {int(np.sum(R >= 0))} entries did not converge "
            f"(first at [{i}, {j}]: {RESULT_MESSAGES[int(R[i, j])]}); "
            "raise max_iterations or pass throw=False to get the values anyway"
        )
    return D, R, IT


def matrix_result(n: int, m: int, ii, jj, values, symmetric: bool, all_pairs: bool, throw: bool,
                  return_info: bool, **info):
    """What `similarity_matrix` returns from the per-pair `values` `(distance, result,
    iterations)` (`assemble_matrix`): `D`, or with `return_info` `(D, info)`, `info` holding
    `result`, `iterations`, the given entries and `relaxation_results`."""
    D, R, IT = assemble_matrix(n, m, ii, jj, values, symmetric, all_pairs, throw)
    if not return_info:
        return D
    return D, {"result": R, "iterations": IT, **info, **relaxation_results(n, m, ii, jj, values[1])}
