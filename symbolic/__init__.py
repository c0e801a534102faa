"""xval symbolic core: descriptions, derivation, base parameters and compiled models."""

__version__ = "0.1.0"
