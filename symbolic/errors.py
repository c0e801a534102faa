"""The one exception hierarchy of xval.

Every error a user can cause derives from :class:`XvalError`; the harness's
own (usage, unavailable or diverged engines) are in :mod:`xval.harness.errors`.  The command
line catches ``XvalError`` and prints its message without a traceback; the
``exit_code`` attribute says which exit status the CLI uses (2 for bad input
or usage, 1 for a discrepancy).
"""

from __future__ import annotations


class XvalError(Exception):
    """Base class of every error xval reports to a user."""

    exit_code: int = 2


class DescriptionError(XvalError):
    """A robot description (TOML) or an engine model file is malformed.

    Parameters
    ----------
    file : str
        The file that was read.
    field : str
        The dotted path of the offending field, e.g. ``links[2].inertia``.
    expected : str
        What was expected there, phrased as the fix.
    """

    def __init__(self, file: str, field: str, expected: str) -> None:
        self.file = str(file)
        self.field = field
        self.expected = expected
        super().__init__(f"{self.file}: field '{field}': {expected}")


class CacheError(XvalError):
    """A cache entry is corrupt; callers rebuild it."""


class CacheUnwritable(XvalError):
    """The cache folder cannot be created or written (full disk, read-only, a file in the way).

    Parameters
    ----------
    folder : Path or str
        The cache folder.
    exc : OSError
        What the operating system said.
    """

    def __init__(self, folder: object, exc: OSError) -> None:
        self.folder = str(folder)
        self.reason = exc.strerror or str(exc)
        super().__init__(f"cache folder {self.folder} cannot be written ({self.reason}); set XVAL_CACHE_DIR to a writable folder")
