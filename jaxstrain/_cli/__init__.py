"""The `jaxstrain` command line and its demo."""

from ._main import main as main
