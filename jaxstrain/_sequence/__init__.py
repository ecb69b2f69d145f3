"""Sequences of surfaces: `track` puts every frame in correspondence with a reference frame."""

from ._track import METHODS, UNCONVERGED, track
from ._types import Track

__all__ = ["METHODS", "UNCONVERGED", "Track", "track"]
