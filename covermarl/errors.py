"""`CovermarlError`: the common base of every error the package raises on purpose.

A `CovermarlError` names the bad input or the failed step; the command line prints it as one
line (`covermarl X: error: ...`) instead of a traceback. Each specific error lives beside the
code that raises it and also derives from the builtin it refines (`ValueError`,
`RuntimeError`, ...), so `except ValueError` keeps working.
"""

from __future__ import annotations


class CovermarlError(Exception):
    """Base of covermarl's own errors: bad input, a failed run step, a corrupt file."""

    exit_status = 1
    """Exit status of the command line for this error: 1 = runtime failure, 2 = usage."""


class UsageError(CovermarlError, ValueError):
    """A command-line argument or output path is unusable (checked before work starts)."""

    exit_status = 2
