"""Type-II Anderson acceleration of a fixed-point iteration with fixed-size memory (jit/vmap friendly).

For the map `x -> x + f(x)` with residual `f`, keep the last `m` differences
`dX_i = x_{i+1} - x_i`, `dF_i = f_{i+1} - f_i` and take

    gamma = argmin |f_k - dF gamma|^2,    x_{k+1} = x_k + f_k - (dX + dF) gamma.

The memory is a ring buffer of shape (m, ...) with a fill count; unused slots
are masked out of the small least-squares problem. `restart` empties it.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from .._util.arrays import device_array


class AndersonMemory(eqx.Module):
    """Ring buffer of the last `m` iterate and residual differences."""

    dX: Array  # (m, ...)
    dF: Array  # (m, ...)
    count: Array  # () int: filled slots
    head: Array  # () int: next slot to write


def empty(m: int, like) -> AndersonMemory:
    z = jnp.zeros((max(m, 1),) + like.shape, like.dtype)
    return AndersonMemory(z, z, device_array(0), device_array(0))


def push(mem: AndersonMemory, dx, df) -> AndersonMemory:
    m = mem.dX.shape[0]
    dX = mem.dX.at[mem.head].set(dx)
    dF = mem.dF.at[mem.head].set(df)
    return AndersonMemory(dX, dF, jnp.minimum(mem.count + 1, m), jnp.mod(mem.head + 1, m))


def restart(mem: AndersonMemory) -> AndersonMemory:
    return AndersonMemory(mem.dX, mem.dF, jnp.zeros_like(mem.count), jnp.zeros_like(mem.head))


def step(mem: AndersonMemory, x, f, regularisation=1e-10):
    """The Anderson update `x + f - (dX + dF) gamma` (plain `x + f` while the memory is empty)."""
    m = mem.dX.shape[0]
    used = jnp.arange(m) < mem.count
    flat_F = mem.dF.reshape(m, -1)
    flat_X = mem.dX.reshape(m, -1)
    G = flat_F @ flat_F.T
    scale = jnp.maximum(jnp.max(jnp.where(used, jnp.diag(G), 0.0)), jnp.finfo(G.dtype).tiny)
    mask2 = used[:, None] & used[None, :]
    G = jnp.where(mask2, G, 0.0) + jnp.diag(jnp.where(used, regularisation * scale, 1.0))
    rhs = jnp.where(used, flat_F @ f.reshape(-1), 0.0)
    gamma = jnp.linalg.solve(G, rhs)
    gamma = jnp.where(used & jnp.all(jnp.isfinite(gamma)), gamma, 0.0)
    corr = (gamma @ (flat_X + flat_F)).reshape(x.shape)
    return x + f - corr
