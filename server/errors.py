"""Errors the console's server layer raises on purpose (the rest come from hardware.errors).

Each one also derives from the builtin it resembles, like the rest of the family, and the API
maps every :class:`ConsoleError` to a 4xx (or 503) answer with its message
(see server/api/errors.py).
"""

from __future__ import annotations

from hardware.errors import ConsoleError


class NotFoundError(ConsoleError, LookupError):
    """A model, dataset, job, trial or controller with that id or name does not exist."""


class ConflictError(ConsoleError, RuntimeError):
    """The request is valid but clashes with the current state (a finished job, an active
    model still in use, a name already taken)."""


class JobCancelledError(ConsoleError, RuntimeError):
    """The running job was cancelled (by the operator or the e-stop) before it finished."""


class AuthError(ConsoleError, PermissionError):
    """A request that changes something came without the right bearer token."""


class UnavailableError(ConsoleError, RuntimeError):
    """A feature this build or this rig does not offer (no experiment runner installed)."""


class HeaderError(ConsoleError, ValueError):
    """A request header the console cannot read (an X-Operator that is not UTF-8)."""


class QueryError(ConsoleError, ValueError):
    """A list query the console cannot answer (sorting by a field that does not exist)."""
