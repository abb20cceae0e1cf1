"""The one exception tfminfer raises for bad input.

Every check at a public boundary raises :class:`InputError`, a ``ValueError``
subclass, with a message that names the argument (or file and field), what was
expected, what was given and how to fix it.
"""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input to a tfminfer function, file reader or command."""
