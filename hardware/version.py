"""The installed software version, stored with every dataset, model and trial."""

from __future__ import annotations

from importlib import metadata


def software_version() -> str:
    try:
        return metadata.version("catheter-console")
    except metadata.PackageNotFoundError:
        return "0+unknown"
