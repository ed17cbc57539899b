"""The installed software version, stored with every dataset, model and trial."""

from __future__ import annotations

from functools import cache
from importlib import metadata


@cache
def software_version() -> str:
    """Read once per process: the lookup parses the package's metadata file, and health
    checks ask on the event loop, many times a second."""
    try:
        return metadata.version("catheter-console")
    except metadata.PackageNotFoundError:
        return "0+unknown"
