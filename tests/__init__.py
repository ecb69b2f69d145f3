from . import (
    _typecheck as _typecheck,  # the jaxtyping hook looks up tests._typecheck.typecheck (pyproject addopts)
)
