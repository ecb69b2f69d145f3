"""Calls of a stored program that repeat the last one (`programs.stored_jit`): recognised by the
identity of their `equinox.Module` arguments and the types of their arrays, so that the program's
key (the tree structure, the array types and the static values, hashed: 0.3 ms of a 0.5 ms call)
is not computed again."""

from __future__ import annotations

import types
import weakref

import equinox as eqx
import jax
import numpy as np

from .mode import in_trace, one_shot


def call_state(options, environment, directory) -> tuple:
    """What besides its arguments decides a stored call's key and whether it is stored: the
    compiler options (`options()`), the JAX settings, device and sources (`environment()`), the
    store's `directory`, jit and the one-shot mode."""
    return (options(), environment(), directory, jax.config.jax_disable_jit, one_shot())


class Repeat:
    """A stored call that the next may repeat without its key computed again (a loop calling a
    program with one mesh and new points of the same shape: the key took 0.3 ms of a 0.5 ms
    call): every argument either the same `equinox.Module` object (immutable; kept by a weak
    reference) whose array leaves are all JAX arrays, or a JAX array of the same shape, dtype
    and weak type; the same compiler options, JAX settings and device (`_environment`), the
    store on, jit on and the one-shot mode the same. Then the tree structure, the array types
    and the static values, all that the key holds, are the same, and so is the key."""

    def __init__(self, parts, key, state):
        self.parts, self.key, self.state = parts, key, state

    @classmethod
    def of(cls, args, key, state):
        """The record of a call `args` that was stored under `key` in `state` (`call_state`), or
        `None` where a repeat could not be recognised by identity and types."""
        parts, record = [], cls((), key, state)
        for a in args:
            if isinstance(a, jax.Array) and not isinstance(a, jax.core.Tracer):
                parts.append((None, _aval(a), None))
            elif isinstance(a, eqx.Module):
                leaves, plain = eqx.partition(a, eqx.is_array)
                leaves = jax.tree.leaves(leaves)
                if not all(isinstance(x, jax.Array) and not isinstance(x, jax.core.Tracer) for x in leaves):
                    return None  # NumPy leaves may change in place
                if not all(isinstance(x, _IMMUTABLE) for x in jax.tree.leaves(plain)):
                    return None  # e.g. a list, which may change in place
                try:  # the leaves are let go with the Module
                    parts.append((weakref.ref(a, record._forget), None, leaves))
                except TypeError:
                    return None
            else:
                return None
        record.parts = tuple(parts)
        return record

    def _forget(self, _ref):
        self.parts = ()

    def leaves(self, args, state):
        """The program's argument leaves for `args` (in `state`) when they repeat this call, else
        `None`."""
        if not args or len(args) != len(self.parts) or in_trace():
            return None
        out = []
        for a, (ref, aval, leaves) in zip(args, self.parts, strict=True):
            if ref is None:
                if not isinstance(a, jax.Array) or isinstance(a, jax.core.Tracer) or _aval(a) != aval:
                    return None
                out.append(a)
            elif ref() is a:
                out.extend(leaves)
            else:
                return None
        return out if state == self.state else None


_IMMUTABLE = (bool, int, float, complex, str, bytes, np.generic, np.dtype, types.FunctionType)


def _aval(x) -> tuple:
    return (tuple(x.shape), str(x.dtype), bool(getattr(x, "weak_type", False)))
