"""Versions of Python and of installed distributions, for the records that say what
produced a result (maps, sessions, benchmarks). Reads package metadata only: nothing
here imports the packages it names."""

from __future__ import annotations

import platform
from collections.abc import Iterable
from importlib import metadata


def software_versions(distributions: Iterable[str]) -> dict[str, str]:
    """{"python": version, distribution: version, ...} for each of `distributions` that is
    installed (one that is not is left out)."""
    versions = {"python": platform.python_version()}
    for dist in distributions:
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return versions
