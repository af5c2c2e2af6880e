"""The package version, for every command's ``--version``."""

from __future__ import annotations

from importlib import metadata


def package_version() -> str:
    """The installed distribution's version (``standoff``), for ``--version``."""
    try:
        return metadata.version("standoff")
    except metadata.PackageNotFoundError:  # a source tree that is not installed
        return "unknown (not installed)"
