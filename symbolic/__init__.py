"""xval's symbolic core: descriptions, derivation, base parameters and compiled models (``xval.symbolic``)."""

from xval import __version__

__all__ = ["__version__"]
