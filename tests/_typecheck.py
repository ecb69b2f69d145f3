"""The runtime checker that the jaxtyping pytest hook applies to the package (pyproject addopts).

beartype with the PEP 484 numeric tower, so an `int` passes where a `float` is annotated, as the
typing rules (and every user) expect.
"""

from beartype import BeartypeConf, beartype

typecheck = beartype(conf=BeartypeConf(is_pep484_tower=True))
