"""Values derived from one immutable object (a mesh) and kept while it lives, keyed by identity.

A surface is relaxed against many others (a sequence against its first frame, a similarity
matrix): what a relaxation derives from one surface alone (its sample set for the alignment,
its smooth patches, the AABB tree of its triangles) is computed once per surface object. A
value must not refer back to its object (it would keep it alive), and nothing is kept for
traced objects (under `jax.jit` or `jax.vmap`) or for objects without weak references.
"""

from __future__ import annotations

import weakref

import jax

_VALUES: dict[int, dict] = {}


def derived(obj, key, build, *leaves):
    """`build()`, computed once for `obj` (by identity) and `key` while `obj` lives; every time
    when one of `leaves` (the arrays `build` reads) is a tracer or `obj` has no weak references."""
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return build()
    values = _VALUES.get(id(obj))
    if values is None:
        try:
            weakref.finalize(obj, _VALUES.pop, id(obj), None)
        except TypeError:
            return build()
        values = _VALUES[id(obj)] = {}
    if key not in values:
        values[key] = build()
    return values[key]
