"""`relax` of two tubes that `MeshSurface(holes="auto")` kept on the strip: when the strip
relaxation is not accepted, both meshes are capped (`MeshSurface.capped`) and relaxed again on
the sphere, once. The strip grid cannot follow a map whose cells it shapes badly (the LV's two
valve rings side by side); `strip_spread` predicts most such tubes at construction, this catches
the rest."""

from __future__ import annotations

import warnings

import equinox as eqx

from .._relax._results import ACCEPTED, RESULT_MESSAGES
from .._relax._types import RelaxResult


class CappedRelaxResult(RelaxResult):
    """The `RelaxResult` (on the sphere) of two tubes relaxed again capped after their strip relaxation was
    not accepted (`relax` of two `MeshSurface`s whose `holes` is `"auto"`).

    - `reference`, `deformed`: the capped meshes relaxed (`MeshSurface.capped`);
      `transfer_correspondence` of the meshes passed to `relax` uses them in their place.
    - `holes`: why they were capped (the strip relaxation's outcome).
    - `strip`: the strip relaxation's `RelaxResult`.
    """

    reference: object = None
    strip: object = None
    holes: str = eqx.field(static=True, default="")


def retries_capped(reference, deformed, pins, features) -> bool:
    """Whether `relax` relaxes the pair again capped if the strip is not accepted: two
    `MeshSurface` tubes that `holes="auto"` kept on the strip, without strip-only `pins` or
    `features` (parameter points of the strip)."""
    from .._mesh._surface import MeshSurface

    meshes = all(isinstance(s, MeshSurface) and s.holes == "auto" and s.domain == "strip" for s in (reference, deformed))
    return meshes and pins is None and features is None


def relax_or_capped(relax_one, reference, deformed, kwargs: dict, throw: bool):
    """`relax_one(reference, deformed, throw=..., **kwargs)` on the strip and, if its result is
    not accepted, on the capped meshes (`grid`: the sphere's default; a strip grid means
    nothing there). Capping that fails leaves the strip's result (a warning says why)."""
    strip = relax_one(reference, deformed, throw=False, **kwargs)
    code = int(strip.result)
    if code in ACCEPTED:
        return strip
    why = f"the strip relaxation did not converge ({RESULT_MESSAGES[code]})"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (the result says it: `holes`)
            pair = reference.capped(f"holes='auto': {why}"), deformed.capped(f"holes='auto': {why}")
    except ValueError as err:
        warnings.warn(f"relax: {why}, and the meshes cannot be capped: {err}; the strip's result is returned", stacklevel=3)
        if throw:
            raise RuntimeError(f"relax did not converge: {RESULT_MESSAGES[code]}; pass throw=False to get the result anyway") from err
        return strip
    return relax_capped(relax_one, pair, {**kwargs, "grid": None}, throw, strip, why)


def capped_as_the_other(reference, deformed, pins, features):
    """The pair capped where `holes="auto"` capped one tube and kept the other on the strip
    (`one_domain`), without strip-only `pins` or `features`; else `None`. `ValueError` naming
    why where the kept tube cannot be capped (as `track` says it)."""
    from .._mesh._caps import one_domain

    if pins is not None or features is not None:
        return None
    try:
        pair = one_domain([reference, deformed])
    except ValueError as err:
        raise ValueError(
            "reference and deformed must share the parameter domain: holes='auto' capped one tube "
            f"and kept the other on the strip, which cannot be capped as the other was ({err}); "
            "pass holes='keep' to both MeshSurfaces to relax them on the strip"
        ) from err
    return None if pair[0] is reference and pair[1] is deformed else tuple(pair)


def relax_capped(relax_one, pair, kwargs: dict, throw: bool, strip=None, why: str = ""):
    """`relax_one` of the capped meshes `pair`, as a `CappedRelaxResult` (with the strip's result
    `strip` and why they were capped)."""
    from .._mesh._caps import MIXED_REASON

    result = relax_one(*pair, throw=throw, **kwargs)
    fields = {name: getattr(result, name) for name in result.__dataclass_fields__}
    fields.update(reference=pair[0], deformed=pair[1], strip=strip, holes=why or MIXED_REASON)
    return CappedRelaxResult(**fields)

