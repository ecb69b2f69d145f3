"""The relaxation's stopping rules (`_core.advance`) on made-up states: which code, and which map
is returned (the current one, or the one with the least strain variation seen)."""

from types import SimpleNamespace

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

from jaxstrain._relax._core import STAGNATION_PATIENCE, advance, init_state
from jaxstrain._relax._results import DIVERGED, STAGNATED
from jaxstrain._relax._steps import RelaxConfig

CONFIG = RelaxConfig(memory=0, max_iterations=200)
K = 70  # iterations done


def _step(energies, variation, start_variation=1.2, since_best=STAGNATION_PATIENCE - 1):
    """One `advance` after `energies` (the history, the last one the current energy) with the
    best variation 1.0 reached `since_best` iterations ago at the map `best`."""
    phi = jnp.zeros((4, 4, 2))
    best = phi + 0.01
    hist = jnp.full((CONFIG.max_iterations,), jnp.nan).at[: K].set(jnp.asarray(energies[:-1]))
    state = init_state(phi, CONFIG)
    state = eqx.tree_at(
        lambda s: (s.k, s.hist_energy, s.hist_variation, s.energy_prev, s.best_variation, s.since_best, s.best_phi),
        state,
        (jnp.asarray(K), hist, state.hist_variation.at[0].set(start_variation), jnp.asarray(energies[-2]),
         jnp.asarray(1.0), jnp.asarray(since_best), best),
    )
    loc = SimpleNamespace(energy=jnp.asarray(energies[-1]), variation=jnp.asarray(variation))
    f = jnp.full_like(phi, 1e-3)  # no rounding-level step
    never = lambda p, floor: jnp.zeros(p.shape[:-1], bool)  # noqa: E731
    new = advance(state, phi, f, loc, jnp.asarray(False), jnp.asarray(True), 0.0, 0, CONFIG, never)
    return bool(new.done), int(new.code), np.asarray(new.phi), np.asarray(best), np.asarray(phi)


def test_patience_stop_at_a_settled_energy_returns_the_current_map():
    """Issue 30, item 7: the least variation may be a transient of the first iterations; where the
    energy has settled (here 2e-6 relative per iteration, above rtol = 1e-6 but far below 100 rtol),
    the relaxed current map is the result."""
    E = 0.83 * (1 + 2e-6 * (np.arange(K + 1) % 2))
    done, code, got, best, current = _step(E, 1.16)
    assert done and code == STAGNATED
    np.testing.assert_array_equal(got, current)


@pytest.mark.parametrize("wander", [1e-3, 3e-4])
def test_patience_stop_with_a_wandering_energy_returns_the_least_variation_map(wander):
    E = 0.83 * (1 + wander * (np.arange(K + 1) % 2))
    done, code, got, best, _ = _step(E, 1.16)
    assert done and code == STAGNATED
    np.testing.assert_array_equal(got, best)


def test_blow_up_returns_the_least_variation_map_even_at_a_settled_energy():
    E = np.full(K + 1, 0.83)
    E[-1] *= 1 + 2e-6
    done, code, got, best, _ = _step(E, 3.5)  # 3.5x the best, above the start: after a gain
    assert done and code == STAGNATED
    np.testing.assert_array_equal(got, best)
    done, code, got, best, _ = _step(E, 3.5, start_variation=1.0, since_best=5)  # no gain on the start
    assert done and code == DIVERGED
    np.testing.assert_array_equal(got, best)


def test_a_landmark_on_a_uniform_pair_is_no_divergence():
    """A uniformly stretched sheet (E = 0.22) whose start is exactly uniform: a landmark pairing a
    vertex with its neighbour makes the strain less uniform (variation 2e-13 -> 2.9e-4 in one
    iteration, 0.3% of the energy). That was stopped as diverged (result 5) and the landmark
    thrown away; the divergence rule now also asks for DIVERGENCE_RELATIVE of the energy."""
    import jaxstrain
    from tests.mesh_fixtures import grid_patch

    V, F = grid_patch(12, lambda x, y: 0.1 * np.sin(3 * x) * np.cos(2 * y))
    M = jaxstrain.MeshSurface(V, F)
    D = M.with_vertices(1.2 * V)
    i, j = 5 * 12 + 6, 5 * 12 + 7
    free = jaxstrain.relax(M, D)
    pulled = jaxstrain.relax(M, D, landmarks=np.array([[i, j]]))
    assert free.result == 0 and pulled.converged  # measured: result 0 after 15 iterations

    def distance(res):
        return float(np.linalg.norm(np.asarray(jaxstrain.transfer_correspondence(M, D, res).xyz)[i] - 1.2 * V[j]))

    assert distance(pulled) < 0.5 * distance(free)


def test_a_landmark_on_a_uniform_sphere_pulls():
    """The same on the sphere (the parity case's mesh scaled by 1.2): the start is exactly
    uniform, so its variation (9e-14) is the least a run ever sees, and a patience stop that
    returned the least-variation map gave back the start, the landmark ignored (issue 26).
    Measured now: result 0 after 30 iterations, the landmark's vertex 0.557 -> 0.139 from its
    partner."""
    import jaxstrain
    from tests.relax.domain_cases import case

    c = case("sphere")
    M = c.mesh
    V = np.asarray(M.V, float)
    D = M.with_vertices(1.2 * V)
    uv, F = np.asarray(M.uv), np.asarray(M.F)
    i = int(np.argmin(np.linalg.norm(uv - [0.0, 0.0, 1.0], axis=1)))
    ring = np.unique(F[(F == i).any(axis=1)])
    j = int(ring[ring != i][0])
    free = jaxstrain.relax(M, D, grid=c.grid)
    pulled = jaxstrain.relax(M, D, grid=c.grid, landmarks=np.array([[i, j]]))
    assert free.result == 0 and pulled.converged

    def distance(res):
        return float(np.linalg.norm(np.asarray(jaxstrain.transfer_correspondence(M, D, res).xyz)[i] - 1.2 * V[j]))

    assert distance(pulled) < 0.5 * distance(free)
